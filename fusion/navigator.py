"""The cabin navigator: alignment, then GNSS/SINS navigation of the feed cabin (paper §3).

One IMU sample in, one estimate out (with ``output_rate_hz`` only those on the publication
grid of ``fusion.output_grid`` are built; the state of every sample stays in ``last_state``
for ``build_estimate``). The filter is ``fusion.ins_filter.InsFilter`` on the IMU
sensor frame i; every GNSS antenna is its own lever-arm position measurement (the antenna
geometry makes yaw, pitch and roll observable inside the filter: the multi-antenna heading),
applied at the receiver's UTC epoch, not at arrival. The antennas of one epoch are batched
into one update (each gated on its own). Modes (DESIGN §6):

* ``aligning``: coarse alignment (attitude from the antenna baselines when three or more
  antennas report, else gravity in the inertial frame with a zero-velocity fine alignment on
  the swaying base), then ``fine_align_s`` of filtering;
* ``gnss_ins``: an antenna was accepted within ``gnss_timeout_s``;
* ``ins_only``: coasting on the SINS, at most ``ins_only_limit_s`` and within the sigma limits;
* ``invalid``: beyond those, or no IMU for ``imu_timeout_s`` (pass ``now`` to ``estimate`` /
  ``status``).

Divergence (a window of normalised innovations far above its chi-square mean, or every
antenna rejected for ``reject_streak_s``, or a non-finite state) resets the filter from the
antennas and is reported in ``status()``.

Its parts: ``cabin_config`` (the configuration), ``cabin_alignment`` (where the filter
starts), ``cabin_antennas`` (each antenna's account, the sources, an epoch's measurement),
``imu_gaps`` (frames lost, the IMU silent), ``cabin_modes`` (the mode once aligned, the reset
triggers), ``cabin_estimate`` (the estimates of the cabin point and their sigma floors).
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np
from numpy.typing import NDArray

from fusion import earth
from fusion.alignment import sigma_ypr
from fusion.cabin_alignment import antenna_start, inertial_start
from fusion.cabin_antennas import AntennaBook, correlated_errors, epoch_measurement
from fusion.cabin_config import CabinNavigatorConfig
from fusion.cabin_estimate import CabinPoseBuilder, CabinState, correlated_floors
from fusion.cabin_integrity import CabinIntegrity
from fusion.cabin_modes import aided_mode, divergence_reason
from fusion.gnss_epochs import EpochQueue, Fix, GnssPolicy
from fusion.imu_gaps import carry_over, held_rates, refusal
from fusion.ins_filter import FilterStart, InsFilter, InsFilterConfig
from fusion.measurements import MeasurementModel
from fusion.output_grid import OutputGrid
from fusion.rotation import QuatT, quat_from_mat
from fusion.smoother import RtsRecorder, rts_smooth
from fusion.types import GnssFix, ImuSample, Mode, NavEstimate, NavStatus, SourceCounters

Array = NDArray[np.float64]
DEG = math.pi / 180.0
__all__ = ["CabinNavigator", "CabinNavigatorConfig", "CabinState"]


class CabinNavigator:
    """GNSS/SINS navigator of one body carrying several GNSS antennas."""

    def __init__(self, cfg: CabinNavigatorConfig) -> None:
        self.cfg = cfg
        self.frame = earth.FastFrame(cfg.origin_ecef)
        mat_ic = np.asarray(cfg.mat_ci, dtype=float).T
        self._mat_ic = mat_ic
        lever = np.asarray(cfg.imu_lever_c, dtype=float)
        self._levers_i = {
            n: mat_ic @ (np.asarray(p, dtype=float) - lever) for n, p in cfg.antennas_c.items()
        }
        o = mat_ic @ (-lever)
        self._origin_i = (float(o[0]), float(o[1]), float(o[2]))
        self._poses = CabinPoseBuilder(self.frame, mat_ic, self._origin_i, cfg.body)
        self._gm = correlated_errors(cfg)  # the antennas' Gauss-Markov states, if any
        k = len(self._gm.index) if self._gm is not None else 0
        self._fcfg = InsFilterConfig(
            spec=cfg.imu_spec,
            gate_probability=cfg.gate_probability,
            cov_interval_s=cfg.cov_interval_s,
            history_s=cfg.latency_horizon_s + 0.1,
            aug_tau_s=(cfg.gnss_corr_time_s,) * (3 * k),
            aug_sigma=tuple(float(x) for x in np.tile(cfg.gnss_correlated_sigma_m, k)),
        )
        self.filt: InsFilter | None = None
        self._book = AntennaBook(cfg.antennas_c, cfg.gnss_timeout_s)
        self.counters: dict[str, SourceCounters] = self._book.counters
        self.counters["imu"] = SourceCounters()
        self._epochs = EpochQueue(
            GnssPolicy(
                float_policy=cfg.float_policy,
                float_sigma_m=cfg.float_sigma_m,
                min_quality=cfg.min_quality,
                min_sigma_m=cfg.min_sigma_m,
                default_sigma_enu_m=cfg.default_sigma_enu_m,
                use_velocity=cfg.use_gnss_velocity,
                latency_horizon_s=cfg.latency_horizon_s,
                gnss_timeout_s=cfg.gnss_timeout_s,
                nonfixed_sigma_scale=(
                    math.sqrt(2.0 * cfg.gnss_corr_time_s * cfg.gnss_rate_hz)
                    if self._gm is not None
                    else 1.0
                ),
            )
        )
        sp = cfg.imu_spec
        self._bias_sigma0 = math.hypot(sp.accel_bias_init, sp.accel_bias_sigma)
        self._integrity = CabinIntegrity(gm_window=max(20, round(10.0 * cfg.gnss_rate_hz)))
        self._align_buf: list[ImuSample] = []
        self._recent: deque[ImuSample] = deque(
            maxlen=int((cfg.latency_horizon_s + 0.2) * cfg.imu_rate_hz) + 10
        )
        self._need_init = True
        self._align_t0: float | None = None
        self._aligned_t: float | None = None
        self._align_method = ""
        self._still: MeasurementModel | None = None
        self._next_still = math.inf
        self._t_imu: float | None = None
        self._mode = Mode.ALIGNING
        self._mode_since: float | None = None
        self._resets = 0
        self._reset_reason: str | None = None
        self._nis: deque[float] = deque(maxlen=cfg.nees_window)
        self._last_accept_t: float | None = None
        self._reject_since: float | None = None
        self._k = 0
        self._q_Fn: QuatT = (1.0, 0.0, 0.0, 0.0)
        self._Fn_latlon = (math.inf, math.inf)
        self._p_version = -1
        self._sig_due = -math.inf
        self._sig_pos: tuple[float, float, float] = (math.inf,) * 3
        self._sig_vel = math.inf  # the largest velocity sigma, m/s (the mode's, not published)
        self._sig_att_deg: tuple[float, float, float] = (math.inf,) * 3
        self._last: NavEstimate | None = None
        self._grid = OutputGrid(cfg.output_rate_hz)
        # the state of the latest IMU sample that had an estimate (built or not): see _tick
        self.last_state: CabinState | None = None
        self._imu_gaps = 0
        self._imu_bridged = 0
        self._imu_gap_s = 0.0  # the longest IMU gap the filter was opened for
        self._gnss_reordered = 0  # fixes that came after a newer one of their antenna
        self._segments: list[tuple[InsFilter, RtsRecorder]] = []
        self._floor_names: tuple[str, ...] = ()
        self._floor: tuple[Array, Array] | None = None

    # -- IMU ---------------------------------------------------------------------------
    def feed_imu(self, s: ImuSample) -> NavEstimate | None:
        """Propagate with one IMU sample; returns the estimate at ``s.t`` (None while aligning
        has no attitude yet, or between decimated outputs)."""
        self.last_state = None
        c = self.counters["imu"]
        why = refusal(s, self._t_imu)
        if why is not None:
            if why == "too_old":
                c.too_old += 1
            else:
                c.rejected_gate += 1
            return None
        c.used += 1
        c.last_t = s.t
        if s.bridged:
            self._imu_bridged += 1  # made by the decoder for a lost frame (interpolated)
        elif s.gap:
            self._imu_gaps += s.gap
            if (1 + s.gap) * s.dt <= self.cfg.max_gap_s:
                s = held_rates(s)  # lost frames the decoder did not bridge
        gap_s = 0.0 if self._t_imu is None else s.t - s.dt - self._t_imu
        self._t_imu = s.t
        self._recent.append(s)
        f = self.filt
        if f is None:
            self._align_step(s)
            return None
        if gap_s > self.cfg.max_gap_s:
            self._open_after_gap(f, gap_s, s.t - s.dt)
        f.propagate(s)
        if s.t >= self._next_still and self._still is not None:
            self._next_still = s.t + self.cfg.align_update_interval_s
            f.update(s.t, self._still)
        if s.t >= self._epochs.next_check:
            self._process_pending(s.t)
        self._k += 1
        if self._k % self.cfg.output_every:
            return None
        snap = self._tick()
        self.last_state = snap
        if not self._grid.take(snap[0]):
            return None
        est = self.build_estimate(snap)
        self._last = est
        return est

    def _open_after_gap(self, f: InsFilter, gap_s: float, t_resume: float) -> None:
        """No IMU for ``gap_s``: the filter carried over it (``imu_gaps.carry_over``)."""
        self._imu_gap_s = max(self._imu_gap_s, gap_s)
        carry_over(f, self.cfg, gap_s, t_resume)
        self._sig_due = -math.inf  # publish the widened sigmas from this sample on
        self._nis.clear()  # the first epochs after the gap are no test of consistency

    def _align_step(self, s: ImuSample) -> None:
        if self._align_t0 is None:
            self._align_t0 = s.t - s.dt
            self._set_mode(Mode.ALIGNING, s.t)
        self._align_buf.append(s)
        if s.t >= self._epochs.next_check:
            self._process_pending(s.t)
        if self.filt is None and s.t - self._align_t0 >= self.cfg.coarse_align_s:
            self._coarse_align_inertial(s.t)

    def _coarse_align_inertial(self, t: float) -> None:
        """No antenna geometry yet: gravity in the inertial frame, then a swaying-base KF."""
        o = self.frame
        lat, lon, h = o.lat0, o.lon0, o.h0
        near = self._epochs.latest_position()
        if near is not None:
            # any recent antenna position is better than the frame origin
            lat, lon, h = near
        start, self._still = inertial_start(self.cfg, self._align_buf, lat, lon, h)
        self.filt = self._new_filter(t, start)
        self._next_still = t + self.cfg.align_update_interval_s
        self._aligned_t = None
        self._align_method = "inertial"
        self._align_buf = []

    def _new_filter(self, t: float, st: FilterStart) -> InsFilter:
        return InsFilter(self._fcfg, t, st.lat, st.lon, st.h, st.vel_n, st.quat_ni, st.P0)

    def _init_from_antennas(self, t: float, fixes: dict[str, Fix], now: float) -> bool:
        """Attitude and position from three or more antennas of one epoch (Wahba / SVD)."""
        st = antenna_start(self.cfg, fixes, self._levers_i)
        if st is None:
            return False
        if self.filt is None:
            self.filt = self._new_filter(t, st)
        else:
            self.filt.reset(t, st)
        self._book.held_out = {n: t + self.cfg.start_hold_s for n in st.excluded}
        if self.cfg.smoother:
            rec = RtsRecorder()
            self.filt.attach_recorder(rec)
            self._segments.append((self.filt, rec))
        # the epoch is in the past: bring the state to the newest IMU time
        for b in self._recent:
            if b.t > t:
                self.filt.propagate(b)
        self._align_buf = []
        self._need_init = False
        self._still = None
        self._next_still = math.inf
        self._aligned_t = None
        self._align_t0 = self._align_t0 if self._align_t0 is not None else t
        self._align_method = "gnss"
        self._nis.clear()
        self._reject_since = None
        return True

    # -- GNSS --------------------------------------------------------------------------
    def feed_gnss(self, f: GnssFix) -> None:
        """Queue one antenna's epoch; it is applied at its own UTC time."""
        c = self.counters.get(f.antenna)
        if c is None or f.antenna not in self._levers_i:
            c = self.counters.setdefault(f.antenna, SourceCounters())
            c.refused_quality += 1
            return
        t_now = self._t_imu
        newest = self._epochs.last_fix_t.get(f.antenna)
        why = self._epochs.add(f, t_now)
        if why is None and newest is not None and f.t < newest - 1e-4:
            # after a newer epoch of the same receiver (UDP): queued at its own time all
            # the same; its epoch waits for it (or the horizon) and goes in at that time
            self._gnss_reordered += 1
        if why == "too_old":
            c.too_old += 1
            return
        if why is not None:
            c.refused_quality += 1
            return
        if t_now is not None and t_now >= self._epochs.next_check:
            self._process_pending(t_now)

    def _process_pending(self, t_now: float) -> None:
        for t, ep in self._epochs.due(t_now):
            self._apply_epoch(t, ep, t_now)

    def _apply_epoch(self, t: float, ep: dict[str, Fix], now: float) -> None:
        book = self._book
        f = self.filt
        if f is None or self._need_init:
            if self._init_from_antennas(t, ep, now):
                book.started(ep, t)
                self._last_accept_t = t
            return
        ep = book.without_held(ep, t)
        integ = self._integrity
        out = [n for n in ep if integ.excluded(n, t)]
        for n in out:
            self.counters[n].refused_quality += 1
        if out:
            ep = {n: v for n, v in ep.items() if n not in out}
        if not ep:
            return
        model, gm = epoch_measurement(
            ep, self._levers_i, self._gm, f, self.cfg.gnss_velocity_sigma_mps
        )
        r = f.update(t, model)
        if r.too_old:
            for n in ep:
                self.counters[n].too_old += 1
            return
        book.accepted(r.accepted, t)
        book.refused(r.rejected, t)
        for n, v in r.nis.items():
            # consistency of the filter with the antennas it used: one antenna refused by the
            # gate (a jump, multipath) says nothing about divergence and must not reset it
            if n in self._levers_i and n in r.accepted:
                self._nis.append(v / 3.0)
        integ.add_nis(r.nis, [n for n in ep if n in self._levers_i], t)
        if r.applied and self._aligned_t is not None:
            integ.check_bias(f.accel_bias, np.diag(f.P)[12:15], self._bias_sigma0, f.mat_ni, t)
        if gm and r.applied and self._gm is not None:
            est = {n: x for n, (_, x) in self._gm.states(gm, f.aug_x).items()}
            for n in integ.add_errors(est, self._gm.sigma, t):
                self._gm.reset(f, n)
        if any(n in self._levers_i for n in r.accepted):
            self._last_accept_t = t
            self._reject_since = None
        elif r.rejected and self._reject_since is None:
            self._reject_since = t
        self._check_divergence(t, ep, now)

    def _check_divergence(self, t: float, ep: dict[str, Fix], now: float) -> None:
        f = self.filt
        assert f is not None
        state_sum = float(f.P.sum()) + f.sd.lat + f.sd.h
        reason = divergence_reason(self.cfg, t, state_sum, self._reject_since, self._nis)
        if reason is None:
            return
        self._resets += 1
        self._reset_reason = reason
        self._nis.clear()
        self._reject_since = None
        self._align_t0 = None
        if not self._init_from_antennas(t, ep, now):
            self.filt = None
            self._need_init = True
            self._align_buf = []

    # -- output ------------------------------------------------------------------------
    def _floors(self) -> tuple[Array, Array]:
        """Position (E, N, U) and attitude (yaw, pitch, roll) floors of the antennas in use."""
        if self._gm is not None:  # the filter's own covariance carries the correlated error
            return (np.zeros(3), np.zeros(3))
        names = self._book.src if self._book.src else self._floor_names
        if names != self._floor_names or self._floor is None:
            self._floor_names = names
            self._floor = correlated_floors(
                self.cfg.antennas_c, names, self.cfg.gnss_correlated_sigma_m
            )
        return self._floor

    def _refresh_sigmas(self) -> None:
        f = self.filt
        assert f is not None
        fp, fa = self._floors()
        k = self._integrity.whole(self._nis)  # > 1 while the innovations say P is too small
        sp = k * np.sqrt(f.sigma_pos_m() ** 2 + fp**2)
        self._sig_pos = (float(sp[0]), float(sp[1]), float(sp[2]))
        self._sig_vel = k * float(np.max(f.sigma_vel_mps()))
        mat_nc = f.mat_ni @ self._mat_ic
        sy = k * np.sqrt(np.square(sigma_ypr(f.P[0:3, 0:3], mat_nc)) + fa**2) / DEG
        tilt = self._integrity.tilt_floor_rad / DEG
        if tilt > 0.0:  # gravity and the antennas disagree on the tilt (see cabin_integrity)
            sy[1], sy[2] = math.hypot(sy[1], tilt), math.hypot(sy[2], tilt)
        self._sig_att_deg = (float(sy[0]), float(sy[1]), float(sy[2]))
        self._p_version = f.p_version

    def _current_mode(self, t: float) -> Mode:
        cfg = self.cfg
        f = self.filt
        if f is None:
            return Mode.ALIGNING
        if self._aligned_t is None:
            t0 = self._align_t0 if self._align_t0 is not None else t
            if self._align_method == "gnss" and t - t0 >= cfg.coarse_align_s + cfg.fine_align_s:
                self._aligned_t = t
            else:
                return Mode.ALIGNING
        return aided_mode(
            cfg,
            t,
            self._sig_pos,
            self._sig_att_deg,
            self._last_accept_t,
            self._aligned_t,
            sigma_vel_mps=self._sig_vel,
        )

    def _set_mode(self, m: Mode, t: float) -> None:
        if m != self._mode or self._mode_since is None:
            self._mode = m
            self._mode_since = t

    def _tick(self) -> CabinState:
        """What every estimate time updates (sigmas every 0.1 s, mode, sources) and the state
        an estimate of it is built from (``build_estimate``); idempotent at one time."""
        f = self.filt
        assert f is not None
        sd = f.sd
        t = sd.t
        if f.p_version != self._p_version and (t >= self._sig_due or self._p_version < 0):
            self._refresh_sigmas()
            self._sig_due = t + 0.1
        mode = self._current_mode(t)
        self._set_mode(mode, t)
        lat, lon = sd.lat, sd.lon
        if abs(lat - self._Fn_latlon[0]) > 1e-7 or abs(lon - self._Fn_latlon[1]) > 1e-7:
            self._q_Fn = tuple(float(x) for x in quat_from_mat(self.frame.mat_Fn(lat, lon)))  # type: ignore[assignment]
            self._Fn_latlon = (lat, lon)
        return (
            t,
            mode,
            lat,
            lon,
            sd.h,
            sd.ve,
            sd.vn,
            sd.vu,
            sd.q,
            f.omega_Ii_t,
            self._q_Fn,
            self._sig_pos,
            self._sig_att_deg,
            self._book.sources(t),
            self._last_accept_t,
        )

    def _output(self) -> NavEstimate:
        est = self.build_estimate(self._tick())
        self._last = est
        return est

    def build_estimate(self, snap: CabinState) -> NavEstimate:
        """The estimate of a state ``_tick`` returned (pure: any time later, same result)."""
        return self._poses.estimate(snap)

    def smoothed(self) -> list[NavEstimate]:
        """RTS-smoothed cabin poses at the covariance epochs since alignment (``smoother``
        must be set in the config); one list over all segments between resets."""
        out: list[NavEstimate] = []
        for f, rec in self._segments:
            P_last = f.P if f.recorder is rec else None
            if P_last is None and len(rec.P_post) < len(rec):
                rec.P_post.append(rec.P_prior[-1])
            for s in rts_smooth(rec, P_last):
                floors = self._floors()
                out.append(
                    self._poses.pose(s.t, s.lat, s.lon, s.h, s.vel_n, s.quat_ni, s.P, floors)
                )
        return out

    def estimate(self, now: float | None = None) -> NavEstimate | None:
        """The newest estimate (None before the first attitude); ``now`` checks the IMU timeout."""
        if self.filt is None:
            return None
        est = self._last if self._last is not None and self._last.t == self.filt.t else None
        if est is None:
            est = self._output()
        if (
            now is not None
            and self._t_imu is not None
            and now - self._t_imu > self.cfg.imu_timeout_s
        ):
            est = dataclasses.replace(est, mode=Mode.INVALID)
        return est

    def status(self, now: float | None = None) -> NavStatus:
        mode = self._mode
        t = self._t_imu
        if now is not None and (t is None or now - t > self.cfg.imu_timeout_s):
            mode = Mode.INVALID
        lost = self._book.lost(t)
        detail = {
            "alignment": self._align_method or "waiting",
            "antennas_lost": ",".join(lost),
            "imu_gaps": str(self._imu_gaps),
            "imu_bridged": str(self._imu_bridged),
            "imu_gap_max_s": f"{self._imu_gap_s:.2f}",
            "gnss_reordered": str(self._gnss_reordered),
        }
        groups: dict[str, list[str]] = {}
        for n, g in self.cfg.antenna_groups.items():
            groups.setdefault(g, []).append(n)
        for g, names in groups.items():
            if all(n in lost for n in names):
                detail[f"group_{g}"] = "lost"
        f = self.filt
        problems = self._book.refusal_problems(
            t, self.cfg.antenna_refused_problem_s
        ) + self._integrity.problems(t)
        detail.update(self._integrity.detail())
        if f is not None and self._aligned_t is not None:
            problems += self._integrity.imu_problems()
            ug = f.accel_bias / 9.80665e-6
            detail["accel_bias_ug"] = f"{ug[0]:+.0f},{ug[1]:+.0f},{ug[2]:+.0f}"
        return NavStatus(
            body=self.cfg.body,
            problems=problems,
            mode=mode,
            mode_since=self._mode_since,
            sources=self._book.sources(t) if t is not None else (),
            counters=self.counters,
            resets=self._resets,
            last_reset_reason=self._reset_reason,
            nis_mean=math.fsum(self._nis) / len(self._nis) if self._nis else None,
            sigma_pos_m=self._sig_pos if f is not None else None,
            sigma_att_deg=self._sig_att_deg if f is not None else None,
            detail=detail,
        )
