"""The Stewart navigator's total-station timing: per-station calibrations, their common part,
what they leave in the published sigmas, and what /health says of them.

Each station has two :class:`fusion.ts_timing.TimeCalibrator` (its angles, its distances);
the stations' common timing is seen against the kinematic chain
(:class:`fusion.ts_common_timing.CommonTiming`). This module holds them and turns them into
the offsets the navigator applies, the sigmas it publishes and the detail and problems it
reports.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from numpy.typing import NDArray

from fusion.ins_filter import InsFilter
from fusion.stewart_config import StewartNavigatorConfig
from fusion.ts_common_timing import CommonTiming
from fusion.ts_measurements import TsObservationModel
from fusion.ts_timing import TimeCalibrator
from fusion.types import TsObservation, Vec3

Array = NDArray[np.float64]


class StationTiming:
    """The timing state of the total stations of one navigator."""

    def __init__(self, cfg: StewartNavigatorConfig) -> None:
        self.cfg = cfg
        self.cal: dict[str, dict[str, TimeCalibrator]] = {
            s.name: {
                # an angle offset would be a station's orientation, a range offset its
                # coordinate or prism constant: surveyed, so small priors; with a nearly
                # constant rate (a slew) a loose offset trades off against the delay
                "angles": TimeCalibrator(cfg.angle_delay_sigma_s, bias_sigma=2e-6),
                "range": TimeCalibrator(
                    s.delay_sigma_s,
                    bias_sigma=0.01,
                    memory_s=cfg.range_calibration_memory_s,
                    drift_sigma=1e-6 * cfg.range_clock_drift_ppm,
                ),
            }
            for s in cfg.stations
        }
        self.common = CommonTiming()
        self._index: dict[tuple[str, str], int] = {}  # (station, part) -> its state
        self._taus: list[float] = []
        self._sigs: list[float] = []
        self._consider: list[bool] = []
        self._layout()
        self._q: dict[tuple[str, str], deque[float]] = {}  # state_fault's windows
        self.repeats: dict[str, int] = {}
        self.age_unknown: set[str] = set()  # stations whose measurements' age is unchecked
        self.angle_time_sigma = 0.0  # running mean of the angles' dating sigma, s
        pr = [np.asarray(v, dtype=float) for v in cfg.prisms_s.values()]
        gaps = [float(np.linalg.norm(a - b)) for i, a in enumerate(pr) for b in pr[i + 1 :]]
        self.prism_baseline = max(min((g for g in gaps if g > 0.05), default=1.0), 0.05)
        self._att_var = (0.0, 0.0)  # note_motion: yaw, tilt (rad^2), held
        self._since: dict[tuple[str, str], float] = {}  # note_findings: (station, part) -> t
        self._t_motion = -math.inf

    def _layout(self) -> None:
        """The augmented states of the stations' dating errors, each (station, part) with
        its index (``time_state``), correlation time and 1-sigma (``time_states``):
        first-order Gauss-Markov with the prior as their 1-sigma and the correlation time
        that makes them wander ``*_time_walk_s_rt_s`` per root second (q = 2 sigma^2 / tau).
        Distances first (prior delay_sigma_s), then angles (prior angle_time_sigma_s)."""
        c = self.cfg
        parts: list[tuple[str, float, bool]] = []  # (part, walk, consider)
        if c.calibrate_ts_timing and c.range_time_consider:
            parts.append(("range", 0.0, True))
        elif c.calibrate_ts_timing and c.range_time_states:
            parts.append(("range", c.range_time_walk_s_rt_s, False))
        if c.calibrate_ts_timing and c.angle_time_states:
            parts.append(("angles", c.angle_time_walk_s_rt_s, False))
        for part, walk, consider in parts:
            for st in c.stations:
                x = st.delay_sigma_s if part == "range" else c.angle_time_sigma_s
                self._index[(st.name, part)] = len(self._sigs)
                # a consider state holds still: its sigma is set to the calibration's
                self._taus.append(1e12 if consider else 2.0 * x * x / (walk * walk))
                self._sigs.append(x)
                self._consider.append(consider)

    def time_states(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The correlation times and 1-sigma of the stations' dating states (``_layout``)."""
        return tuple(self._taus), tuple(self._sigs)

    def consider_states(self) -> tuple[bool, ...]:
        """Which dating states are consider states (``range_time_consider``)."""
        return tuple(self._consider)

    def applied_offset(
        self, o: TsObservation, station: str, cal: TimeCalibrator, part: str, filt: InsFilter
    ) -> tuple[int | None, float, bool]:
        """How ``part`` of ``o`` is dated: the index of its dating state among the filter's
        augmented ones (None: its calibration applied from outside), the offset it is
        predicted with, and whether that state is a consider state. A state serves angles
        measured at the call and distances the instrument dates (DistTime); angles that come
        with their distance, and undated distances, whose error is also each one's latency
        spread, keep the calibration (then with no memory and no drift, see ``learn``). The
        offset is the calibration's (``offset``) without a state or with a consider state
        (rescaled here to the calibration's sigma), else the state's estimate."""
        timed = o.angles_at_call if part == "angles" else o.dist_timed
        if part == "range" and not timed:
            cal.clock_dated = False
        j = self._index.get((station, part)) if timed else None
        if j is None:
            return None, self.offset(cal, part), False
        if self._consider[j]:
            filt.scale_aug(j, cal.sigma)
            return j, self.offset(cal, part), True
        return j, float(filt.aug_x[j]), False

    def time_state(self, station: str, part: str) -> int | None:
        """The index among the augmented states of ``station``'s ``part`` dating, or None."""
        return self._index.get((station, part))

    def state_fault(self, station: str, part: str, x: float, var: float) -> str | None:
        """After an update: the reason to exclude ``station`` when its ``part`` dating state
        (estimate ``x``, variance ``var``) has held past ``time_state_chi2`` for the last
        ``time_state_window`` updates (a model that holds has E[x^2] = prior - var)."""
        prior = self._sigs[self._index[(station, part)]]
        q = x * x / max(prior * prior - var, 0.1 * prior * prior)
        w = self._q.setdefault((station, part), deque(maxlen=self.cfg.time_state_window))
        w.append(q)
        if len(w) < self.cfg.time_state_window or math.fsum(w) / len(w) <= self.cfg.time_state_chi2:
            return None
        w.clear()
        return (
            f"its {part} dated {1e3 * x:+.1f} ms off by the filter, {math.sqrt(q):.0f} sigma "
            f"of the {1e3 * prior:.0f} ms its timing allows: a station coordinate or prism "
            "error, not timing"
        )

    def __getitem__(self, station: str) -> dict[str, TimeCalibrator]:
        return self.cal[station]

    def note_angle_sigma(self, s_obs: float) -> None:
        self.angle_time_sigma += 0.05 * (s_obs - self.angle_time_sigma)

    def offset(self, cal: TimeCalibrator, part: str) -> float:
        """The time offset applied to a part: the distance's calibration as it is; the
        angles' less the mean of every station's. GeoCOM dates angles at the call, and an
        offset common to all stations is the same as the platform being elsewhere along its
        path: the total stations cannot tell it (the fit of each would wander with the
        filter), so only each station's departure from the others is taken."""
        if part != "angles":
            return cal.x
        xs = [c["angles"].x for c in self.cal.values() if c["angles"].updates]
        return cal.x - (math.fsum(xs) / len(xs) if xs else 0.0)

    def angle_var_mean(self) -> float:
        n = max(len(self.cal), 1)
        return math.fsum(c["angles"].P for c in self.cal.values()) / n

    def note_reply(self, station: str, o: TsObservation) -> bool:
        """One reply of ``station``: whether its measurements' age is unchecked
        (``TsObservation.age_unknown``), and whether it holds anything fresh (False: a
        repeat, counted)."""
        if o.age_unknown:
            self.age_unknown.add(station)
        else:
            self.age_unknown.discard(station)
        if not o.angles_fresh and not o.dist_fresh:
            self.repeats[station] = self.repeats.get(station, 0) + 1
            return False
        return True

    def common_var(self) -> float:
        """The variance (s^2) of the dating error all stations share: the one found against
        the chain once significant; else, while some station's measurements have an unchecked
        age, the chain's fit's own variance once the velocity has changed, and before that
        the stations' dating prior (``delay_sigma_s``): nothing has checked the configured
        delay yet (``fault-ts-newest``: 0.3 s where 10 ms was configured, 3 mm off in the
        first 1.3 s of a slew under a sigma that did not say so); else 0."""
        c = self.common
        if c.detected:
            return c.sigma**2
        if not self.age_unknown:
            return 0.0
        if c.sigma_fit is not None:
            return c.sigma_fit**2
        prior = max(s.delay_sigma_s for s in self.cfg.stations if s.name in self.age_unknown)
        return prior * prior

    def position_lag_var(self, vel_n: tuple[float, float, float]) -> Array:
        """E, N, U variances of the position error the stations' common dating error leaves
        along the velocity: the link's asymmetry (within the request-reply interval), the
        mean of the calibrations' errors and the common timing (``common_var``), which no
        station can show and no averaging removes."""
        n = max(len(self.cal), 1)
        s_c = math.sqrt(self.angle_time_sigma**2 + self.angle_var_mean() / n + self.common_var())
        return np.array([vel_n[0] * s_c, vel_n[1] * s_c, vel_n[2] * s_c]) ** 2

    def note_motion(self, t: float, vel_n: tuple[float, float, float]) -> None:
        """What the stations' timing calibrations leave in the attitude at velocity ``vel_n``
        (see ``widen_attitude``), held with a memory: the error a motion leaves stays after
        the platform slows and fades only as the stations see the attitude again, over
        ``ts_timing_attitude_memory_s``. Called with each fresh pair of angles, so that it
        moves with the data (replay and live alike)."""
        # a common dating error found against the chain (``common``) was absorbed by the
        # stations' calibrations in shares no one knows: each may be off by about as much
        s_t = math.sqrt(self.angle_var_mean() + self.common.sigma**2)
        lb = 2.0 * self.prism_baseline
        yaw = math.hypot(vel_n[0], vel_n[1]) * s_t / lb
        tilt = abs(vel_n[2]) * s_t / lb
        fade = math.exp(-max(0.0, t - self._t_motion) / self.cfg.ts_timing_attitude_memory_s)
        self._t_motion = t
        self._att_var = (
            max(yaw * yaw, self._att_var[0] * fade),
            max(tilt * tilt, self._att_var[1] * fade),
        )

    def widen_attitude(self, sig_att: Vec3) -> Vec3:
        """The attitude sigmas (yaw, pitch, roll, deg) widened by what the stations' timing
        calibrations leave (``note_motion``): a station dated ``d`` off sees its prism
        ``v d`` away (across its line of sight: horizontally for Hz, vertically for V), the
        same error for tens of seconds, which turns the platform by about ``v d / (2 L)``
        with L the prisms' baseline (two outer prisms, each on its own station, share the
        turn; only the part of the displacement across the baseline turns it). Yaw takes the
        horizontal velocity, pitch and roll the vertical. Angles whose dating error is a
        state of the filter (``angle_time_states``) are not noted: its covariance holds
        what they leave."""
        yaw, tilt = (math.degrees(math.sqrt(v)) for v in self._att_var)
        return (
            math.hypot(sig_att[0], yaw),
            math.hypot(sig_att[1], tilt),
            math.hypot(sig_att[2], tilt),
        )

    def detail(self) -> dict[str, str]:
        e_fit, s_fit = self.common.e_fit, self.common.sigma_fit
        out: dict[str, str] = {
            "timing.common": "no velocity change yet"
            if e_fit is None or s_fit is None
            else f"{1e3 * e_fit:+.1f} ± {1e3 * s_fit:.1f} ms against the chain"
            + (" (significant)" if self.common.detected else "")
        }
        if self.age_unknown:
            # whole measurements, undated: the sigma carries the common dating's variance
            out["timing.age_unchecked"] = (
                f"{','.join(sorted(self.age_unknown))}: whole measurements without DistTime, "
                f"their age the configured delay; common dating ± "
                f"{1e3 * math.sqrt(self.common_var()):.0f} ms in the sigma"
            )
        for st in self.cfg.stations:
            r, a = self.cal[st.name]["range"], self.cal[st.name]["angles"]
            out[f"timing.{st.name}"] = (
                f"distance delay {1e3 * (st.instrument_delay_s + r.x):.1f} ± {1e3 * r.sigma:.1f} "
                f"ms (configured {1e3 * st.instrument_delay_s:.1f}), angles "
                f"{1e3 * self.offset(a, 'angles'):+.1f} ± {1e3 * a.sigma:.1f} ms from the "
                f"stations' mean; repeated replies {self.repeats.get(st.name, 0)}"
            )
        return out

    def learn(
        self,
        station: str,
        cal: TimeCalibrator,
        model: TsObservationModel,
        s_diag: Array | None,
        shares: tuple[float, float, float],
        x_used: float,
        t: float,
    ) -> None:
        """Each row's innovation of an applied observation to its calibration ``cal``, then
        the station's findings. ``shares`` (k, late^2, p) say what of the dating is already
        in the innovation's variance: k times the calibration's own variance (as it is at
        each row), the square of a clamp into the history, a dating state's variance (s^2);
        ``x_used``: the offset the observation was predicted with."""
        if model.resid is None or model.rates is None or s_diag is None:
            return
        k_cal, late2, p_col = shares
        t_cal = t if cal.clock_dated else None
        for k in range(min(len(model.resid), len(s_diag))):
            rate = float(model.rates[k])
            var = float(s_diag[k]) - rate * rate * (k_cal * cal.P + late2 + p_col)
            cal.update(float(model.resid[k]), rate, var, x_used, t_cal)
        self.note_findings(station, t)

    def note_findings(self, station: str, t: float) -> None:
        """After a calibration of ``station`` updated at ``t``: when each of its parts
        started to look like a finding (a delay known to 15 ms, from 30 updates on, more than
        ``max(3 sigma, timing_problem_s)`` from the configured one), or that it stopped."""
        lim = self.cfg.timing_problem_s
        for part, cal in self.cal[station].items():
            x = self.offset(cal, part)
            # the first fits of a platform that hardly moves swing by a few of their sigmas
            # (28 ms at 30 updates, 307 ms found for a clean 190 ms at 20 ms): a finding must
            # also hold for timing_problem_hold_s
            if cal.updates >= 30 and cal.sigma < 0.015 and abs(x) > max(3.0 * cal.sigma, lim):
                self._since.setdefault((station, part), t)
            else:
                self._since.pop((station, part), None)

    def _held(self, station: str, part: str, t: float | None) -> bool:
        since = self._since.get((station, part))
        return since is not None and t is not None and t - since >= self.cfg.timing_problem_hold_s

    def problems(self, t: float | None) -> list[str]:
        """The timing problems at ``t``: a common timing seen against the chain, and each
        station's finding that has held for ``timing_problem_hold_s``."""
        out: list[str] = []
        if self.common.detected:
            out.append(
                f"total stations: all measured {1e3 * (self.common.e_fit or 0.0):.0f} ms "
                f"(± {1e3 * (self.common.sigma_fit or 0.0):.0f}) before they were dated, seen "
                "against the kinematic chain (in the sigma along the velocity, not corrected): "
                "check instrument_delay_s and timing"
            )
        for st in self.cfg.stations:
            r, a = self.cal[st.name]["range"], self.cal[st.name]["angles"]
            if self._held(st.name, "range", t):
                out.append(
                    f"{st.name}: distances measured {1e3 * (st.instrument_delay_s + r.x):.0f} ms "
                    f"before they were reported, configured instrument_delay_s "
                    f"{1e3 * st.instrument_delay_s:.0f} ms (calibrated online, "
                    f"± {1e3 * r.sigma:.1f} ms)"
                )
            if self._held(st.name, "angles", t):
                out.append(
                    f"{st.name}: angles measured {1e3 * self.offset(a, 'angles'):.0f} ms before "
                    f"the call, not at it (calibrated online, ± {1e3 * a.sigma:.1f} ms)"
                )
        return out
