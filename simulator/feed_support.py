"""The truth: the feed cabin, the A-B rotator and the Stewart platform through a scenario.

Plan (DESIGN §3): the feed sits on the focal surface, ``p = -r_f s`` with ``s`` the unit
vector to the (pointed) source in F; the Stewart platform's z axis is ``s`` (its -z, the feed
axis, looks at the reflector), with the planned yaw. The cabin takes ``cabin_tilt_share`` of
the zenith angle (at most ``cabin_max_inclination_deg``) towards the same azimuth, the A-B
rotator tilts the Stewart base so that its z axis is ``s`` again, and the cabin's planned
position puts the platform at ``p`` with the legs at home.

Truth: the cabin is the plan plus the cable robot's tracking error plus the cabin-cable
modes (plus, where a scenario turns it on, broadband structural vibration); the Stewart
platform is the plan plus its own control error (plus its share of the cabin's vibration).
The A-B angles follow the true cabin attitude (base z axis on ``s``); the Stewart pose in its
base, and from it the six leg lengths, come from inverse kinematics of the true poses. Every
trajectory is a quintic spline of the plan plus sums of sinusoids: smooth, with exact
derivatives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline, make_interp_spline

from api_schema.config import FeedNavConfig
from fusion import atmosphere
from simulator import attitude as att
from simulator.processes import SinusoidSum, band_process, mode_process
from simulator.scenario import Scenario
from simulator.sky import az_za_from_unit, source_az_za, unit_from_az_za

Array = NDArray[np.float64]


def smoothstep7(x: Array) -> Array:
    """0 -> 1 with zero first three derivatives at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return np.asarray(x**4 * (35.0 - 84.0 * x + 70.0 * x * x - 20.0 * x**3), dtype=float)


def _smoothstep7_integral(x: Array) -> Array:
    """Integral of ``smoothstep7`` from 0 to x (x in [0, 1]; 1/2 at 1)."""
    x = np.clip(x, 0.0, 1.0)
    return np.asarray(x**5 * (7.0 - 14.0 * x + 10.0 * x * x - 2.5 * x**3), dtype=float)


def trapezoid7(u: Array, duration: float, ramp: float) -> Array:
    """0 -> 1 over [0, duration]: a speed profile that rises along ``smoothstep7`` for
    ``ramp`` seconds, cruises, and falls the same way (ramp at most duration / 2). The speed
    and its first three derivatives are continuous; the cruise speed is 1 / (duration - ramp).
    """
    u = np.asarray(u, dtype=float)
    r = min(float(ramp), 0.5 * duration)
    if r <= 0.0:
        return np.asarray(np.clip(u / duration, 0.0, 1.0), dtype=float)
    head = r * _smoothstep7_integral(u / r)
    mid = 0.5 * r + (u - r)
    tail = (duration - r) - r * _smoothstep7_integral((duration - u) / r)
    out = np.where(u < r, head, np.where(u > duration - r, tail, mid)) / (duration - r)
    return np.asarray(np.clip(out, 0.0, 1.0), dtype=float)


def slerp(a: Array, b: Array, w: Array) -> Array:
    """Spherical interpolation between unit vectors, row-wise."""
    dot = np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)
    ang = np.arccos(dot)[..., None]
    s = np.sin(ang)
    w = np.asarray(w, dtype=float)[..., None]
    small = s < 1e-12
    s_safe = np.where(small, 1.0, s)
    out = np.where(
        small, a * (1 - w) + b * w, (np.sin((1 - w) * ang) * a + np.sin(w * ang) * b) / s_safe
    )
    return np.asarray(out / np.linalg.norm(out, axis=-1, keepdims=True), dtype=float)


def atm_ppm(temp_c: Array, pressure_hpa: Array, humidity_pct: Array) -> Array:
    """DESIGN §4 first velocity correction (ppm), vectorised (fusion.atmosphere.ppm_tm30)."""
    x = 7.5 * temp_c / (237.3 + temp_c) + 0.7857
    scale = 1.0 + atmosphere.ALPHA_PER_C * temp_c
    return np.asarray(
        atmosphere.K1_TM30
        - (
            atmosphere.K2_TM30 * pressure_hpa / scale
            - atmosphere.HUMIDITY_COEF * humidity_pct / scale * 10.0**x
        ),
        dtype=float,
    )


