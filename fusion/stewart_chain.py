"""The kinematic chain as an aiding source of the Stewart filter (cabin pose o A-B o legs).

``ChainAiding`` keeps the newest encoder sample and a short ring of the cabin's estimates,
evaluates ``fusion.stewart.chain_pose`` at the encoder time (the cabin pose carried to it with
the cabin's velocity) and turns it into a pose measurement of the filter.

The cabin's position error (GNSS multipath filtered by the cabin's SINS) is slow. While the
total stations aid, the offset filter - chain is low-passed (``calibration_tau_s``); without
them the chain's position is corrected by that offset, which is then treated as a
Gauss-Markov process of correlation time ``cabin_error_tau_s``: it fades towards zero and
its uncertainty grows back to the cabin's own sigma. With the total stations the chain is an
attitude measurement only (the paper's yaw extrapolation), with a weak weight.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fusion.earth import FastFrame
from fusion.measurements import PoseMeasurement
from fusion.rotation import mat_from_quat
from fusion.stewart import ChainPose, FkResult, chain_pose
from fusion.stewart_config import StewartNavigatorConfig
from fusion.ts_measurements import ARCSEC
from fusion.types import ActuatorSample, Mode, NavEstimate

Array = NDArray[np.float64]
CabinEntry = tuple[float, NavEstimate | None, Any, Callable[[Any], NavEstimate] | None]


@dataclass(frozen=True)
class ChainMeasurement:
    """A chain pose ready for ``InsFilter.update``; ``var_corr`` its slow (E, N, U) part, and
    ``att_var_corr`` its attitude's (rad^2, the largest axis; 0 while total stations aid)."""

    t: float
    model: PoseMeasurement
    pose: ChainPose
    var_corr: Array
    att_var_corr: float


