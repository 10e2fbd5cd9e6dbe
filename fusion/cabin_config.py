"""Configuration of the cabin navigator, in SI (service/navconfig.py maps the TOML onto it)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fusion.navigator_config import NavigatorConfig

Array = NDArray[np.float64]


@dataclass(frozen=True)
class CabinNavigatorConfig(NavigatorConfig):
    """Everything the cabin navigator needs, in SI (service/navconfig.py maps the TOML).

    What it shares with the Stewart's navigator (the site, the IMU's errors, the gate, the
    mode limits, the output) is in ``NavigatorConfig``.
    """

    # -- the IMU, and the gaps in its stream -----------------------------------------------
    mat_ci: Array = field(default_factory=lambda: np.eye(3))  # IMU sensor frame i -> c
    imu_lever_c: tuple[float, float, float] = (0.0, 0.0, 0.0)  # IMU origin in c, m
    imu_rate_hz: float = 200.0
    max_gap_s: float = 0.05  # IMU gaps up to this are bridged with the next sample's rates
    # a longer gap opens the covariance by what the cabin may do unseen: its speed (the
    # source change's 0.4 m/s with margin), acceleration and turn rate over the gap
    gap_speed_mps: float = 0.5
    gap_accel_mps2: float = 0.2
    gap_rate_deg_s: float = 0.5
    # -- the antennas and their fixes ------------------------------------------------------
    antennas_c: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    antenna_groups: dict[str, str] = field(default_factory=dict)
    gnss_rate_hz: float = 20.0  # epochs per second of the receivers (for float fixes' weight)
    min_quality: int = 4
    float_policy: str = "downweight"  # refuse | downweight | accept
    float_sigma_m: float = 0.10
    default_sigma_enu_m: tuple[float, float, float] = (0.006, 0.006, 0.0085)
    min_sigma_m: float = 0.001
    # time-correlated (multipath) part of each antenna's error, 1-sigma E, N, U in m, and its
    # correlation time. "gauss_markov": a first-order Gauss-Markov state per antenna and axis
    # in the filter (the fixes' white part alone in R); "white": the fixes are applied as
    # white noise and the reported sigmas never fall below what this part, averaged over the
    # antennas in use, leaves in position and attitude (the floors of cabin_estimate)
    gnss_correlated_sigma_m: tuple[float, float, float] = (0.0042, 0.0042, 0.006)
    gnss_corr_time_s: float = 60.0
    gnss_error_model: str = "gauss_markov"  # gauss_markov | white
    use_gnss_velocity: bool = True
    gnss_velocity_sigma_mps: float = 0.03
    latency_horizon_s: float = 0.4
    gnss_timeout_s: float = 1.0
    cov_interval_s: float = 0.25  # covariance propagated at each GNSS update, else this often
    # -- the start: coarse and fine alignment ----------------------------------------------
    coarse_align_s: float = 5.0
    align_velocity_sigma_mps: float = 0.05
    align_position_sigma_m: float = 0.3
    align_update_interval_s: float = 0.1
    init_sigma_att_deg: float = 0.5
    init_sigma_vel_mps: float = 0.5
    # an antenna the start from the baselines finds inconsistent is held out this long
    start_hold_s: float = 10.0
    # -- integrity and modes ---------------------------------------------------------------
    reject_streak_s: float = 3.0
    # an antenna whose every fix the gate refuses this long, while it reports, is a problem
    antenna_refused_problem_s: float = 10.0
    nees_window: int = 200
    divergence_nis: float = 4.0
    # a good mode (gnss_ins, ins_only) is a pose within the 15 mm, 0.1 deg requirement at
    # two sigma; past these the cabin is invalid, however it is aided
    good_max_sigma_position_m: float = 0.0075
    good_max_sigma_attitude_deg: float = 0.05
    # and with the velocity known: 10 mm/s is 1 mm over the 0.1 s between sigma refreshes
    good_max_sigma_velocity_mps: float = 0.01
    # -- the smoother, and the name the estimates carry -----------------------------------
    smoother: bool = False  # record for smoothed() (replays; memory grows with the run)
    body: str = "cabin"