@dataclass
class BodyState:
    """Positions (F, m), angles (rad, 3-1-2) and their first two time derivatives."""

    t: Array
    pos: Array
    vel: Array
    acc: Array
    ypr: Array
    ypr_d: Array
    ypr_dd: Array

    @property
    def mat(self) -> Array:
        return att.mat_from_ypr(self.ypr)


class Trajectory:
    """A body: a spline of its plan plus perturbations (each a SinusoidSum on 6 columns).

    ``vibration`` are further perturbations of high frequency (structural vibration): they
    are part of the trajectory like the others, and listed apart so that the IMU increments
    can integrate them analytically (``simulator.inertial``)."""

    def __init__(
        self,
        t_grid: Array,
        pos: Array,
        ypr: Array,
        perturbations: list[tuple[SinusoidSum, Array]],
        vibration: list[tuple[SinusoidSum, Array]] | None = None,
    ) -> None:
        self._pos = make_interp_spline(t_grid, pos, k=5)
        self._ypr = make_interp_spline(t_grid, ypr, k=5)
        self._d = [
            (self._pos.derivative(1), self._ypr.derivative(1)),
            (self._pos.derivative(2), self._ypr.derivative(2)),
        ]
        self.vibration = list(vibration or [])
        self.perturbations = list(perturbations) + self.vibration

    def _pert(self, t: Array, up_to: int, vib: list[Array] | None = None) -> list[Array]:
        out = [np.zeros((t.size, 6)) for _ in range(up_to + 1)]
        n_base = len(self.perturbations) - len(self.vibration)
        for i, (proc, shape) in enumerate(self.perturbations):
            if vib is not None and i >= n_base:
                continue
            for d, v in enumerate(proc.eval3(t, up_to)):
                out[d] += v @ shape
        if vib is not None:
            for d in range(up_to + 1):
                out[d] += vib[d]
        return out

    def vibration_eval(self, t: Array) -> list[Array]:
        """[value, first, second derivative] (each (N, 6)) of the vibration terms alone."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = [np.zeros((t.size, 6)) for _ in range(3)]
        for proc, shape in self.vibration:
            for d, v in enumerate(proc.eval3(t, 2)):
                out[d] += v @ shape
        return out

    def state(self, t: Array, vib: list[Array] | None = None) -> BodyState:
        """Positions, angles and their derivatives at t (``vib``: the vibration's
        ``vibration_eval(t)``, when the caller has it already)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        vals = [np.hstack([self._pos(t), self._ypr(t)])]
        for dp, dy in self._d:
            vals.append(np.hstack([dp(t), dy(t)]))
        for d, p in enumerate(self._pert(t, 2, vib)):
            vals[d] = vals[d] + p
        v0, v1, v2 = vals
        return BodyState(t, v0[:, :3], v1[:, :3], v2[:, :3], v0[:, 3:], v1[:, 3:], v2[:, 3:])

    def pose(self, t: Array) -> tuple[Array, Array]:
        """(pos (N,3), ypr (N,3)) only."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        v = np.hstack([self._pos(t), self._ypr(t)]) + self._pert(t, 0)[0]
        return v[:, :3], v[:, 3:]


def _rng_for(seed: int, label: str) -> np.random.Generator:
    return np.random.default_rng([seed, *label.encode()])


ARCSEC = math.pi / (180.0 * 3600.0)


def vibration_process(
    rng: np.random.Generator,
    accel_rms: Array,
    angle_rms: Array,
    f_min_hz: float,
    f_max_hz: float,
    n_terms: int,
    t_ref: float,
) -> SinusoidSum:
    """Broadband structural vibration on 6 columns (x, y, z in m; yaw, pitch, roll in rad).

    Frequencies uniform in [f_min, f_max] (a flat acceleration spectrum), one set for all
    columns, independent phases. Every term has the same acceleration amplitude, so a
    term's displacement is its acceleration / (2 pi f)^2. Translations are scaled so that
    the RMS acceleration of column j is ``accel_rms[j]`` (m/s^2), rotations so that the RMS
    angle is ``angle_rms[j]`` (rad)."""
    f = np.sort(rng.uniform(f_min_hz, f_max_hz, n_terms))
    w = 2.0 * math.pi * f
    shape = 1.0 / (w * w)  # displacement per unit acceleration amplitude
    unit_a = math.sqrt(2.0 / n_terms)  # acceleration amplitude of a unit-RMS sum
    unit_x = 1.0 / math.sqrt(0.5 * float(np.sum(shape * shape)))  # same for the angle
    amp = np.empty((n_terms, 6))
    amp[:, :3] = np.outer(shape * unit_a, np.asarray(accel_rms, dtype=float))
    amp[:, 3:] = np.outer(shape * unit_x, np.asarray(angle_rms, dtype=float))
    phase = rng.uniform(0.0, 2.0 * math.pi, (n_terms, 6))
    return SinusoidSum(w, amp, phase, t_ref)


def vibration_from(
    table: dict[str, Any] | None, seed: int, t_ref: float
) -> tuple[SinusoidSum, float] | None:
    """The cabin's vibration of a scenario's ``[cabin.vibration]`` table (None: off) and
    the share of it the Stewart platform carries."""
    if not table:
        return None
    acc = np.asarray(table.get("accel_rms_mps2", [0.0] * 3), dtype=float)
    ang = np.asarray(table.get("angle_rms_arcsec", [0.0] * 3), dtype=float) * ARCSEC
    if not (np.any(acc > 0.0) or np.any(ang > 0.0)):
        return None
    proc = vibration_process(
        _rng_for(seed, "cabin-vibration"),
        acc,
        ang,
        float(table["f_min_hz"]),
        float(table["f_max_hz"]),
        int(table["n_terms"]),
        t_ref,
    )
    return proc, float(table.get("stewart_share", 1.0))


class FeedSupportTruth:
    """Plan and truth of the feed support system over [t_begin, t_end] (UTC POSIX s)."""

    def __init__(
        self,
        scn: Scenario,
        cfg: FeedNavConfig,
        seed: int = 0,
        t_begin: float | None = None,
        t_end: float | None = None,
        t_ref: float | None = None,
    ) -> None:
        self.scn, self.cfg, self.seed = scn, cfg, seed
        d = scn.data
        self.t_begin = scn.t_begin if t_begin is None else t_begin
        self.t_end = scn.t_end if t_end is None else t_end
        self.t_ref = self.t_begin if t_ref is None else t_ref
        g = cfg.geometry
        self.r_f = g.focal_radius_m
        ab = g.ab_rotator
        self.pivot_c = np.asarray(ab.pivot_c_m, dtype=float)
        self.base_offset = np.asarray(ab.base_offset_m, dtype=float)
        st = g.stewart
        self.base_joints = np.asarray(st.base_joints_m, dtype=float)
        self.platform_joints = np.asarray(st.platform_joints_m, dtype=float)
        self.home = np.asarray(st.home_s_in_base_m, dtype=float)
        ox, oy, oz = (float(v) for v in cfg.site.origin_ecef_m)
        self.origin_ecef: tuple[float, float, float] = (ox, oy, oz)
        plan = d["plan"]
        self.yaw0 = math.radians(float(plan["yaw_deg"]))
        self.tilt_share = float(plan["cabin_tilt_share"])
        self.cabin_max_incl = math.radians(
            min(float(plan["cabin_max_inclination_deg"]), g.cabin_max_inclination_deg)
        )

        margin = 2.0
        step = float(plan["grid_s"])
        n = math.ceil((self.t_end - self.t_begin + 2 * margin) / step) + 1
        self.t_grid: Array = self.t_begin - margin + step * np.arange(n, dtype=float)
        self._sky_setup(margin)
        self._slew_setup()
        s_hat = self.pointing(self.t_grid)
        cab_pos, cab_ypr, st_pos, st_ypr = self._plan(s_hat)
        self._plan_s = CubicSpline(self.t_grid, s_hat)

        te = d["cabin"]["tracking_error"]
        rng = _rng_for(seed, "cabin-tracking")
        sig = np.array(
            [
                te["sigma_xy_mm"] * 1e-3,
                te["sigma_xy_mm"] * 1e-3,
                te["sigma_z_mm"] * 1e-3,
                math.radians(te["sigma_yaw_deg"]),
                math.radians(te["sigma_tilt_deg"]),
                math.radians(te["sigma_tilt_deg"]),
            ]
        )
        cab_pert: list[tuple[SinusoidSum, Array]] = [
            (
                band_process(
                    rng, sig, te["f_min_hz"], te["f_max_hz"], int(te["n_terms"]), self.t_ref
                ),
                np.eye(6),
            )
        ]
        gain = float(d["wind"]["mode_gain"])
        for i, m in enumerate(d["cabin"].get("modes", [])):
            shape = (
                np.concatenate(
                    [
                        np.asarray(m["sigma_pos_mm"], float) * 1e-3,
                        np.radians(np.asarray(m["sigma_att_deg"], float)),
                    ]
                )
                * gain
            )
            proc = mode_process(
                _rng_for(seed, f"mode{i}"),
                np.ones(1),
                float(m["freq_hz"]),
                float(m["damping"]),
                int(d["wind"]["n_terms_per_mode"]),
                self.t_ref,
            )
            cab_pert.append((proc, shape[None, :]))
        ce = d["stewart"]["control_error"]
        sig_s = np.array([ce["sigma_pos_mm"] * 1e-3] * 3 + [math.radians(ce["sigma_att_deg"])] * 3)
        st_pert = [
            (
                band_process(
                    _rng_for(seed, "stewart-control"),
                    sig_s,
                    ce["f_min_hz"],
                    ce["f_max_hz"],
                    int(ce["n_terms"]),
                    self.t_ref,
                ),
                np.eye(6),
            )
        ]
        cab_vib: list[tuple[SinusoidSum, Array]] = []
        st_vib: list[tuple[SinusoidSum, Array]] = []
        vib = vibration_from(d["cabin"].get("vibration"), seed, self.t_ref)
        if vib is not None:
            proc_v, share = vib
            cab_vib.append((proc_v, np.eye(6)))
            if share > 0.0:
                # carried rigidly through the A-B rotator and the legs (far below their
                # structural modes); the lever-arm term (arcseconds times metres) left out
                st_vib.append((proc_v, share * np.eye(6)))
        self.cabin_plan = Trajectory(self.t_grid, cab_pos, cab_ypr, [])
        self.stewart_plan = Trajectory(self.t_grid, st_pos, st_ypr, [])
        self.cabin = Trajectory(self.t_grid, cab_pos, cab_ypr, cab_pert, cab_vib)
        self.stewart = Trajectory(self.t_grid, st_pos, st_ypr, st_pert, st_vib)
        w = d["weather"]
        self._wobble = band_process(
            _rng_for(seed, "weather"),
            np.array([w["temp_wobble_c"], w["pressure_wobble_hpa"], w["humidity_wobble_pct"]]),
            1.0 / 1800.0,
            1.0 / 300.0,
            8,
            self.t_ref,
        )

    # -- plan -----------------------------------------------------------------------------

    def _sky_setup(self, margin: float) -> None:
        src = self.scn.data["source"]
        step = float(src["sky_step_s"])
        n = math.ceil((self.t_end - self.t_begin + 2 * margin + 2 * step) / step) + 1
        t: Array = self.t_begin - margin - step + step * np.arange(n, dtype=float)

        def track(offset: float) -> CubicSpline:
            az, za = source_az_za(
                str(src["ra"]),
                str(src["dec"]),
                t + offset,
                self.origin_ecef,
                str(src.get("frame", "icrs")),
            )
            return CubicSpline(t, unit_from_az_za(az, za))

        # sky_offset_s: the sky is seen at t + offset (live runs replay the scenario's sky now)
        self.sky_offset_s = float(src.get("sky_offset_s", 0.0))
        self._sky = track(self.sky_offset_s)
        prev = self.scn.data["slew"].get("from_sky_offset_s")
        self._sky_prev = None if prev is None else track(float(prev))

    def source_unit(self, t: Array) -> Array:
        """Unit vector to the source in F (from astropy, splined)."""
        s = self._sky(np.asarray(t, dtype=float))
        return np.asarray(s / np.linalg.norm(s, axis=-1, keepdims=True), dtype=float)

    def source_az_za(self, t: Array) -> tuple[Array, Array]:
        return az_za_from_unit(self.source_unit(t))

    def _slew_setup(self) -> None:
        """The slew's window and profile; with ``fit_max_speed`` its duration is fitted so
        that the planned cabin's peak speed is ``max_speed_mps``."""
        sl = self.scn.data["slew"]
        t0 = self.scn.t_start
        self.slew_profile = str(sl.get("profile", "smoothstep"))
        if self.slew_profile not in ("smoothstep", "trapezoid"):
            raise ValueError(f"slew profile {self.slew_profile!r}: smoothstep or trapezoid")
        self.slew_ramp_s = float(sl.get("ramp_s", 0.0))
        self.slew_a = t0 + float(sl["start_s"])
        self.slew_b = t0 + float(sl["end_s"])
        if bool(sl.get("fit_max_speed", False)):
            self.slew_b = self._fit_slew_end(float(sl["max_speed_mps"]))

    def _slew_weight(self, t: Array, a: float, b: float) -> Array:
        if self.slew_profile == "trapezoid":
            return trapezoid7(np.asarray(t, dtype=float) - a, b - a, self.slew_ramp_s)
        return smoothstep7((np.asarray(t, dtype=float) - a) / (b - a))

    def planned_cabin_speed(
        self, t: Array, a: float | None = None, b: float | None = None
    ) -> Array:
        """Speed (m/s) of the planned cabin at times t (for a slew over [a, b])."""
        t = np.asarray(t, dtype=float)
        a = self.slew_a if a is None else a
        b = self.slew_b if b is None else b
        pos = self._plan(self._pointing(t, a, b))[0]
        return np.asarray(np.linalg.norm(np.gradient(pos, t, axis=0), axis=1), dtype=float)

    def _fit_slew_end(self, v_max: float) -> float:
        a, b = self.slew_a, self.slew_b
        ramp = self.slew_ramp_s if self.slew_profile == "trapezoid" else 0.0
        for _ in range(20):
            tt = np.arange(a - 1.0, b + 1.0, 0.05)
            v = float(np.max(self.planned_cabin_speed(tt, a, b)))
            r = min(ramp, 0.5 * (b - a))
            # the cruise (or the smoothstep's peak) speed scales as 1 / (duration - ramp)
            b_new = a + r + (b - a - r) * v / v_max
            if abs(b_new - b) < 1e-4:
                return b_new
            b = b_new
        return b

    def _pointing(self, t: Array, a: float, b: float) -> Array:
        sl = self.scn.data["slew"]
        t = np.asarray(t, dtype=float)
        if self._sky_prev is not None:  # coming from the same source's earlier track (live)
            prev = self._sky_prev(t)
            prev = prev / np.linalg.norm(prev, axis=-1, keepdims=True)
        else:
            prev = unit_from_az_za(
                np.full(t.shape, math.radians(sl["from_az_deg"])),
                np.full(t.shape, math.radians(sl["from_za_deg"])),
            )
        return slerp(prev, self.source_unit(t), self._slew_weight(t, a, b))

    def pointing(self, t: Array) -> Array:
        """The pointed direction: the previous pointing, a smooth slew, then the source.

        The slew blends the two with a 7th-order smoothstep (zero velocity, acceleration and
        jerk at both ends when the previous pointing is fixed), or with ``trapezoid7`` (smooth
        ramps and a cruise) when ``[slew] profile = "trapezoid"``."""
        return self._pointing(t, self.slew_a, self.slew_b)

    def planned_pointing(self, t: Array) -> Array:
        s = self._plan_s(np.asarray(t, dtype=float))
        return np.asarray(s / np.linalg.norm(s, axis=-1, keepdims=True), dtype=float)

    def _plan(self, s_hat: Array) -> tuple[Array, Array, Array, Array]:
        st_pos = -self.r_f * s_hat
        st_ypr = att.tilt_ypr(s_hat, self.yaw0)
        az, za = az_za_from_unit(s_hat)
        zc = np.minimum(self.tilt_share * za, self.cabin_max_incl)
        cab_ypr = att.tilt_ypr(unit_from_az_za(az, zc), self.yaw0)
        mat_c = att.mat_from_ypr(cab_ypr)
        mat_ab = self.ab_matrix(self.ab_angles(mat_c, s_hat))
        arm = self.pivot_c + np.einsum("nij,j->ni", mat_ab, self.base_offset + self.home)
        cab_pos = st_pos - np.einsum("nij,nj->ni", mat_c, arm)
        # keep yaw continuous for the spline
        cab_ypr[:, 0] = np.unwrap(cab_ypr[:, 0])
        st_ypr[:, 0] = np.unwrap(st_ypr[:, 0])
        return cab_pos, cab_ypr, st_pos, st_ypr

    # -- kinematic chain ------------------------------------------------------------------

    @staticmethod
    def ab_angles(mat_Fc: Array, axis_F: Array) -> Array:
        """A, B (rad) that put the base's z axis on ``axis_F``: Rx(A) Ry(B) e_z = mat_cF axis."""
        v = np.einsum("nji,nj->ni", mat_Fc, axis_F)
        b = np.arcsin(np.clip(v[:, 0], -1.0, 1.0))
        a = np.arctan2(-v[:, 1], v[:, 2])
        return np.stack([a, b], axis=-1)

    @staticmethod
    def ab_matrix(ab: Array) -> Array:
        return att.rot_x(ab[:, 0]) @ att.rot_y(ab[:, 1])

    def chain(self, t: Array) -> dict[str, Array]:
        """A-B angles, Stewart pose in its base and the leg lengths from the true poses."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        c_pos, c_ypr = self.cabin.pose(t)
        s_pos, s_ypr = self.stewart.pose(t)
        mat_c = att.mat_from_ypr(c_ypr)
        mat_s = att.mat_from_ypr(s_ypr)
        ab = self.ab_angles(mat_c, self.planned_pointing(t))
        mat_ab = self.ab_matrix(ab)
        base_pos_c = self.pivot_c + np.einsum("nij,j->ni", mat_ab, self.base_offset)
        base_pos = c_pos + np.einsum("nij,nj->ni", mat_c, base_pos_c)
        mat_base = mat_c @ mat_ab
        mat_base_s = np.swapaxes(mat_base, -1, -2) @ mat_s
        pos_base_s = np.einsum("nji,nj->ni", mat_base, s_pos - base_pos)
        legs = self.leg_lengths(pos_base_s, mat_base_s)
        return {"ab": ab, "legs": legs, "pos_base_s": pos_base_s, "mat_base_s": mat_base_s}

    def leg_lengths(self, pos_base_s: Array, mat_base_s: Array) -> Array:
        joints = (
            pos_base_s[:, None, :]
            + np.einsum("nij,kj->nki", mat_base_s, self.platform_joints)
            - self.base_joints[None]
        )
        return np.asarray(np.linalg.norm(joints, axis=-1), dtype=float)

    # -- weather --------------------------------------------------------------------------

    def weather(self, t: Array) -> tuple[Array, Array, Array]:
        """True air temperature (C), pressure (hPa), relative humidity (%)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        wob = self._wobble.eval(t)
        w = self.scn.data["weather"]
        h = (t - self.scn.t_start) / 3600.0
        temp = w["temp_c"] + w["temp_drift_c_per_h"] * h + wob[:, 0]
        pres = w["pressure_hpa"] + w["pressure_drift_hpa_per_h"] * h + wob[:, 1]
        hum = np.clip(w["humidity_pct"] + w["humidity_drift_pct_per_h"] * h + wob[:, 2], 1.0, 100.0)
        return temp, pres, hum

    def atm_ppm(self, t: Array) -> Array:
        """The true first velocity correction dD1 (ppm) along the lines of sight."""
        temp, pres, hum = self.weather(t)
        return atm_ppm(temp, pres, hum)

    # -- bookkeeping ----------------------------------------------------------------------

    def describe(self) -> dict[str, Any]:
        return {
            "t_begin": self.t_begin,
            "t_end": self.t_end,
            "seed": self.seed,
            "focal_radius_m": self.r_f,
        }
