"""The cabin navigator's alignment phase: where its filter starts, and with what covariance.

Two starts (DESIGN §6): from three or more antennas of one epoch (attitude from the baselines,
Wahba / SVD: ``antenna_start``), or, with no antenna geometry after ``coarse_align_s``, from
gravity in the inertial frame, carried to now with the gyros because the base sways
(``inertial_start``), which also gives the zero-velocity / fixed-position measurement of the
swaying-base fine alignment.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusion import earth, kalman
from fusion.alignment import coarse_align_inertial, pose_from_antennas
from fusion.cabin_config import CabinNavigatorConfig
from fusion.error_model import initial_covariance
from fusion.gnss_epochs import Fix
from fusion.ins_filter import FilterStart
from fusion.measurements import FixedPosition, MeasurementModel, Stacked, ZeroVelocity
from fusion.rotation import mat_from_quat, quat_from_mat, quat_from_rotvec_t
from fusion.types import ImuSample

Array = NDArray[np.float64]
DEG = math.pi / 180.0


@dataclass(frozen=True)
class CabinStart(FilterStart):
    """A filter start from the antennas, with those it left out (inconsistent baselines)."""

    excluded: tuple[str, ...] = ()


def inertial_start(
    cfg: CabinNavigatorConfig, buf: Sequence[ImuSample], lat: float, lon: float, h: float
) -> tuple[FilterStart, MeasurementModel]:
    """The start at the end of ``buf`` (the IMU samples since the alignment began) near
    (``lat``, ``lon``, ``h``), and the swaying-base fine alignment's measurement."""
    th = np.array([b.dtheta for b in buf])
    dv = np.array([b.dvel for b in buf])
    dt = float(np.median([b.dt for b in buf]))
    C0 = coarse_align_inertial(th, dv, dt, lat, h)
    # carry the start attitude to now with the gyros (the base sways)
    Ci0i = np.eye(3)
    for b in buf:
        Ci0i = Ci0i @ mat_from_quat(quat_from_rotvec_t(b.dtheta))
    C = C0 @ Ci0i
    P0 = initial_covariance(
        cfg.imu_spec,
        (2.0 * DEG, 2.0 * DEG, 20.0 * DEG),
        cfg.align_velocity_sigma_mps,
        cfg.align_position_sigma_m,
        lat,
        h,
    )
    still = Stacked(
        [
            ZeroVelocity(cfg.align_velocity_sigma_mps),
            FixedPosition(lat, lon, h, cfg.align_position_sigma_m),
        ]
    )
    return FilterStart(lat, lon, h, (0.0, 0.0, 0.0), quat_from_mat(C), P0), still


def _fit(
    fixes: Mapping[str, Fix], levers_i: Mapping[str, Array], names: Sequence[str]
) -> tuple[tuple[Array, float, float, float, tuple[float, float, float] | None], float] | None:
    """The pose from the antennas ``names`` and the chi-square of its residuals."""
    got = pose_from_antennas({n: fixes[n] for n in names}, levers_i)
    if got is None:
        return None
    C, lat, lon, h, _ = got
    r0 = earth.geodetic_to_ecef(lat, lon, h)
    men = earth.mat_en(lat, lon)
    chi2 = 0.0
    for n in names:
        f = fixes[n]
        r = (earth.geodetic_to_ecef(f[0], f[1], f[2]) - r0) @ men - C @ levers_i[n]
        chi2 += float(np.sum(np.square(r / np.asarray(f[3], dtype=float))))
    return got, chi2


def _attitude_sigma(
    cfg: CabinNavigatorConfig,
    C: Array,
    fixes: Mapping[str, Fix],
    levers_i: Mapping[str, Array],
    names: Sequence[str],
) -> tuple[float, float, float]:
    """1-sigma misalignment (E, N, U, rad) of an attitude from the baselines ``names``: the
    fixes' sigmas over the spread of the antennas, three times over (the start must not be
    so sure of itself that a biased baseline passes for truth, nor so unsure that it takes
    one up into the attitude), capped at ``init_sigma_att_deg``."""
    cap = cfg.init_sigma_att_deg * DEG
    lev = np.array([levers_i[n] for n in names])
    d = (lev - lev.mean(0)) @ C.T  # the baselines from their centroid, in n
    sig = np.mean([np.asarray(fixes[n][3], dtype=float) for n in names], 0)
    se, sn = float(np.sum(d[:, 0] ** 2)), float(np.sum(d[:, 1] ** 2))
    k = 3.0

    def one(s: float, spread: float) -> float:
        return min(cap, k * s / math.sqrt(spread)) if spread > 1.0 else cap

    return (one(float(sig[2]), sn), one(float(sig[2]), se), one(float(sig[0]), se + sn))


def antenna_start(
    cfg: CabinNavigatorConfig, fixes: Mapping[str, Fix], levers_i: Mapping[str, Array]
) -> CabinStart | None:
    """The start from the antennas of one epoch (None with fewer than three usable).

    The baselines are fitted, and the fit's residuals tested against the fixes' sigmas
    (chi-square at ``gate_probability``, 3k - 6 degrees of freedom). With four or more
    antennas an inconsistent fit is refitted without each antenna in turn, and the best
    consistent one is kept: a wrong lever arm or a bad fix must not become the attitude. The
    antennas left out are in ``CabinStart.excluded``.
    """
    names = [n for n in fixes if n in levers_i]
    got = _fit(fixes, levers_i, names)
    if got is None:
        return None
    excluded: tuple[str, ...] = ()
    if len(names) >= 4 and got[1] > kalman.chi2_threshold(cfg.gate_probability, 3 * len(names) - 6):
        best = None
        for n in names:
            rest = [m for m in names if m != n]
            g = _fit(fixes, levers_i, rest)
            if g is not None and (best is None or g[1] < best[1][1]):
                best = (n, g)
        if best is not None and best[1][1] <= kalman.chi2_threshold(
            cfg.gate_probability, 3 * len(names) - 9
        ):
            excluded = (best[0],)
            names = [m for m in names if m != best[0]]
            got = best[1]
    (C, lat, lon, h, vel), _ = got
    sv = cfg.init_sigma_vel_mps if vel is None else min(cfg.init_sigma_vel_mps, 0.1)
    vel = vel or (0.0, 0.0, 0.0)
    sa = _attitude_sigma(cfg, C, fixes, levers_i, names)
    P0 = initial_covariance(cfg.imu_spec, sa, sv, 0.05, lat, h)
    return CabinStart(lat, lon, h, vel, quat_from_mat(C), P0, excluded=excluded)
