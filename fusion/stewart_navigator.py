"""The Stewart manipulator's navigator: TS/SINS with the kinematic chain as yaw and fallback.

Inputs, each at its own time: the Stewart SINS (``feed_imu``), every total station's Hz, V and
slope distance on its prism (``feed_ts``, one measurement per observation through the prism's
lever arm, distances corrected for the atmosphere of the latest ``feed_weather``), the A-B
encoder angles and leg lengths (``feed_actuators``) and the cabin's pose (``feed_cabin``).
The chain cabin o A-B o Stewart forward kinematics gives a pose with its propagated
covariance; it starts the filter (the Stewart rides on a swaying cabin, where a gyrocompass
cannot settle) and is a measurement of the attitude (the paper's yaw extrapolation) and,
without total stations, of the position.

Modes: ``aligning`` (until ``fine_align_s`` after the start), ``ts_ins`` (a total station was
used within ``ts_timeout_s``), ``kinematic`` (TS lost, the chain carries the pose), ``ins_only``
(nothing aiding, for at most ``ins_only_limit_s`` and within the sigma limits), ``invalid``.
While total stations are used the chain's position is calibrated against the filter (slowly,
``calibration_tau_s``) so that the kinematic mode carries on without a step; after a change
of mode the corrections of the filter reach the published pose smoothly (``blend_tau_s``),
so that no switch makes it jump.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from fusion.atmosphere import corrected_distance, ppm_tm30, weather_is_plausible
from fusion.earth import FAST_ORIGIN_ECEF, FastFrame
from fusion.earth import radii as earth_radii
from fusion.error_model import ImuErrorSpec, initial_covariance
from fusion.ins_filter import InsFilter, InsFilterConfig
from fusion.measurements import MeasurementModel, PoseMeasurement
from fusion.rotation import (
    mat_from_quat,
    mat_from_rotvec,
    mat_from_ypr,
    quat_from_mat,
    rotvec_from_mat,
    ypr_from_mat,
)
from fusion.stewart import ABRotatorParams, ChainPose, FkResult, StewartParams, chain_pose
from fusion.ts_measurements import (
    ARCSEC,
    Station,
    TsObservationModel,
    make_station,
    position_from_observation,
)
from fusion.types import (
    ActuatorSample,
    ImuSample,
    Mode,
    NavEstimate,
    NavStatus,
    SourceCounters,
    TsObservation,
    Vec3,
    WeatherSample,
)

Array = NDArray[np.float64]
GOOD_RC = 0
REDUCED_RC = (1283, 1284)


def _reference_stations() -> tuple[StationConfig, ...]:
    piers = (
        (100.0, 20.0),
        (150.0, 80.0),
        (200.0, 140.0),
        (230.0, 200.0),
        (130.0, 260.0),
        (180.0, 320.0),
    )
    prisms = ("p1", "p1", "p1", "p1", "p2", "p3")
    out = []
    for i, ((r, az), prism) in enumerate(zip(piers, prisms, strict=True)):
        z = -math.sqrt(300.0**2 - r**2) - 5.0 + 1.5
        a = math.radians(az)
        out.append(
            StationConfig(
                f"ts{i + 1}",
                (r * math.sin(a), r * math.cos(a), z),
                float((37 * (i + 1)) % 360),
                prism,
            )
        )
    return tuple(out)


def _reference_prisms() -> dict[str, Vec3]:
    c, s = math.cos, math.sin
    r = math.radians
    return {
        "p1": (0.0, 0.0, -0.4),
        "p2": (1.2 * c(r(210)), 1.2 * s(r(210)), -0.4),
        "p3": (1.2 * c(r(330)), 1.2 * s(r(330)), -0.4),
    }


@dataclass(frozen=True)
class StationConfig:
    """One total station: centre in F, azimuth of its Hz zero, prism, data-sheet noise."""

    name: str
    pos_F: Vec3
    hz_zero_azimuth_deg: float
    prism: str
    angle_sigma_arcsec: float = 0.5
    distance_sigma_mm: float = 0.5
    distance_sigma_ppm: float = 1.0


@dataclass(frozen=True)
class StewartNavigatorConfig:
    """Everything the Stewart navigator needs, in plain numbers (the service maps the TOML)."""

    stations: tuple[StationConfig, ...] = field(default_factory=_reference_stations)
    prisms_s: dict[str, Vec3] = field(default_factory=_reference_prisms)
    origin_ecef: Vec3 = FAST_ORIGIN_ECEF
    imu_rotation_ypr_deg: Vec3 = (0.0, 0.0, 0.0)
    imu_lever_s: Vec3 = (0.3, 0.0, 0.1)
    imu_spec: ImuErrorSpec = field(default_factory=ImuErrorSpec)
    ab: ABRotatorParams = field(default_factory=ABRotatorParams)
    stewart: StewartParams = field(default_factory=StewartParams)
    ab_sigma_arcsec: float = 0.4
    leg_sigma_mm: float = 1.0
    gate_probability: float = 0.9999
    latency_horizon_s: float = 0.4
    ts_timeout_s: float = 6.0
    chain_timeout_s: float = 2.0
    imu_timeout_s: float = 0.1
    ins_only_limit_s: float = 60.0
    max_sigma_position_m: float = 0.05
    max_sigma_attitude_deg: float = 0.5
    fine_align_s: float = 60.0
    min_align_s: float = 10.0
    aligned_sigma_pos_m: float = 0.003
    aligned_sigma_att_deg: float = 0.05
    use_ts_angles: bool = True
    reduced_accuracy_scale: float = 3.0
    weather_max_age_s: float = 600.0
    no_weather_ppm_sigma: float = 30.0
    chain_rate_ts_hz: float = 1.0
    chain_rate_kinematic_hz: float = 10.0
    chain_att_floor_deg: float = 0.01
    chain_att_floor_ts_deg: float = 0.05
    chain_pos_floor_m: float = 0.5e-3
    cabin_max_age_s: float = 0.3
    calibrate_chain: bool = True
    calibration_tau_s: float = 30.0
    cabin_error_tau_s: float = 60.0
    lockout_count: int = 12
    reopen_sigma_m: float = 0.02
    blend_tau_s: float = 1.0
    blend_window_s: float = 10.0
    init_sigma_vel_mps: float = 0.05
    ts_init_window_s: float = 3.0
    ts_init_sigma_att_deg: float = 1.0
    ts_init_sigma_pos_m: float = 0.03
    ts_init_sigma_vel_mps: float = 0.3


class StewartNavigator:
    """SINS of the Stewart platform aided by total stations and the kinematic chain."""

    def __init__(self, cfg: StewartNavigatorConfig | None = None) -> None:
        self.cfg = cfg = cfg or StewartNavigatorConfig()
        self.frame = FastFrame(cfg.origin_ecef)
        self.stations: dict[str, Station] = {
            s.name: make_station(
                self.frame,
                s.name,
                s.pos_F,
                s.hz_zero_azimuth_deg,
                s.prism,
                s.angle_sigma_arcsec,
                s.distance_sigma_mm,
                s.distance_sigma_ppm,
            )
            for s in cfg.stations
        }
        y, p, r = (math.radians(v) for v in cfg.imu_rotation_ypr_deg)
        self._mat_si = mat_from_ypr(y, p, r)  # sensor frame i -> body s
        self._lever_s = np.asarray(cfg.imu_lever_s, dtype=float)
        # the body origin and the prisms as lever arms from the IMU, in the sensor frame
        self._origin_b = self._mat_si.T @ (-self._lever_s)
        self._prism_b = {
            k: self._mat_si.T @ (np.asarray(v, dtype=float) - self._lever_s)
            for k, v in cfg.prisms_s.items()
        }
        self._filter_cfg = InsFilterConfig(
            spec=cfg.imu_spec,
            gate_probability=cfg.gate_probability,
            history_s=cfg.latency_horizon_s + 0.2,
        )
        self.filter: InsFilter | None = None
        self.counters: dict[str, SourceCounters] = {n: SourceCounters() for n in self.stations}
        self.counters["chain"] = SourceCounters()
        self.counters["weather"] = SourceCounters()
        self._t_imu: float | None = None
        self._t_init: float | None = None
        self._ppm: float | None = None
        self._t_weather: float | None = None
        self._cabin: deque[NavEstimate] = deque(maxlen=64)
        self._act: ActuatorSample | None = None
        self._fk_warm: FkResult | None = None
        self._t_chain_last = -math.inf
        self._chain_att_only = True
        self._blend_until = -math.inf
        self._t_ts_used: float | None = None
        self._t_chain_used: float | None = None
        self._t_aid: float | None = None
        self._mode = Mode.INVALID
        self._mode_since: float | None = None
        self._t_mode_change = -math.inf
        self._calib = np.zeros(3)
        self._cab_pos_var = np.zeros(3)
        self._calib_var = 0.0
        self._calib_t: float | None = None
        self._blend_pos = np.zeros(3)
        self._blend_att = np.zeros(3)
        self._nis: deque[float] = deque(maxlen=200)
        self._last: NavEstimate | None = None
        self._t_other: float | None = None
        self._fn_key: tuple[float, float] | None = None
        self._blending = False
        self._src_cache: tuple[float, tuple[str, ...]] = (-math.inf, ())
        self._mat_Fn = np.eye(3)
        self._sig_key: tuple[object, Vec3 | None, Vec3 | None] = (None, None, None)
        self.resets = 0
        self.imu_gaps = 0
        self.reopenings = 0
        self._init_fixes: dict[str, deque[tuple[float, Array]]] = {}
        self._var_corr: Array | None = None
        self._ts_rejected_row = 0
        self._chain_rejected_row = 0
        self.last_reset_reason: str | None = None

    # ---------------------------------------------------------------------------- inputs
    def feed_imu(self, s: ImuSample) -> NavEstimate | None:
        if not s.valid or not all(math.isfinite(v) for v in (*s.dtheta, *s.dvel, s.t, s.dt)):
            return self._last
        if self._t_imu is not None and s.t <= self._t_imu:
            return self._last
        if self._t_imu is not None and s.t - self._t_imu > max(1.0, 20 * self.cfg.imu_timeout_s):
            self._reset("IMU gap of %.1f s" % (s.t - self._t_imu))
        self._t_imu = s.t
        if self.filter is None or self._t_init is None:
            self._try_init(s)
            return None
        if s.gap > 0:
            # the missing frames' increments are lost: bridge them at this frame's rates
            k = float(s.gap + 1)
            s = replace(
                s,
                dt=s.dt * k,
                dtheta=(s.dtheta[0] * k, s.dtheta[1] * k, s.dtheta[2] * k),
                dvel=(s.dvel[0] * k, s.dvel[1] * k, s.dvel[2] * k),
            )
            self.imu_gaps += s.gap
        self.filter.propagate(s)
        self._decay_blend(s.dt)
        self._chain_step()
        self._update_mode()
        self._last = self._publish()
        return self._last

    def feed_ts(self, o: TsObservation) -> None:
        self._note_time(o.t_rx if o.t_rx > 0.0 else o.t)
        c = self.counters.get(o.station)
        st = self.stations.get(o.station)
        if c is None or st is None:
            self.counters.setdefault(o.station, SourceCounters()).refused_quality += 1
            return
        if o.rc != GOOD_RC and o.rc not in REDUCED_RC:
            c.refused_quality += 1
            return
        if not all(math.isfinite(v) for v in (o.t, o.hz_rad, o.v_rad, o.slope_m, o.ppm_set)) or (
            o.slope_m <= 0.0 or not 0.0 < o.v_rad < math.pi
        ):
            c.refused_quality += 1
            return
        if self._t_init is None or self._t_imu is None:
            self._keep_for_init(st, o)
            return
        if o.t < self._t_imu - self.cfg.latency_horizon_s:
            c.too_old += 1
            return
        if o.t > self._t_imu + 0.05:
            c.refused_quality += 1  # from the future: a clock problem
            return
        if self._mode != Mode.TS_INS:
            self._start_blend(self._t_imu)  # total stations (re)take the position over
            if self._var_corr is not None:  # widen to what the chain really knew
                self._floor_position(self._var_corr)
                self._var_corr = None
        scale = self.cfg.reduced_accuracy_scale if o.rc in REDUCED_RC else 1.0
        ppm_sigma = 0.0
        ppm = self._ppm_at(o.t)
        if ppm is None:
            ppm_sigma = self.cfg.no_weather_ppm_sigma
        model = TsObservationModel(
            frame=self.frame,
            station=st,
            lever_b=self._prism_b[st.prism],
            hz_rad=o.hz_rad,
            v_rad=o.v_rad,
            slope_reported_m=o.slope_m,
            ppm_set=o.ppm_set,
            ppm_atm=ppm,
            ppm_sigma=ppm_sigma,
            sigma_scale=scale,
            use_angles=self.cfg.use_ts_angles,
            name=st.name,
        )
        res = self._update(o.t, model)
        if res is None:
            c.too_old += 1
            return
        accepted, rejected = res
        if accepted:
            c.used += 1
            c.last_t = o.t
            self._t_ts_used = o.t if self._t_ts_used is None else max(self._t_ts_used, o.t)
            self._t_aid = self._t_ts_used if self._t_aid is None else max(self._t_aid, o.t)
        if rejected:
            c.rejected_gate += 1
        if accepted and not rejected:
            self._ts_rejected_row = 0
        elif rejected:
            self._ts_rejected_row += 1
            if self._ts_rejected_row >= self.cfg.lockout_count:
                self._open_position(f"total stations rejected {self._ts_rejected_row} in a row")

    def feed_weather(self, w: WeatherSample) -> None:
        self._note_time(w.t)
        c = self.counters["weather"]
        if not weather_is_plausible(w.temp_c, w.pressure_hpa, w.humidity_pct):
            c.refused_quality += 1
            return
        self._ppm = ppm_tm30(w.temp_c, w.pressure_hpa, min(100.0, max(0.0, w.humidity_pct)))
        self._t_weather = w.t
        c.used += 1
        c.last_t = w.t

    def feed_actuators(self, a: ActuatorSample) -> None:
        self._note_time(a.t)
        if not all(math.isfinite(v) for v in (a.t, *a.ab_rad, *a.legs_m)):
            self.counters["chain"].refused_quality += 1
            return
        if self._act is None or a.t >= self._act.t:
            self._act = a

    def feed_cabin(self, e: NavEstimate) -> None:
        self._note_time(e.t)
        if e.mode in (Mode.INVALID, Mode.ALIGNING):
            return
        if self._cabin and e.t <= self._cabin[-1].t:
            return
        self._cabin.append(e)

    # ---------------------------------------------------------------------------- outputs
    def estimate(self) -> NavEstimate | None:
        self._check_imu_silence()
        return self._last

    def _note_time(self, t: float) -> None:
        if math.isfinite(t) and (self._t_other is None or t > self._t_other):
            self._t_other = t

    def _check_imu_silence(self) -> None:
        """Other sensors run on while the IMU is silent: the pose is no longer valid."""
        if self._t_imu is None or self._t_other is None or self._last is None:
            return
        if self._t_other - self._t_imu > self.cfg.imu_timeout_s and self._mode != Mode.INVALID:
            self._set_mode(Mode.INVALID, self._t_other)
            self._last = replace(self._last, mode=Mode.INVALID)

    def status(self) -> NavStatus:
        self._check_imu_silence()
        sigp, siga = self._sigmas()
        nis = float(np.mean(self._nis)) if self._nis else None
        return NavStatus(
            body="stewart",
            mode=self._mode,
            mode_since=self._mode_since,
            sources=self._sources(),
            counters={k: _copy(v) for k, v in self.counters.items()},
            resets=self.resets,
            last_reset_reason=self.last_reset_reason,
            nis_mean=nis,
            sigma_pos_m=sigp,
            sigma_att_deg=siga,
            detail={
                "ppm": "none" if self._ppm is None else f"{self._ppm:.1f}",
                "chain_calibration_mm": ",".join(f"{1e3 * v:.2f}" for v in self._calib),
                "stations_used": ",".join(self._stations_used()),
                "reopenings": str(self.reopenings),
                "imu_gaps": str(self.imu_gaps),
            },
        )

    # ---------------------------------------------------------------------------- internals
    def _ppm_at(self, t: float) -> float | None:
        if self._ppm is None or self._t_weather is None:
            return None
        if abs(t - self._t_weather) > self.cfg.weather_max_age_s:
            return None
        return self._ppm

    def _update(self, t: float, model: MeasurementModel) -> tuple[bool, bool] | None:
        """Apply one measurement at its own time; (any block accepted, any rejected)."""
        assert self.filter is not None
        before = self._nominal_body()
        out = self.filter.update(t, model)
        if out.too_old:
            return None
        for name, v in out.nis.items():
            if name in out.accepted:
                self._nis.append(v)
        if out.applied and self._t_imu is not None and self._t_imu < self._blend_until:
            after = self._nominal_body()
            self._blending = True
            self._blend_pos += after[0] - before[0]
            self._blend_att += rotvec_from_mat(after[1] @ before[1].T)
        return bool(out.accepted), bool(out.rejected)

    def _nominal_body(self) -> tuple[Array, Array, Array]:
        """(pos_F, mat_Fs, vel_F) of the body origin from the filter's nominal state."""
        assert self.filter is not None
        sd = self.filter.sd
        key = (round(sd.lat, 8), round(sd.lon, 8))  # n turns against F by 1e-8 rad per 6 cm
        if key != self._fn_key:
            self._fn_key = key
            self._mat_Fn = self.frame.mat_Fn(sd.lat, sd.lon)
        mat_Fn = self._mat_Fn
        mat_Fb = mat_Fn @ mat_from_quat(sd.q)
        pos_imu = np.array(self.frame.geodetic_to_F_t(sd.lat, sd.lon, sd.h))
        vel_F = mat_Fn @ np.array((sd.ve, sd.vn, sd.vu))
        return pos_imu + mat_Fb @ self._origin_b, mat_Fb @ self._mat_si.T, vel_F

    def _decay_blend(self, dt: float) -> None:
        if not self._blending:
            return
        k = math.exp(-dt / self.cfg.blend_tau_s)
        self._blend_pos *= k
        self._blend_att *= k
        if (
            float(np.max(np.abs(self._blend_pos))) < 1e-7
            and float(np.max(np.abs(self._blend_att))) < 1e-9
        ):
            self._blend_pos[:] = 0.0
            self._blend_att[:] = 0.0
            self._blending = False

    def _cabin_at(self, t: float) -> NavEstimate | None:
        cab = self._cabin
        if not cab or t - cab[-1].t > self.cfg.cabin_max_age_s or t < cab[0].t:
            return None
        for i in range(len(cab) - 1, -1, -1):
            if cab[i].t <= t:
                return cab[i]
        return None

    def _chain(self, t_need: float | None = None) -> tuple[ChainPose, float] | None:
        a = self._act
        if a is None:
            return None
        if t_need is not None and abs(a.t - t_need) > self.cfg.cabin_max_age_s:
            return None
        e = self._cabin_at(a.t)
        if e is None:
            return None
        dt = a.t - e.t
        pos_c = np.asarray(e.pos_F, dtype=float) + dt * np.asarray(e.vel_F, dtype=float)
        mat_c = mat_from_quat(np.asarray(e.quat_Fb, dtype=float))
        sp = np.asarray(e.sigma_pos_m, dtype=float)
        sa = np.radians(np.asarray(e.sigma_att_deg, dtype=float))
        # the cabin's position error enters the chain one to one: kept apart (see _chain_step)
        self._cab_pos_var = sp**2
        cov_cab = np.diag(np.concatenate([np.zeros(3), sa**2]))
        cp = chain_pose(
            self.cfg.ab,
            self.cfg.stewart,
            pos_c,
            mat_c,
            a.ab_rad,
            np.asarray(a.legs_m, dtype=float),
            cov_cab,
            self.cfg.ab_sigma_arcsec * ARCSEC,
            self.cfg.leg_sigma_mm * 1e-3,
            self._fk_warm,
        )
        if cp is None:
            self.counters["chain"].refused_quality += 1
            self._fk_warm = None
            return None
        self._fk_warm = cp.fk
        return cp, a.t

    def _keep_for_init(self, st: Station, o: TsObservation) -> None:
        """Before the start, polar fixes of the prisms wait for a TS-only initialisation."""
        ppm = self._ppm_at(o.t)
        d = corrected_distance(o.slope_m, o.ppm_set, 0.0 if ppm is None else ppm)
        fixes = self._init_fixes.setdefault(st.prism, deque(maxlen=8))
        fixes.append((o.t, position_from_observation(st, o.hz_rad, o.v_rad, d)))

    def _init_from_ts(self, s: ImuSample) -> None:
        """No cabin pose: place and orient the platform on its prisms' latest polar fixes."""
        window = self.cfg.ts_init_window_s
        body, world = [], []
        for name, fixes in self._init_fixes.items():
            recent = [p for t, p in fixes if s.t - window <= t <= s.t + 0.05]
            if recent and name in self.cfg.prisms_s:
                body.append(np.asarray(self.cfg.prisms_s[name], dtype=float))
                world.append(np.mean(recent, axis=0))
        if len(body) < 3:
            return
        b = np.array(body)
        w = np.array(world)
        bc, wc = b.mean(axis=0), w.mean(axis=0)
        u, sv, vt = np.linalg.svd((w - wc).T @ (b - bc))
        if sv[1] < 1e-3 * sv[0]:
            return  # prisms (nearly) on a line: no attitude
        dfix = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(u @ vt)))])
        mat_Fs = u @ dfix @ vt
        pos_F = wc - mat_Fs @ bc
        self._start(
            s,
            pos_F,
            mat_Fs,
            np.zeros(3),
            self.cfg.ts_init_sigma_att_deg,
            self.cfg.ts_init_sigma_pos_m,
            self.cfg.ts_init_sigma_vel_mps,
        )

    def _try_init(self, s: ImuSample) -> None:
        got = self._chain(s.t)
        if got is None:
            self._init_from_ts(s)
            return
        cp, _ = got
        vel_F = np.asarray(self._cabin[-1].vel_F, dtype=float)
        sa = np.degrees(np.sqrt(np.diag(cp.cov)[3:6])) + 0.01
        sig_pos = float(np.sqrt(np.max(np.diag(cp.cov)[0:3] + self._cab_pos_var)))
        self._start(
            s, cp.pos_F, cp.mat_Fs, vel_F, float(np.max(sa)), sig_pos, self.cfg.init_sigma_vel_mps
        )

    def _start(
        self,
        s: ImuSample,
        pos_F: Array,
        mat_Fs: Array,
        vel_F: Array,
        sig_att_deg: float,
        sig_pos_m: float,
        sig_vel_mps: float,
    ) -> None:
        """Start the filter on a pose of the body origin in F."""
        mat_Fb = mat_Fs @ self._mat_si
        pos_imu_F = pos_F + mat_Fs @ self._lever_s
        lat, lon, h = self.frame.F_to_geodetic(pos_imu_F)
        mat_nF = self.frame.mat_Fn(lat, lon).T
        sa = math.radians(sig_att_deg)
        P0 = initial_covariance(self.cfg.imu_spec, (sa, sa, sa), sig_vel_mps, sig_pos_m, lat, h)
        self.filter = InsFilter(
            self._filter_cfg, s.t, lat, lon, h, mat_nF @ vel_F, quat_from_mat(mat_nF @ mat_Fb), P0
        )
        self._t_init = s.t
        self._init_fixes.clear()
        self._set_mode(Mode.ALIGNING, s.t)

    def _chain_step(self) -> None:
        t = self._t_imu
        if t is None:
            return
        ts_ok = self._t_ts_used is not None and t - self._t_ts_used < self.cfg.ts_timeout_s
        rate = self.cfg.chain_rate_ts_hz if ts_ok else self.cfg.chain_rate_kinematic_hz
        if t < self._t_chain_last + 1.0 / rate:
            return
        self._t_chain_last = t
        if not ts_ok and self._chain_att_only:
            self._start_blend(t)  # the chain takes over the position
        self._chain_att_only = ts_ok
        got = self._chain(t)
        if got is None:
            return
        cp, ta = got
        if ta < t - self.cfg.latency_horizon_s:
            self.counters["chain"].too_old += 1
            return
        cov = cp.cov.copy()
        # the cabin's attitude error is slow: with total stations (which see the attitude on
        # their three prisms) the chain's attitude is only a weak pull, mostly on the yaw
        floor = self.cfg.chain_att_floor_ts_deg if ts_ok else self.cfg.chain_att_floor_deg
        cov[3:6, 3:6] += np.eye(3) * math.radians(floor) ** 2
        pos_meas = cp.pos_F
        if ts_ok:
            if self.cfg.calibrate_chain:
                self._calibrate(cp, ta)
            # with total stations the chain speaks for the attitude only (yaw transfer)
            cov[0:3, 0:3] += np.eye(3) * 1.0
            cov[0:3, 3:6] = 0.0
            cov[3:6, 0:3] = 0.0
        else:
            # the cabin's error as a Gauss-Markov process: the offset calibrated against the
            # total stations fades, and its uncertainty grows back to the cabin's own
            if self._calib_t is None:
                rho = 0.0
            else:
                rho = math.exp(-max(0.0, ta - self._calib_t) / self.cfg.cabin_error_tau_s)
            pos_meas = cp.pos_F + rho * self._calib
            var_corr = self._cab_pos_var * (1.0 - rho**2) + self._calib_var * rho**2
            cov[0:3, 0:3] += np.diag(var_corr) + np.eye(3) * self.cfg.chain_pos_floor_m**2
        lat, lon, _ = self.frame.F_to_geodetic(pos_meas)
        mat_nF = self.frame.mat_Fn(lat, lon).T
        rot6 = np.zeros((6, 6))
        rot6[0:3, 0:3] = mat_nF
        rot6[3:6, 3:6] = mat_nF
        model = PoseMeasurement(
            lever_b=self._origin_b,
            pos_ecef=self.frame.F_to_ecef(pos_meas),
            mat_nb_meas=mat_nF @ cp.mat_Fs @ self._mat_si,
            cov=rot6 @ cov @ rot6.T,
            name="chain",
        )
        res = self._update(ta, model)
        c = self.counters["chain"]
        if res is None:
            c.too_old += 1
            return
        if res[0]:
            c.used += 1
            c.last_t = ta
            self._t_chain_used = ta
            if not ts_ok:
                self._t_aid = ta if self._t_aid is None else max(self._t_aid, ta)
                # the chain's error is correlated in time: the filter, which takes each chain
                # pose as independent, believes it has averaged it away; keep it apart
                self._var_corr = var_corr
        if res[1]:
            c.rejected_gate += 1
            self._chain_rejected_row += 1
            if self._chain_rejected_row >= self.cfg.lockout_count:
                self._open_position(f"chain rejected {self._chain_rejected_row} times in a row")
        else:
            self._chain_rejected_row = 0

    def _floor_position(self, var_m2: Array) -> None:
        """Raise the position variances (E, N, U in m^2) of the filter to at least ``var_m2``."""
        f = self.filter
        assert f is not None
        sd = f.sd
        rm, rn = earth_radii(sd.lat)
        scale = np.array([(rm + sd.h) ** 2, ((rn + sd.h) * math.cos(sd.lat)) ** 2, 1.0])
        # states 6, 7, 8 are dL, dlambda, dh; var_m2 is E, N, U
        want = np.array([var_m2[1], var_m2[0], var_m2[2]]) / scale
        d = np.diag(f.P)[6:9]
        add = np.maximum(want - d, 0.0)
        if np.any(add > 0.0):
            P = f.P.copy()
            P[6:9, 6:9] += np.diag(add)
            f.P = P

    def _open_position(self, reason: str) -> None:
        """The filter has locked itself out (every aiding rejected): widen it and say so."""
        self._ts_rejected_row = 0
        self._chain_rejected_row = 0
        self.reopenings += 1
        self.last_reset_reason = reason
        s = self.cfg.reopen_sigma_m
        self._floor_position(np.array([s * s, s * s, s * s]))
        if self._t_imu is not None:
            self._start_blend(self._t_imu)

    def _calibrate(self, cp: ChainPose, ta: float) -> None:
        """Low-pass the offset filter - chain (the cabin solution's slow error) while TS aid."""
        pos, _, _ = self._nominal_body()
        e = pos - cp.pos_F
        if self._calib_t is None:
            self._calib = e.copy()
            self._calib_var = float(np.max(np.diag(cp.cov)[0:3] + self._cab_pos_var))
        else:
            a = min(1.0, max(0.0, ta - self._calib_t) / self.cfg.calibration_tau_s)
            self._calib += a * (e - self._calib)
            white = float(np.max(np.diag(cp.cov)[0:3] + self._cab_pos_var))
            self._calib_var = (1 - a) ** 2 * self._calib_var + a**2 * white
        self._calib_t = ta

    def _update_mode(self) -> None:
        t = self._t_imu
        assert t is not None and self._t_init is not None
        sigp, siga = self._sigmas()
        ts_ok = self._t_ts_used is not None and t - self._t_ts_used < self.cfg.ts_timeout_s
        chain_ok = (
            self._t_chain_used is not None and t - self._t_chain_used < self.cfg.chain_timeout_s
        )
        within = (
            sigp is not None
            and siga is not None
            and max(sigp) < self.cfg.max_sigma_position_m
            and max(siga) < self.cfg.max_sigma_attitude_deg
        )
        if self._mode == Mode.ALIGNING and not self._aligned(t, sigp, siga, ts_ok or chain_ok):
            mode = Mode.ALIGNING
        elif ts_ok:
            mode = Mode.TS_INS
        elif chain_ok:
            mode = Mode.KINEMATIC
        elif within and self._t_aid is not None and t - self._t_aid < self.cfg.ins_only_limit_s:
            mode = Mode.INS_ONLY
        else:
            mode = Mode.INVALID
        if mode != self._mode:
            self._set_mode(mode, t)

    def _aligned(self, t: float, sigp: Vec3 | None, siga: Vec3 | None, aided: bool) -> bool:
        """Fine alignment is over after ``fine_align_s``, or earlier once the filter has
        converged (``min_align_s`` at least, sigmas below the ``aligned_*`` limits)."""
        assert self._t_init is not None
        dt = t - self._t_init
        if dt >= self.cfg.fine_align_s:
            return True
        return (
            aided
            and dt >= self.cfg.min_align_s
            and sigp is not None
            and siga is not None
            and max(sigp) < self.cfg.aligned_sigma_pos_m
            and max(siga) < self.cfg.aligned_sigma_att_deg
        )

    def _set_mode(self, mode: Mode, t: float) -> None:
        self._mode = mode
        self._mode_since = t
        self._t_mode_change = t
        self._src_cache = (-math.inf, ())
        self._start_blend(t)

    def _start_blend(self, t: float) -> None:
        self._blend_until = max(self._blend_until, t + self.cfg.blend_window_s)

    def _reset(self, reason: str) -> None:
        self.resets += 1
        self.last_reset_reason = reason
        self._t_init = None
        self.filter = None
        self._fk_warm = None
        self._blend_pos[:] = 0.0
        self._blend_att[:] = 0.0
        self._set_mode(Mode.INVALID, self._t_imu or 0.0)

    def _sigmas(self) -> tuple[Vec3 | None, Vec3 | None]:
        f = self.filter
        if f is None:
            return None, None
        if f.P is self._sig_key[0]:  # P is replaced, never changed in place, by the filter
            return self._sig_key[1], self._sig_key[2]
        sp = f.sigma_pos_m()
        if self._var_corr is not None:  # kinematic: the chain's correlated error is not in P
            sp = np.sqrt(sp**2 + self._var_corr)
        # attitude covariance about the body axes: yaw about z, pitch about x, roll about y
        mat_ns = f.mat_nb @ self._mat_si.T
        pb = mat_ns.T @ f.P[0:3, 0:3] @ mat_ns
        d = np.degrees(np.sqrt(np.maximum(np.diag(pb), 0.0)))
        out = _t3(sp), (float(d[2]), float(d[0]), float(d[1]))
        self._sig_key = (f.P, out[0], out[1])
        return out

    def _stations_used(self) -> list[str]:
        t = self._t_imu
        if t is None:
            return []
        return [
            n
            for n in self.stations
            if (lt := self.counters[n].last_t) is not None and t - lt < self.cfg.ts_timeout_s
        ]

    def _sources(self) -> tuple[str, ...]:
        t = self._t_imu
        if t is not None and t < self._src_cache[0]:
            return self._src_cache[1]
        out = self._sources_now()
        self._src_cache = ((t or 0.0) + 0.05, out)
        return out

    def _sources_now(self) -> tuple[str, ...]:
        src = self._stations_used()
        t = self._t_imu
        if (
            t is not None
            and self._t_chain_used is not None
            and (t - self._t_chain_used < self.cfg.chain_timeout_s)
        ):
            src += ["chain"]
        return tuple(src)

    def _publish(self) -> NavEstimate:
        assert self._t_imu is not None
        pos, mat, vel = self._nominal_body()
        pos = pos - self._blend_pos
        if self._blending:
            mat = mat_from_rotvec(-self._blend_att) @ mat
        q = quat_from_mat(mat)
        ypr = tuple(math.degrees(v) for v in ypr_from_mat(mat))
        sigp, siga = self._sigmas()
        return NavEstimate(
            t=self._t_imu,
            body="stewart",
            pos_F=_t3(pos),
            vel_F=_t3(vel),
            quat_Fb=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
            ypr_deg=(ypr[0], ypr[1], ypr[2]),
            sigma_pos_m=sigp or (math.nan,) * 3,
            sigma_att_deg=siga or (math.nan,) * 3,
            mode=self._mode,
            sources=self._sources(),
            aiding_age_s=None if self._t_aid is None else self._t_imu - self._t_aid,
        )


def _t3(v: Array) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


def _copy(c: SourceCounters) -> SourceCounters:
    return SourceCounters(c.used, c.rejected_gate, c.refused_quality, c.too_old, c.last_t)
