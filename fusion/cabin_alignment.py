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

from fusion.alignment import coarse_align_inertial, pose_from_antennas
from fusion.cabin_config import CabinNavigatorConfig
from fusion.error_model import initial_covariance
from fusion.gnss_epochs import Fix
from fusion.measurements import FixedPosition, MeasurementModel, Stacked, ZeroVelocity
from fusion.rotation import mat_from_quat, quat_from_mat, quat_from_rotvec_t
from fusion.types import ImuSample

Array = NDArray[np.float64]
DEG = math.pi / 180.0


@dataclass(frozen=True)
class FilterStart:
    """The initial nominal state (IMU sensor frame i in n) and error covariance of a filter."""

    lat: float
    lon: float
    h: float
    vel_n: tuple[float, float, float]
    quat_ni: Array
    P0: Array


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
    Cb0b = np.eye(3)
    for b in buf:
        Cb0b = Cb0b @ mat_from_quat(quat_from_rotvec_t(b.dtheta))
    C = C0 @ Cb0b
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


def antenna_start(
    cfg: CabinNavigatorConfig, fixes: Mapping[str, Fix], levers_i: Mapping[str, Array]
) -> FilterStart | None:
    """The start from the antennas of one epoch (None with fewer than three usable)."""
    got = pose_from_antennas(fixes, levers_i)
    if got is None:
        return None
    C, lat, lon, h, vel = got
    sv = cfg.init_sigma_vel_mps if vel is None else min(cfg.init_sigma_vel_mps, 0.1)
    vel = vel or (0.0, 0.0, 0.0)
    sa = cfg.init_sigma_att_deg * DEG
    P0 = initial_covariance(cfg.imu_spec, (sa, sa, sa), sv, 0.05, lat, h)
    return FilterStart(lat, lon, h, vel, quat_from_mat(C), P0)
