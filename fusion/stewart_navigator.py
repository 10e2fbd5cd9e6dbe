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

Parts: ``stewart_config``, ``stewart_ts`` (total stations, atmosphere), ``stewart_chain``,
``stewart_imu`` (mounting, the body through the filter), ``stewart_modes``, ``stewart_output``,
``stewart_ts_timing`` (the stations' timing), ``stewart_status`` (detail and problems).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fusion.earth import FastFrame
from fusion.error_model import N_STATES
from fusion.imu_gaps import held_rates, refusal
from fusion.ins_filter import InsFilter, InsFilterConfig, UpdateResult
from fusion.measurements import MeasurementModel
from fusion.output_grid import OutputGrid
from fusion.rotation import rows
from fusion.source_integrity import FilterConsistency, SourceIntegrity
from fusion.stewart_chain import ChainAiding
from fusion.stewart_config import StationConfig, StewartNavigatorConfig
from fusion.stewart_imu import PlatformImu, floor_position
from fusion.stewart_modes import fresh, next_mode, sources, stations_used
from fusion.stewart_output import PoseBlend, published_pose, t3
from fusion.stewart_status import copy_counters, status_detail, status_problems
from fusion.stewart_ts import TsAiding
from fusion.stewart_ts_timing import StationTiming
from fusion.ts_measurements import Station
from fusion.ts_timing import TimeCalibrator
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


class StewartNavigator:
    """SINS of the Stewart platform aided by total stations and the kinematic chain."""

    def __init__(self, cfg: StewartNavigatorConfig | None = None) -> None:
        self.cfg = cfg = cfg or StewartNavigatorConfig()
        self.frame = FastFrame(cfg.origin_ecef)
        self.ts = TsAiding(cfg, self.frame)
        self.stations = self.ts.stations
        self.imu = PlatformImu(cfg, self.frame)
        self._mat_si = self.imu.mat_si  # sensor frame i -> body s
        self._origin_i = self.imu.origin_i  # the body origin from the IMU, in i
        self.timing = StationTiming(cfg)
        tau, sig = self.timing.time_states()  # the stations' dating errors as states
        self._filter_cfg = InsFilterConfig(
            cfg.imu_spec,
            cfg.gate_probability,
            history_s=cfg.latency_horizon_s + 0.2,
            aug_tau_s=tau,
            aug_sigma=sig,
            aug_consider=self.timing.consider_states(),
        )
        self.filter: InsFilter | None = None
        self.counters: dict[str, SourceCounters] = {
            n: SourceCounters() for n in (*self.stations, "chain", "weather")
        }
        self.integrity = SourceIntegrity(
            cfg.exclude_window, cfg.exclude_nis, cfg.exclude_ratio, cfg.exclude_s
        )
        self._t_imu: float | None = None
        self._t_init: float | None = None
        self.chain = ChainAiding(cfg, self.frame, self._origin_i, self._mat_si)
        self._t_chain_last = -math.inf
        self._chain_att_only = True
        self._blend = PoseBlend(cfg.blend_window_s, cfg.blend_tau_s)
        self._t_ts_used: float | None = None
        self._t_chain_used: float | None = None
        self._t_aid: float | None = None
        self._mode = Mode.INVALID
        self._mode_since: float | None = None
        self._nis: deque[float] = deque(maxlen=200)
        self.whole_filter = FilterConsistency()
        self._last: NavEstimate | None = None
        self._t_other: float | None = None
        self._fn_key: tuple[float, float] | None = None
        self._src_cache: tuple[float, tuple[str, ...]] = (-math.inf, ())
        self._mat_Fn = np.eye(3)
        self._mat_Fn_t = rows(self._mat_Fn)
        self._si_T_t = rows(self._mat_si.T)
        self._origin_t = t3(self._origin_i)
        self._sig_key: tuple[object, Vec3 | None, Vec3 | None] = (None, None, None)
        self.resets = self.reopenings = self._k_out = self._ts_accepted = 0
        self.imu_gaps = self.imu_bridged = self.imu_refused = 0
        self._grid = OutputGrid(cfg.output_rate_hz)
        self._reopen_t: deque[float] = deque(maxlen=64)
        self._nis_src: dict[str, deque[float]] = {}
        self._var_corr: Array | None = None
        self._att_var_corr = 0.0  # the chain attitude's slow variance (rad^2), kinematic
        self._ts_rejected_row = self._chain_rejected_row = 0
        self.last_reset_reason: str | None = None

    # ---------------------------------------------------------------------------- inputs
    def feed_imu(self, s: ImuSample) -> NavEstimate | None:
        if refusal(s, self._t_imu) is not None:
            self.imu_refused += 1
            return None
        if self._t_imu is not None and s.t - self._t_imu > max(1.0, 20 * self.cfg.imu_timeout_s):
            self._reset(f"IMU gap of {s.t - self._t_imu:.1f} s")
        self._t_imu = s.t
        if self.filter is None or self._t_init is None:
            self._try_init(s)
            return None
        if s.bridged:
            self.imu_bridged += 1  # made by the decoder for a lost frame (interpolated)
        elif s.gap > 0:
            # the missing frames' increments are lost and the decoder did not bridge them:
            # bridge them at this frame's rates
            s = held_rates(s)
            self.imu_gaps += s.gap
        self.filter.propagate(s)
        self._blend.decay(s.dt)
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
        """One total-station reply: its fresh angles at their time and its fresh distance at
        its own, each part once, each time corrected by the station's calibration."""
        self._note_time(o.t_rx if o.t_rx > 0.0 else o.t)
        got = self.ts.screen(o, self.counters)
        if got is None:
            return
        st, c = got
        if not self.timing.note_reply(st.name, o):
            return  # (a repeat: nothing new in it)
        if self._t_init is None or self._t_imu is None:
            if o.angles_fresh:
                self.ts.keep_for_init(st, o)
            return
        timing = self.timing[st.name]
        parts: list[tuple[str, float, float | None]] = []
        if o.angles_fresh:
            parts.append(("angles", o.t, o.time_sigma_s))
        if o.dist_fresh:
            parts.append(("range", o.t if o.t_dist is None else o.t_dist, o.dist_time_sigma_s))
        any_acc = any_rej = False
        for part, t_nom, s_obs in parts:
            got_part = self._feed_ts_part(o, st, c, timing[part], part, t_nom, s_obs)
            if got_part is None:
                continue
            any_acc |= got_part[0]
            any_rej |= got_part[1]
        if any_acc:
            self._ts_accepted += 1
            c.used += 1
            c.last_t = o.t
            self._t_ts_used = o.t if self._t_ts_used is None else max(self._t_ts_used, o.t)
            self._t_aid = self._t_ts_used if self._t_aid is None else max(self._t_aid, o.t)
        if any_rej:
            c.rejected_gate += 1
        if any_acc and not any_rej:
            self._ts_rejected_row = 0
        elif any_rej:
            self._ts_rejected_row += 1
            if self._ts_rejected_row >= self.cfg.lockout_count:
                self._open_position(f"total stations rejected {self._ts_rejected_row} in a row")

    def _feed_ts_part(
        self,
        o: TsObservation,
        st: Station,
        c: SourceCounters,
        cal: TimeCalibrator,
        part: str,
        t_nom: float,
        s_obs: float | None,
    ) -> tuple[bool, bool] | None:
        """Apply the angles or the distance of ``o``; (accepted, rejected), None: not used."""
        assert self._t_imu is not None and self.filter is not None
        f = self.filter
        j, x_off, cons = self.timing.applied_offset(o, st.name, cal, part, f)
        t_m = t_nom - x_off if self.cfg.calibrate_ts_timing else t_nom
        oldest = self._t_imu - self.cfg.latency_horizon_s + 0.01
        if t_m < oldest and t_nom < oldest:
            c.too_old += 1
            return None
        if t_m > self._t_imu + 0.05 and not self.cfg.calibrate_ts_timing:
            c.refused_quality += 1  # from the future: a clock problem
            return None
        late = 0.0
        if t_m > self._t_imu or t_m < oldest:
            # dated after the newest IMU sample (a delay configured too short), or the
            # calibration puts it before the history: used at the nearest time the filter
            # has, weighed for the difference; the calibration learns from it all the same
            t_c = min(self._t_imu, max(oldest, t_m))
            late = t_m - t_c
            t_m = t_c
        if self.integrity.excluded(st.name, self._t_imu):
            c.refused_quality += 1
            return None
        if self._mode not in (Mode.TS_INS, Mode.ALIGNING):
            self._blend.start(self._t_imu)  # total stations (re)take the position over
            if self._var_corr is not None:  # widen to what the chain really knew
                floor_position(f, self._var_corr)
                self._var_corr = None
            self._att_var_corr = 0.0
        s_obs = st.sigma_time_s if s_obs is None else s_obs
        if part == "angles":
            self.timing.note_angle_sigma(s_obs)
            # in any mode once aligned: the widening it holds fades only here (noted in ts_ins
            # alone, it latched fault-ts-position's Stewart invalid from 140 s to the end)
            if j is None and self._mode != Mode.ALIGNING:
                sd = f.sd
                self.timing.note_motion(self._t_imu, (sd.ve, sd.vn, sd.vu))
        # a calibration applied from outside: its error is the same on consecutive
        # measurements, not white: weigh it as if ts_timing_corr_count measurements shared it
        k_cal = self.cfg.ts_timing_corr_count if self.cfg.calibrate_ts_timing and j is None else 0.0
        var_t = s_obs * s_obs + k_cal * cal.P + late * late
        col = None if j is None else N_STATES + j  # the dating state's column
        model = self.ts.model(
            o, st, self.imu.prism_i[st.prism], part == "angles", part == "range", math.sqrt(var_t)
        )
        model.time_col, model.n_cols = col, f.n_states
        p_col = 0.0 if col is None else float(f.P[col, col])
        out = self._apply(t_m, model)
        if out is None:
            c.too_old += 1
            return None
        res = bool(out.accepted), bool(out.rejected)
        if j is not None and not cons:  # the dating state's estimate against its prior
            v_j = float(f.P[N_STATES + j, N_STATES + j])
            why = self.timing.state_fault(st.name, part, float(f.aug_x[j]), v_j)
            if why is not None:
                self.integrity.exclude(st.name, self._t_imu, why)
                f.reset_aug(slice(j, j + 1))
        if self.cfg.calibrate_ts_timing:
            shares = (k_cal, late * late, p_col)
            self.timing.learn(st.name, cal, model, out.s_diag, shares, t_nom - t_m, self._t_imu)
        for name, v in out.nis.items():
            dof = _BLOCK_DOF.get(name.partition(".")[2], 1)
            self.integrity.add(st.name, v / dof, self._t_imu)
        return res

    def feed_weather(self, w: WeatherSample) -> None:
        self._note_time(w.t)
        self.ts.feed_weather(w, self.counters["weather"])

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
        nis = math.fsum(self._nis) / len(self._nis) if self._nis else None
        return NavStatus(
            body="stewart",
            mode=self._mode,
            mode_since=self._mode_since,
            sources=self._sources(),
            counters=copy_counters(self.counters),
            resets=self.resets,
            last_reset_reason=self.last_reset_reason,
            nis_mean=nis,
            sigma_pos_m=sigp,
            sigma_att_deg=siga,
            detail=status_detail(
                self.ts,
                self.chain,
                self.timing,
                stations_used(self.cfg, self.stations, self.counters, self._t_imu),
                self.reopenings,
                self._nis_src,
                (self.imu_gaps, self.imu_bridged, self.imu_refused),
            ),
            problems=status_problems(
                self.cfg,
                (self.integrity, self.whole_filter),
                self.chain,
                self.timing,
                self._reopen_t,
                self._t_imu,
                self.last_reset_reason,
            ),
        )

    # ---------------------------------------------------------------------------- internals
    def _apply(self, t: float, model: MeasurementModel) -> UpdateResult | None:
        """Apply one measurement at its own time: NIS bookkeeping, the blend; None: too old."""
        assert self.filter is not None
        blending = self._t_imu is not None and self._t_imu < self._blend.until
        if blending:
            before = self._nominal_body()
        else:  # (the cache of mat_Fn moves as the body would have: the same bytes out)
            self._refresh_fn(self.filter.sd.lat, self.filter.sd.lon)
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
        if out.applied and blending:
            self._blend.add(before, self._nominal_body())
        return out

    def _nominal_body(self) -> tuple[Array, Array, Array]:
        """(pos_F, mat_Fs, vel_F) of the body origin from the filter's nominal state."""
        assert self.filter is not None
        sd = self.filter.sd
        return self.imu.nominal_body(self.filter, self._refresh_fn(sd.lat, sd.lon))

    def _refresh_fn(self, lat: float, lon: float) -> Array:
        """mat_Fn at the nominal position, cached: n turns against F by 1e-8 rad per 6 cm."""
        key = (round(lat, 8), round(lon, 8))
        if key != self._fn_key:
            self._fn_key = key
            self._mat_Fn = self.frame.mat_Fn(lat, lon)
            self._mat_Fn_t = rows(self._mat_Fn)
        return self._mat_Fn

    def _init_from_ts(self, s: ImuSample) -> None:
        """No cabin pose: place and orient the platform on its prisms' latest polar fixes."""
        fit = self.ts.init_pose(s.t)
        if fit is None:
            return  # fewer than three prisms, or (nearly) on a line: no attitude
        cfg = self.cfg
        sa, sp, sv = cfg.ts_init_sigma_att_deg, cfg.ts_init_sigma_pos_m, cfg.ts_init_sigma_vel_mps
        self._start(s, self.imu.start_filter(self._filter_cfg, s.t, *fit, np.zeros(3), sa, sp, sv))

    def _try_init(self, s: ImuSample) -> None:
        got = self.chain.pose(s.t)
        if got is None or not self.chain.has_cabin():
            self._init_from_ts(s)
            return
        start = self.chain.start_state(*got, s.t)
        if start is None:
            return
        pos_now, mat_Fs, vel_F, sa, sig_pos = start
        sv = self.cfg.init_sigma_vel_mps
        f = self.imu.start_filter(self._filter_cfg, s.t, pos_now, mat_Fs, vel_F, sa, sig_pos, sv)
        self._start(s, f)

    def _start(self, s: ImuSample, f: InsFilter) -> None:
        """Navigate with a filter started at ``s.t``."""
        self.filter = f
        self._t_init = s.t
        self.ts.init_fixes.clear()
        self._ts_accepted = 0
        self._set_mode(Mode.ALIGNING, s.t)

    def _chain_step(self) -> None:
        t = self._t_imu
        if t is None:
            return
        ts_ok = fresh(self._t_ts_used, t, self.cfg.ts_timeout_s)
        rate = self.cfg.chain_rate_ts_hz if ts_ok else self.cfg.chain_rate_kinematic_hz
        # until the total stations have settled the young filter the chain holds its position
        # too (1 Hz, its slow error in R): a first blunder of one station must not drag it
        ts_ok = ts_ok and self._ts_accepted >= self.cfg.ts_settle_count
        if t < self._t_chain_last + 1.0 / rate:
            return
        self._t_chain_last = t
        if ts_ok != self._chain_att_only:
            self._blend.start(t)  # the chain takes the position over, or hands it back
        self._chain_att_only = ts_ok
        if ts_ok:
            self._var_corr = None
            self._att_var_corr = 0.0
        c = self.counters["chain"]
        refused = self.chain.refused
        # while aligning the chain's attitude is taken as it is (the filter has averaged
        # nothing yet; a cold standby that takes over then must not lag the old publisher)
        t_init = self._t_init
        age = t - t_init if t_init is not None and self._mode != Mode.ALIGNING else 0.0
        m = self.chain.measurement(t, ts_ok, self._filter_pos_at, age)
        c.refused_quality += self.chain.refused - refused
        if m is None:
            return
        if m.t < t - self.cfg.latency_horizon_s:
            c.too_old += 1
            return
        if ts_ok and self.cfg.common_ts_timing:
            self._common_timing_sample(m.t, m.pose.pos_F, m.pose.cov)
        res = self._apply(m.t, m.model)
        if res is None:
            c.too_old += 1
            return
        if res.accepted:
            c.used += 1
            c.last_t = m.t
            self._t_chain_used = m.t
            if not ts_ok:
                self._t_aid = m.t if self._t_aid is None else max(self._t_aid, m.t)
                # the chain's error is correlated in time: the filter, which takes each chain
                # pose as independent, believes it has averaged it away; keep it apart
                self._var_corr = m.var_corr
                self._att_var_corr = m.att_var_corr
        if res.rejected:
            c.rejected_gate += 1
            self._chain_rejected_row += 1
            if self._chain_rejected_row >= self.cfg.lockout_count:
                self._open_position(f"chain rejected {self._chain_rejected_row} times in a row")
        else:
            self._chain_rejected_row = 0

    def _common_timing_sample(self, t: float, chain_pos_F: Array, chain_cov: Array) -> None:
        """Chain - filter against the velocity, for the stations' common timing."""
        pf = self._filter_pos_at(t)
        if pf is None or self.filter is None:
            return
        var = float(np.max(np.diag(chain_cov)[0:3] + self.chain.cab_pos_var))
        v_F = self._mat_Fn @ self.filter.vel_n
        self.timing.common.add(np.asarray(chain_pos_F, dtype=float) - pf, v_F, var)

    def _filter_pos_at(self, t: float) -> Array | None:
        """The body origin in F from the filter's nominal state at a (recent) time."""
        assert self.filter is not None
        mat_Fn = self._mat_Fn if self._fn_key is not None else None
        return self.imu.origin_at(self.filter, t, mat_Fn)

    def _open_position(self, reason: str) -> None:
        """The filter has locked itself out (every aiding rejected): widen it and say so."""
        self._ts_rejected_row = self._chain_rejected_row = 0
        self.reopenings += 1
        if self._t_imu is not None:
            self._reopen_t.append(self._t_imu)
        self.last_reset_reason = reason
        s = self.cfg.reopen_sigma_m
        assert self.filter is not None
        floor_position(
            self.filter,
            np.array([s * s, s * s, s * s]),
            self.cfg.reopen_sigma_vel_mps**2,
            math.radians(self.cfg.reopen_sigma_att_deg) ** 2,
        )
        if self._t_imu is not None:
            self._blend.start(self._t_imu)

    def _update_mode(self) -> None:
        t = self._t_imu
        assert t is not None and self._t_init is not None
        sigp, siga = self._sigmas()
        mode = next_mode(
            self.cfg,
            self._mode,
            t,
            self._t_init,
            sigp,
            siga,
            self._t_ts_used,
            self._t_chain_used,
            self._t_aid,
        )
        if mode != self._mode:
            self._set_mode(mode, t)

    def _set_mode(self, mode: Mode, t: float) -> None:
        self._mode = mode
        self._mode_since = t
        self._src_cache = (-math.inf, ())
        self._blend.start(t)

    def _reset(self, reason: str) -> None:
        self.resets += 1
        self.last_reset_reason = reason
        self._t_init = None
        self.filter = None
        self.chain.fk_warm = None
        self._blend.zero()
        self._set_mode(Mode.INVALID, self._t_imu or 0.0)

    def _sigmas(self) -> tuple[Vec3 | None, Vec3 | None]:
        f = self.filter
        if f is None:
            return None, None
        if f.P is self._sig_key[0]:  # P is replaced, never changed in place, by the filter
            return self._sig_key[1], self._sig_key[2]
        var = self._var_corr
        t_now = self._t_imu
        ts_in = t_now is not None and fresh(self._t_ts_used, t_now, self.cfg.ts_timeout_s)
        sd = f.sd
        vel = (sd.ve, sd.vn, sd.vu)
        if ts_in:
            lag = self.timing.position_lag_var(vel)
            var = lag if var is None else var + lag
        # the chain alone: the filter took each chain attitude as independent and believes
        # it averaged the cabin's slow error away (fog: pitch RMS/sigma 4.6); keep it apart
        out = self.imu.sigmas(f, var, 0.0 if ts_in else self._att_var_corr)
        if ts_in:
            out = (out[0], self.timing.widen_attitude(out[1]))
        wf = self.whole_filter
        if wf.update(self._nis) > 1.0:  # the innovations say P is too small
            out = wf.widen(out[0]), wf.widen(out[1])
        self._sig_key = (f.P, out[0], out[1])
        return out

    def _sources(self) -> tuple[str, ...]:
        t = self._t_imu
        if t is not None and t < self._src_cache[0]:
            return self._src_cache[1]
        out = sources(self.cfg, self.stations, self.counters, t, self._t_chain_used)
        self._src_cache = ((t or 0.0) + 0.05, out)
        return out

    def _publish(self) -> NavEstimate:
        """The estimate now: ``_nominal_body`` less the blend, in scalar code (50 Hz)."""
        assert self._t_imu is not None and self.filter is not None
        sd = self.filter.sd
        lat, lon = sd.lat, sd.lon
        self._refresh_fn(lat, lon)
        pos, vel, q, ypr_deg = published_pose(
            sd, self.frame, self._mat_Fn_t, self._si_T_t, self._origin_t, self._blend
        )
        sigp, siga = self._sigmas()
        return NavEstimate(
            t=self._t_imu,
            body="stewart",
            pos_F=pos,
            vel_F=vel,
            quat_FB=q,
            ypr_deg=ypr_deg,
            sigma_pos_m=sigp or (math.nan,) * 3,
            sigma_att_deg=siga or (math.nan,) * 3,
            mode=self._mode,
            sources=self._sources(),
            aiding_age_s=None if self._t_aid is None else self._t_imu - self._t_aid,
        )