class ChainAiding:
    """Encoders + cabin estimates -> Stewart pose measurements, with the TS calibration."""

    def __init__(
        self, cfg: StewartNavigatorConfig, frame: FastFrame, origin_i: Array, mat_si: Array
    ) -> None:
        self.cfg = cfg
        self.frame = frame
        self._origin_i = origin_i
        self._mat_si = mat_si
        # cabin estimates (t, estimate or None, state, build): built only when used
        self.cabin: deque[CabinEntry] = deque(maxlen=64)
        self.act: ActuatorSample | None = None
        self.fk_warm: FkResult | None = None
        self.cab_pos_var = np.zeros(3)
        self._init_chain: tuple[float, Array] | None = None  # start_state's first pose
        self.calib = np.zeros(3)
        self.calib_var = 0.0
        self.calib_t: float | None = None
        self.calibration_refused = 0
        self.calibration_refused_mm: tuple[float, ...] = ()
        self.calibration_refused_t = -math.inf
        self.refused = 0

    def feed_actuators(self, a: ActuatorSample) -> bool:
        """Keep the newest encoder sample; False for a refused one."""
        if not all(math.isfinite(v) for v in (a.t, *a.ab_rad, *a.legs_m)):
            return False
        if self.act is None or a.t >= self.act.t:
            self.act = a
        return True

    def feed_cabin(self, e: NavEstimate) -> None:
        if e.mode in (Mode.INVALID, Mode.ALIGNING):
            return
        if self.cabin and e.t <= self.cabin[-1][0]:
            return
        self.cabin.append((e.t, e, None, None))

    def feed_cabin_state(
        self, t: float, mode: Mode, state: Any, build: Callable[[Any], NavEstimate]
    ) -> None:
        """A cabin estimate not built yet: ``build(state)`` makes it if the chain needs it."""
        if mode in (Mode.INVALID, Mode.ALIGNING):
            return
        if self.cabin and t <= self.cabin[-1][0]:
            return
        self.cabin.append((t, None, state, build))

    def _cabin_est(self, i: int) -> NavEstimate:
        t, e, state, build = self.cabin[i]
        if e is None:
            assert build is not None
            e = build(state)
            self.cabin[i] = (t, e, None, None)
        return e

    def has_cabin(self) -> bool:
        return bool(self.cabin)

    def _cabin_at(self, t: float) -> NavEstimate | None:
        cab = self.cabin
        if not cab or t - cab[-1][0] > self.cfg.cabin_max_age_s or t < cab[0][0]:
            return None
        for i in range(len(cab) - 1, -1, -1):
            if cab[i][0] <= t:
                return self._cabin_est(i)
        return None

    def start_state(
        self, cp: ChainPose, ta: float, t: float
    ) -> tuple[Array, Array, Array, float, float] | None:
        """(position, mat_Fs, velocity in F, attitude and position 1-sigma in deg and m) to
        start the filter at ``t`` from the chain pose ``cp`` at ``ta``, or None (not yet).
        The velocity comes from two chain poses a few tenths of a second apart (the cabin's
        slow error cancels); the cabin's own velocity misses the Stewart's motion in it."""
        first = self._init_chain
        if first is None or ta - first[0] > 1.0 or ta < first[0]:
            self._init_chain = (ta, cp.pos_F)
            return None
        if ta - first[0] < self.cfg.init_vel_baseline_s:
            return None
        self._init_chain = None
        vel_F = (cp.pos_F - first[1]) / (ta - first[0])
        sa = np.degrees(np.sqrt(np.diag(cp.cov)[3:6])) + 0.01
        sig_pos = float(np.sqrt(np.max(np.diag(cp.cov)[0:3] + self.cab_pos_var)))
        pos_now = cp.pos_F + vel_F * (t - ta)  # the encoders are a little older than t
        return pos_now, cp.mat_Fs, vel_F, float(np.max(sa)), sig_pos

    def pose(self, t_need: float | None = None) -> tuple[ChainPose, float] | None:
        """The chain's Stewart pose at the newest encoder time (None: no fresh inputs)."""
        a = self.act
        if a is None:
            return None
        if t_need is not None and abs(a.t - t_need) > self.cfg.cabin_max_age_s:
            return None
        e = self._cabin_at(a.t)
        if e is None:
            return None
        dt = a.t - e.t
        pos_c = np.asarray(e.pos_F, dtype=float) + dt * np.asarray(e.vel_F, dtype=float)
        mat_c = mat_from_quat(np.asarray(e.quat_FB, dtype=float))
        sp = np.asarray(e.sigma_pos_m, dtype=float)
        sa = np.radians(np.asarray(e.sigma_att_deg, dtype=float))
        if not (np.all(np.isfinite(sp)) and np.all(np.isfinite(sa))):
            return None
        # the cabin's position error enters the chain one to one: kept apart (slow, see above)
        self.cab_pos_var = sp**2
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
            self.fk_warm,
        )
        if cp is None:
            self.refused += 1
            self.fk_warm = None
            return None
        self.fk_warm = cp.fk
        return cp, a.t

    def calibrate(self, cp: ChainPose, ta: float, filter_pos_F: Array) -> None:
        """Low-pass the offset filter - chain at the encoder time while total stations aid."""
        e = filter_pos_F - cp.pos_F
        if float(np.max(np.abs(e))) > self.cfg.chain_calibration_max_m:
            # more than the plant allows: a wrong filter or a wrong chain; learn neither
            self.calibration_refused += 1
            self.calibration_refused_mm = tuple(float(v) * 1e3 for v in e)
            self.calibration_refused_t = ta
            return
        white = float(np.max(np.diag(cp.cov)[0:3] + self.cab_pos_var))
        if self.calib_t is None:
            self.calib = e.copy()
            self.calib_var = white
        else:
            a = min(1.0, max(0.0, ta - self.calib_t) / self.cfg.calibration_tau_s)
            self.calib += a * (e - self.calib)
            self.calib_var = (1 - a) ** 2 * self.calib_var + a**2 * white
        self.calib_t = ta

    def calibration_problem(self, t: float) -> list[str]:
        """A calibration refused within the last 10 s, as a /health problem."""
        e = self.calibration_refused_mm
        if not e or t - self.calibration_refused_t >= 10.0:
            return []
        return [
            f"kinematic chain: filter - chain ({e[0]:+.0f}, {e[1]:+.0f}, {e[2]:+.0f}) mm, past "
            f"the {1e3 * self.cfg.chain_calibration_max_m:.0f} mm the plant allows: not "
            f"calibrated ({self.calibration_refused} times); check the encoders and the cabin "
            "pose"
        ]

    def measurement(
        self,
        t_need: float,
        ts_ok: bool,
        filter_pos_at: Callable[[float], Array | None],
        age_s: float,
    ) -> ChainMeasurement | None:
        """The chain pose as a filter measurement (attitude only while total stations aid), for
        a filter ``age_s`` old."""
        got = self.pose(t_need)
        if got is None:
            return None
        cp, ta = got
        cov = cp.cov.copy()
        # the cabin's attitude error is slow too: with total stations (which see the attitude
        # on their three prisms) the chain's attitude is a weak pull, mostly on the yaw
        floor = self.cfg.chain_att_floor_ts_deg if ts_ok else self.cfg.chain_att_floor_deg
        cov[3:6, 3:6] += np.eye(3) * math.radians(floor) ** 2
        if ts_ok:
            # ... and correlated over cabin_error_tau_s: applied as white at chain_rate_ts_hz
            # it would be averaged up to 2 tau f times too far (the variance of a
            # Gauss-Markov error's mean over T is 2 tau sigma^2 / T, not sigma^2 / (f T)),
            # and pull the platform's tilt by a share of the cabin's (0.002 deg over a
            # tracking run, with sigma 0.001 deg). A filter ``age_s`` old has averaged at
            # most f age of them: a young one (a cold standby still aligning) takes the
            # chain's attitude nearly as it is
            f = self.cfg.chain_rate_ts_hz
            cov[3:6, 3:6] *= max(1.0, min(2.0 * self.cfg.cabin_error_tau_s * f, f * age_s))
        pos_meas = cp.pos_F
        var_corr = np.zeros(3)
        # without total stations the attitude is the chain's, whose error is the cabin's:
        # as slow as the position's, so kept apart from the filter's covariance the same way
        att_var_corr = 0.0 if ts_ok else float(np.max(np.diag(cov[3:6, 3:6])))
        if ts_ok:
            if self.cfg.calibrate_chain:
                pf = filter_pos_at(ta)
                if pf is not None:
                    self.calibrate(cp, ta, pf)
            cov[0:3, 0:3] += np.eye(3) * 1.0
            cov[0:3, 3:6] = 0.0
            cov[3:6, 0:3] = 0.0
        else:
            if self.calib_t is None:
                rho = 0.0
            else:
                rho = math.exp(-max(0.0, ta - self.calib_t) / self.cfg.cabin_error_tau_s)
            pos_meas = cp.pos_F + rho * self.calib
            var_corr = self.cab_pos_var * (1.0 - rho**2) + self.calib_var * rho**2
            cov[0:3, 0:3] += np.diag(var_corr) + np.eye(3) * self.cfg.chain_pos_floor_m**2
        lat, lon, _ = self.frame.F_to_geodetic(pos_meas)
        mat_nF = self.frame.mat_Fn(lat, lon).T
        rot6 = np.zeros((6, 6))
        rot6[0:3, 0:3] = mat_nF
        rot6[3:6, 3:6] = mat_nF
        model = PoseMeasurement(
            lever_i=self._origin_i,
            pos_ecef=self.frame.F_to_ecef(pos_meas),
            mat_ni_meas=mat_nF @ cp.mat_Fs @ self._mat_si,
            cov=rot6 @ cov @ rot6.T,
            name="chain",
        )
        return ChainMeasurement(ta, model, cp, var_corr, att_var_corr)
