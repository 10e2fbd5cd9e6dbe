"""The Stewart manipulator's navigator: TS/SINS with the kinematic chain as yaw and fallback.

Inputs, each at its own time: the Stewart SINS (``feed_imu``), every total station's Hz, V and
slope distance on its prism (``feed_ts``: one measurement per observation, at its own time,
through the prism's lever arm, the distance corrected for the atmosphere of the latest
``feed_weather``), the A-B encoder angles and leg lengths (``feed_actuators``) and the cabin's
pose (``feed_cabin``). The chain cabin o A-B o Stewart forward kinematics (``stewart_chain``)
starts the filter (on a swaying cabin a gyrocompass cannot settle; without a cabin pose the
three prisms' polar fixes start it), is an attitude measurement while the total stations aid
(the paper's yaw extrapolation) and carries the position without them.

Modes: ``aligning`` (until converged, at most ``fine_align_s``), ``ts_ins`` (a total station
used within ``ts_timeout_s``), ``kinematic`` (TS lost: rain, fog, strong sun; the chain
carries the pose), ``ins_only`` (nothing aiding, at most ``ins_only_limit_s`` and within the
sigma limits), ``invalid`` (no IMU for ``imu_timeout_s``, or beyond those limits).
While total stations aid, the chain's position is calibrated against the filter so that the
kinematic mode carries on without a step; for ``blend_window_s`` after any change of aiding
the filter's corrections reach the published pose smoothly (``blend_tau_s``), so that no
switch makes it jump. A filter that rejects every aiding ``lockout_count`` times in a row
widens its covariance (counted as ``reopenings``) instead of coasting away.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fusion.atmosphere import (
    WeatherScreen,
    corrected_distance,
    ppm_tm30,
    standard_pressure_hpa,
)
from fusion.earth import FastFrame, ecef_to_geodetic
from fusion.earth import radii as earth_radii
from fusion.error_model import initial_covariance
from fusion.ins_filter import InsFilter, InsFilterConfig
from fusion.measurements import MeasurementModel
from fusion.output_grid import OutputGrid
from fusion.rotation import (
    mat_from_quat,
    mat_from_rotvec,
    mat_from_ypr,
    quat_from_mat,
    rotvec_from_mat,
)
from fusion.stewart_chain import ChainAiding
from fusion.stewart_config import StationConfig, StewartNavigatorConfig
from fusion.ts_measurements import (
    Station,
    TsObservationModel,
    make_station,
    pose_from_points,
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
__all__ = ["StationConfig", "StewartNavigator", "StewartNavigatorConfig"]

_BLOCK_DOF = {"angles": 2, "range": 1, "pos": 3, "att": 3}
GOOD_RC = 0
REDUCED_RC = (1283, 1284)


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
                s.time_sigma_s,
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
        # the air the lines of sight cross: about the stations' mean height
        site_h = float(ecef_to_geodetic(np.asarray(cfg.origin_ecef, dtype=float))[2])
        if cfg.stations:
            site_h += float(np.mean([st.pos_F[2] for st in cfg.stations]))
        self._weather_screen = WeatherScreen(standard_pressure_hpa(site_h))
        self.chain = ChainAiding(cfg, self.frame, self._origin_b, self._mat_si)
        self._t_chain_last = -math.inf
        self._chain_att_only = True
        self._blend_until = -math.inf
        self._t_ts_used: float | None = None
        self._t_chain_used: float | None = None
        self._t_aid: float | None = None
        self._mode = Mode.INVALID
        self._mode_since: float | None = None
        self._t_mode_change = -math.inf
        self._blend_pos = np.zeros(3)
        self._blend_att = np.zeros(3)
        self._nis: deque[float] = deque(maxlen=200)
        self._last: NavEstimate | None = None
        self._t_other: float | None = None
        self._fn_key: tuple[float, float] | None = None
        self._blending = False
        self._src_cache: tuple[float, tuple[str, ...]] = (-math.inf, ())
        self._mat_Fn = np.eye(3)
        self._mat_Fn_t = _rows(self._mat_Fn)
        self._si_T_t = _rows(self._mat_si.T)
        self._origin_t = _t3(self._origin_b)
        self._sig_key: tuple[object, Vec3 | None, Vec3 | None] = (None, None, None)
        self.resets = 0
        self.imu_gaps = 0
        self.imu_refused = 0
        self._k_out = 0
        self._grid = OutputGrid(cfg.output_rate_hz)
        self.reopenings = 0
        self._init_chain: tuple[float, Array] | None = None
        self._ts_accepted = 0
        self._nis_src: dict[str, deque[float]] = {}
        self._init_fixes: dict[str, deque[tuple[float, Array]]] = {}
        self._var_corr: Array | None = None
        self._ts_rejected_row = 0
        self._chain_rejected_row = 0
        self.last_reset_reason: str | None = None

    # ---------------------------------------------------------------------------- inputs
    def feed_imu(self, s: ImuSample) -> NavEstimate | None:
        a, v = s.dtheta, s.dvel
        if not s.valid or not math.isfinite(a[0] + a[1] + a[2] + v[0] + v[1] + v[2] + s.t + s.dt):
            self.imu_refused += 1
            return None
        if self._t_imu is not None and s.t <= self._t_imu:
            self.imu_refused += 1
            return None
        if self._t_imu is not None and s.t - self._t_imu > max(1.0, 20 * self.cfg.imu_timeout_s):
            self._reset(f"IMU gap of {s.t - self._t_imu:.1f} s")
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
        self._sources()  # its 50 ms cache moves on every sample, output or not
        self._k_out += 1
        if self._k_out % self.cfg.output_every or not self._grid.take(s.t):
            sd = self.filter.sd
            self._refresh_fn(sd.lat, sd.lon)  # as _publish would: the same cache updates
            return None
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
        if self._mode not in (Mode.TS_INS, Mode.ALIGNING):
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
            self._ts_accepted += 1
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
        if self._weather_screen.check(w.t, w.temp_c, w.pressure_hpa, w.humidity_pct):
            c.refused_quality += 1
            return
        self._ppm = ppm_tm30(w.temp_c, w.pressure_hpa, min(100.0, max(0.0, w.humidity_pct)))
        self._t_weather = w.t
        c.used += 1
        c.last_t = w.t

    def feed_actuators(self, a: ActuatorSample) -> None:
        self._note_time(a.t)
        if not self.chain.feed_actuators(a):
            self.counters["chain"].refused_quality += 1

    def feed_cabin(self, e: NavEstimate) -> None:
        self._note_time(e.t)
        self.chain.feed_cabin(e)

    def feed_cabin_state(
        self, t: float, mode: Mode, state: Any, build: Callable[[Any], NavEstimate]
    ) -> None:
        """``feed_cabin(build(state))`` of a cabin estimate at ``t``, built only if used."""
        self._note_time(t)
        self.chain.feed_cabin_state(t, mode, state, build)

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
                "weather": self._weather_screen.last_reason or "ok",
                "chain_calibration_mm": ",".join(f"{1e3 * v:.2f}" for v in self.chain.calib),
                "stations_used": ",".join(self._stations_used()),
                "reopenings": str(self.reopenings),
                **{f"nis.{k}": f"{float(np.mean(v)):.2f}" for k, v in self._nis_src.items() if v},
                "imu_gaps": str(self.imu_gaps),
                "imu_refused": str(self.imu_refused),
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
            src, _, part = name.partition(".")
            dof = _BLOCK_DOF.get(part, 1)
            if name in out.accepted:
                self._nis.append(v / dof)
            # per source, accepted or not: a wrong station coordinate or atmosphere shows here
            self._nis_src.setdefault(src, deque(maxlen=100)).append(min(v / dof, 1e6))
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
        mat_Fn = self._refresh_fn(sd.lat, sd.lon)
        mat_Fb = mat_Fn @ mat_from_quat(sd.q)
        pos_imu = np.array(self.frame.geodetic_to_F_t(sd.lat, sd.lon, sd.h))
        vel_F = mat_Fn @ np.array((sd.ve, sd.vn, sd.vu))
        return pos_imu + mat_Fb @ self._origin_b, mat_Fb @ self._mat_si.T, vel_F

    def _refresh_fn(self, lat: float, lon: float) -> Array:
        """mat_Fn at the nominal position, cached: n turns against F by 1e-8 rad per 6 cm."""
        key = (round(lat, 8), round(lon, 8))
        if key != self._fn_key:
            self._fn_key = key
            self._mat_Fn = self.frame.mat_Fn(lat, lon)
            self._mat_Fn_t = _rows(self._mat_Fn)
        return self._mat_Fn

    def _decay_blend(self, dt: float) -> None:
        if not self._blending:
            return
        k = math.exp(-dt / self.cfg.blend_tau_s)
        self._blend_pos *= k
        self._blend_att *= k
        bp, ba = self._blend_pos.tolist(), self._blend_att.tolist()
        if max(abs(bp[0]), abs(bp[1]), abs(bp[2])) < 1e-7 and (
            max(abs(ba[0]), abs(ba[1]), abs(ba[2])) < 1e-9
        ):
            self._blend_pos[:] = 0.0
            self._blend_att[:] = 0.0
            self._blending = False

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
        fit = pose_from_points(np.array(body), np.array(world))
        if fit is None:
            return  # prisms (nearly) on a line: no attitude
        pos_F, mat_Fs = fit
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
        got = self.chain.pose(s.t)
        if got is None or not self.chain.has_cabin():
            self._init_from_ts(s)
            return
        cp, ta = got
        # the velocity from two chain poses a few tenths of a second apart (the cabin's slow
        # error cancels); the cabin's own velocity misses the Stewart's motion in the cabin
        first = self._init_chain
        if first is None or ta - first[0] > 1.0 or ta < first[0]:
            self._init_chain = (ta, cp.pos_F)
            return
        if ta - first[0] < self.cfg.init_vel_baseline_s:
            return
        vel_F = (cp.pos_F - first[1]) / (ta - first[0])
        sa = np.degrees(np.sqrt(np.diag(cp.cov)[3:6])) + 0.01
        sig_pos = float(np.sqrt(np.max(np.diag(cp.cov)[0:3] + self.chain.cab_pos_var)))
        pos_now = cp.pos_F + vel_F * (s.t - ta)  # the encoders are a little older than s.t
        self._start(
            s, pos_now, cp.mat_Fs, vel_F, float(np.max(sa)), sig_pos, self.cfg.init_sigma_vel_mps
        )
        self._init_chain = None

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
        self._ts_accepted = 0
        self._set_mode(Mode.ALIGNING, s.t)

    def _chain_step(self) -> None:
        t = self._t_imu
        if t is None:
            return
        ts_ok = self._t_ts_used is not None and t - self._t_ts_used < self.cfg.ts_timeout_s
        rate = self.cfg.chain_rate_ts_hz if ts_ok else self.cfg.chain_rate_kinematic_hz
        # until the total stations have settled the young filter the chain holds its position
        # too (1 Hz, its slow error in R): a first blunder of one station must not drag it
        ts_ok = ts_ok and self._ts_accepted >= self.cfg.ts_settle_count
        if t < self._t_chain_last + 1.0 / rate:
            return
        self._t_chain_last = t
        if ts_ok != self._chain_att_only:
            self._start_blend(t)  # the chain takes the position over, or hands it back
        self._chain_att_only = ts_ok
        if ts_ok:
            self._var_corr = None
        c = self.counters["chain"]
        refused = self.chain.refused
        m = self.chain.measurement(t, ts_ok, self._filter_pos_at)
        c.refused_quality += self.chain.refused - refused
        if m is None:
            return
        if m.t < t - self.cfg.latency_horizon_s:
            c.too_old += 1
            return
        res = self._update(m.t, m.model)
        if res is None:
            c.too_old += 1
            return
        if res[0]:
            c.used += 1
            c.last_t = m.t
            self._t_chain_used = m.t
            if not ts_ok:
                self._t_aid = m.t if self._t_aid is None else max(self._t_aid, m.t)
                # the chain's error is correlated in time: the filter, which takes each chain
                # pose as independent, believes it has averaged it away; keep it apart
                self._var_corr = m.var_corr
        if res[1]:
            c.rejected_gate += 1
            self._chain_rejected_row += 1
            if self._chain_rejected_row >= self.cfg.lockout_count:
                self._open_position(f"chain rejected {self._chain_rejected_row} times in a row")
        else:
            self._chain_rejected_row = 0

    def _filter_pos_at(self, t: float) -> Array | None:
        """The body origin in F from the filter's nominal state at a (recent) time."""
        assert self.filter is not None
        st = self.filter.state_at(t)
        if st is None:
            return None
        mat_Fn = self._mat_Fn if self._fn_key is not None else self.frame.mat_Fn(st.lat, st.lon)
        pos_imu = np.array(self.frame.geodetic_to_F_t(st.lat, st.lon, st.h))
        return np.asarray(pos_imu + mat_Fn @ (st.mat_nb @ self._origin_b), dtype=float)

    def _floor_position(self, var_m2: Array, var_vel: float = 0.0, var_att: float = 0.0) -> None:
        """Raise the position variances (E, N, U in m^2) of the filter to at least ``var_m2``
        (and the velocity variances to ``var_vel``)."""
        f = self.filter
        assert f is not None
        sd = f.sd
        rm, rn = earth_radii(sd.lat)
        scale = np.array([(rm + sd.h) ** 2, ((rn + sd.h) * math.cos(sd.lat)) ** 2, 1.0])
        # states 6, 7, 8 are dL, dlambda, dh; var_m2 is E, N, U
        want = np.array([var_m2[1], var_m2[0], var_m2[2]]) / scale
        add = np.zeros(15)
        add[6:9] = np.maximum(want - np.diag(f.P)[6:9], 0.0)
        add[3:6] = np.maximum(var_vel - np.diag(f.P)[3:6], 0.0)
        add[0:3] = np.maximum(var_att - np.diag(f.P)[0:3], 0.0)
        if np.any(add > 0.0):
            f.P = f.P + np.diag(add)

    def _open_position(self, reason: str) -> None:
        """The filter has locked itself out (every aiding rejected): widen it and say so."""
        self._ts_rejected_row = 0
        self._chain_rejected_row = 0
        self.reopenings += 1
        self.last_reset_reason = reason
        s = self.cfg.reopen_sigma_m
        self._floor_position(
            np.array([s * s, s * s, s * s]),
            self.cfg.reopen_sigma_vel_mps**2,
            math.radians(self.cfg.reopen_sigma_att_deg) ** 2,
        )
        if self._t_imu is not None:
            self._start_blend(self._t_imu)

    def _update_mode(self) -> None:
        t = self._t_imu
        assert t is not None and self._t_init is not None
        sigp, siga = self._sigmas()
        ts_ok = self._t_ts_used is not None and t - self._t_ts_used < self.cfg.ts_timeout_s
        chain_ok = (
            self._t_chain_used is not None and t - self._t_chain_used < self.cfg.chain_timeout_s
        )
        if self._mode == Mode.ALIGNING and not self._aligned(t, sigp, siga, ts_ok or chain_ok):
            mode = Mode.ALIGNING
        elif ts_ok:
            mode = Mode.TS_INS
        elif chain_ok:
            mode = Mode.KINEMATIC
        elif (
            sigp is not None
            and siga is not None
            and max(sigp) < self.cfg.max_sigma_position_m
            and max(siga) < self.cfg.max_sigma_attitude_deg
            and self._t_aid is not None
            and t - self._t_aid < self.cfg.ins_only_limit_s
        ):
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
        self.chain.fk_warm = None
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
        """The estimate now: ``_nominal_body`` less the blend, in scalar code (50 Hz)."""
        assert self._t_imu is not None and self.filter is not None
        sd = self.filter.sd
        lat, lon = sd.lat, sd.lon
        self._refresh_fn(lat, lon)
        (f00, f01, f02), (f10, f11, f12), (f20, f21, f22) = self._mat_Fn_t
        w, x, y, z = sd.q
        k = 2.0 / (w * w + x * x + y * y + z * z)
        n00, n01, n02 = 1.0 - k * (y * y + z * z), k * (x * y - w * z), k * (x * z + w * y)
        n10, n11, n12 = k * (x * y + w * z), 1.0 - k * (x * x + z * z), k * (y * z - w * x)
        n20, n21, n22 = k * (x * z - w * y), k * (y * z + w * x), 1.0 - k * (x * x + y * y)
        # mat_Fb = mat_Fn mat_nb
        b00 = f00 * n00 + f01 * n10 + f02 * n20
        b01 = f00 * n01 + f01 * n11 + f02 * n21
        b02 = f00 * n02 + f01 * n12 + f02 * n22
        b10 = f10 * n00 + f11 * n10 + f12 * n20
        b11 = f10 * n01 + f11 * n11 + f12 * n21
        b12 = f10 * n02 + f11 * n12 + f12 * n22
        b20 = f20 * n00 + f21 * n10 + f22 * n20
        b21 = f20 * n01 + f21 * n11 + f22 * n21
        b22 = f20 * n02 + f21 * n12 + f22 * n22
        px, py, pz = self.frame.geodetic_to_F_t(lat, lon, sd.h)
        ox, oy, oz = self._origin_t
        bp = self._blend_pos.tolist()
        pos = (
            px + (b00 * ox + b01 * oy + b02 * oz) - bp[0],
            py + (b10 * ox + b11 * oy + b12 * oz) - bp[1],
            pz + (b20 * ox + b21 * oy + b22 * oz) - bp[2],
        )
        ve, vn, vu = sd.ve, sd.vn, sd.vu
        vel = (
            f00 * ve + f01 * vn + f02 * vu,
            f10 * ve + f11 * vn + f12 * vu,
            f20 * ve + f21 * vn + f22 * vu,
        )
        # mat_Fs = mat_Fb mat_si^T
        (s00, s01, s02), (s10, s11, s12), (s20, s21, s22) = self._si_T_t
        m00 = b00 * s00 + b01 * s10 + b02 * s20
        m01 = b00 * s01 + b01 * s11 + b02 * s21
        m02 = b00 * s02 + b01 * s12 + b02 * s22
        m10 = b10 * s00 + b11 * s10 + b12 * s20
        m11 = b10 * s01 + b11 * s11 + b12 * s21
        m12 = b10 * s02 + b11 * s12 + b12 * s22
        m20 = b20 * s00 + b21 * s10 + b22 * s20
        m21 = b20 * s01 + b21 * s11 + b22 * s21
        m22 = b20 * s02 + b21 * s12 + b22 * s22
        if self._blending:
            (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = mat_from_rotvec(
                -self._blend_att
            ).tolist()
            m00, m10, m20 = (
                r00 * m00 + r01 * m10 + r02 * m20,
                r10 * m00 + r11 * m10 + r12 * m20,
                r20 * m00 + r21 * m10 + r22 * m20,
            )
            m01, m11, m21 = (
                r00 * m01 + r01 * m11 + r02 * m21,
                r10 * m01 + r11 * m11 + r12 * m21,
                r20 * m01 + r21 * m11 + r22 * m21,
            )
            m02, m12, m22 = (
                r00 * m02 + r01 * m12 + r02 * m22,
                r10 * m02 + r11 * m12 + r12 * m22,
                r20 * m02 + r21 * m12 + r22 * m22,
            )
        q = _quat_of(m00, m01, m02, m10, m11, m12, m20, m21, m22)
        # 3-1-2 angles as fusion.rotation.ypr_from_mat
        pitch = math.asin(max(-1.0, min(1.0, m21)))
        if math.hypot(m01, m11) > 1e-9:
            yaw = math.atan2(-m01, m11)
            roll = math.atan2(-m20, m22)
        else:
            yaw = math.atan2(m10, m00)
            roll = 0.0
        sigp, siga = self._sigmas()
        return NavEstimate(
            t=self._t_imu,
            body="stewart",
            pos_F=pos,
            vel_F=vel,
            quat_Fb=q,
            ypr_deg=(math.degrees(yaw), math.degrees(pitch), math.degrees(roll)),
            sigma_pos_m=sigp or (math.nan,) * 3,
            sigma_att_deg=siga or (math.nan,) * 3,
            mode=self._mode,
            sources=self._sources(),
            aiding_age_s=None if self._t_aid is None else self._t_imu - self._t_aid,
        )


def _quat_of(
    m00: float,
    m01: float,
    m02: float,
    m10: float,
    m11: float,
    m12: float,
    m20: float,
    m21: float,
    m22: float,
) -> tuple[float, float, float, float]:
    """fusion.rotation.quat_from_mat on scalars: Shepperd, unit, w >= 0."""
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0.0:
        n = -n
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


Rows = tuple[Vec3, Vec3, Vec3]


def _rows(m: Array) -> Rows:
    return (_t3(m[0]), _t3(m[1]), _t3(m[2]))


def _t3(v: Array) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


def _copy(c: SourceCounters) -> SourceCounters:
    return SourceCounters(c.used, c.rejected_gate, c.refused_quality, c.too_old, c.last_t)
