"""Configuration of the Stewart navigator: plain numbers (the service maps the TOML onto it).

The plant's geometry (the total stations and the prisms) has no default here: it comes from
the configuration (``service.navconfig`` maps ``api_schema.defaults`` or the TOML onto it), so
the pier table has one home, ``api_schema.defaults``. Without stations the navigator runs on
the kinematic chain alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from fusion.navigator_config import NavigatorConfig
from fusion.stewart import ABRotatorParams, StewartParams
from fusion.types import Vec3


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
    time_sigma_s: float = 0.002
    instrument_delay_s: float = 0.010  # how its observations were dated (reported only)
    delay_sigma_s: float = 0.3  # 1-sigma of the distances' dating before calibration, s


@dataclass(frozen=True)
class StewartNavigatorConfig(NavigatorConfig):
    """Everything the Stewart navigator needs, in plain numbers (the service maps the TOML).

    What it shares with the cabin's navigator (the site, the IMU's errors, the gate, the mode
    limits, the output) is in ``NavigatorConfig``.
    """

    # -- the plant: stations, prisms, the IMU's mounting, the A-B rotator and the legs -----
    stations: tuple[StationConfig, ...] = ()
    prisms_s: dict[str, Vec3] = field(default_factory=dict)
    imu_rotation_ypr_deg: Vec3 = (0.0, 0.0, 0.0)
    imu_lever_s: Vec3 = (0.3, 0.0, 0.1)
    ab: ABRotatorParams = field(default_factory=ABRotatorParams)
    stewart: StewartParams = field(default_factory=StewartParams)
    ab_sigma_arcsec: float = 0.4
    leg_sigma_mm: float = 1.0
    # -- the total stations' measurements --------------------------------------------------
    latency_horizon_s: float = 0.6
    ts_timeout_s: float = 6.0
    use_ts_angles: bool = True
    reduced_accuracy_scale: float = 3.0
    weather_max_age_s: float = 600.0
    no_weather_ppm_sigma: float = 30.0
    ts_init_window_s: float = 3.0
    # -- their timing ----------------------------------------------------------------------
    angle_delay_sigma_s: float = 0.05  # 1-sigma of the angles' dating before calibration, s
    calibrate_ts_timing: bool = True
    common_ts_timing: bool = True  # the stations' common timing from the kinematic chain
    # the calibration's own variance enters R this many times over (its error is common to
    # the measurements of the next seconds: ten at least)
    ts_timing_corr_count: float = 10.0
    # the distances' calibration keeps what leaves its window, fading over this time (s;
    # 0: a sliding window alone), and fits the instrument clock's drift against the host's
    # (1-sigma prior, ppm; 0: none) beside the constant offset (fusion.ts_timing)
    range_calibration_memory_s: float = 600.0
    range_clock_drift_ppm: float = 50.0
    # each station's angle dating error as a state of the filter (an augmented state, a
    # random walk from the prior angle_time_sigma_s wandering angle_time_walk_s_rt_s per
    # root second), not as a calibration applied from outside with its variance in R:
    # GeoCOM measures the angles at the call, which the driver dates at the middle of
    # request and reply, and what is left is the link's asymmetry within that interval.
    # A state's estimate past time_state_chi2 (the mean of x^2 / (prior - P) over its last
    # time_state_window updates) is a station error it absorbs (a coordinate or prism a few
    # mm off moves at 0.4 m/s like 10 ms of dating): the station is excluded, its state
    # starts again. The distances' dating can be a state too (range_time_states), but a
    # distance offset at a steady range rate is a dating error of any size, so such a state
    # hides a station's fault from the monitor: off, the calibration (which fits a constant
    # offset beside the dating) is applied instead
    angle_time_states: bool = True
    angle_time_sigma_s: float = 0.002
    angle_time_walk_s_rt_s: float = 1e-4
    range_time_states: bool = False
    range_time_walk_s_rt_s: float = 5e-4
    # the distances' dating error as consider (Schmidt) states instead: valued by the
    # calibration, with its sigma, never corrected by the filter (so a station's offset
    # cannot hide in them), but carried with their correlations, so that an error the
    # calibration leaves, common to minutes of distances, reaches the pose's sigma as what
    # it is (in R it would average away as white noise)
    range_time_consider: bool = True
    time_state_chi2: float = 30.0
    time_state_window: int = 20
    # a calibrated timing this far (s) from the configured one is a problem in /health (the
    # DistTime envelope alone leaves up to about 60 ms, which the calibration takes up)
    timing_problem_s: float = 0.1
    timing_problem_hold_s: float = 10.0  # a station's timing finding holds this long first
    # how long the attitude error a motion leaves through the stations' timing is held in
    # the published sigma: its variance fades with this time constant, the sigma with
    # twice it (the error a 0.4 m/s slew left faded over about 150 s in the field runs)
    ts_timing_attitude_memory_s: float = 60.0
    # -- their integrity -------------------------------------------------------------------
    # a station whose median NIS per degree of freedom over the last ``exclude_window``
    # measurements exceeds ``exclude_nis`` and ``exclude_ratio`` times the other stations'
    # is excluded for ``exclude_s`` (doubling on each repeat, up to 16 times)
    exclude_window: int = 100
    exclude_nis: float = 3.0
    exclude_ratio: float = 3.0
    exclude_s: float = 60.0
    # -- the kinematic chain (the cabin's pose, the A-B encoders, the legs) ----------------
    chain_timeout_s: float = 2.0
    cabin_max_age_s: float = 0.3
    chain_rate_ts_hz: float = 1.0
    chain_rate_kinematic_hz: float = 10.0
    init_vel_baseline_s: float = 0.3
    chain_att_floor_deg: float = 0.01
    chain_att_floor_ts_deg: float = 0.05
    chain_pos_floor_m: float = 0.5e-3
    calibrate_chain: bool = True
    calibration_tau_s: float = 30.0
    cabin_error_tau_s: float = 60.0
    # the chain's calibration (filter - chain while total stations aid) stays within what the
    # plant allows: the cabin's error (15 mm) and the encoders' (1 mm), with margin; an offset
    # beyond is not learnt, and is a problem
    chain_calibration_max_m: float = 0.05
    # -- modes -----------------------------------------------------------------------------
    ts_ins_max_sigma_position_m: float = 0.0015
    ts_ins_max_sigma_attitude_deg: float = 0.05
    min_align_s: float = 10.0
    aligned_sigma_pos_m: float = 0.003
    aligned_sigma_att_deg: float = 0.05
    ts_settle_count: int = 12
    # re-opening the filter this often within reopen_window_s is itself a fault to report
    reopen_problem_count: int = 3
    reopen_window_s: float = 60.0
    # -- the filter's start, its re-opening, and the blend of the published pose -----------
    init_sigma_vel_mps: float = 0.01
    ts_init_sigma_att_deg: float = 1.0
    ts_init_sigma_pos_m: float = 0.03
    ts_init_sigma_vel_mps: float = 0.3
    lockout_count: int = 12
    reopen_sigma_m: float = 0.02
    reopen_sigma_vel_mps: float = 0.02
    reopen_sigma_att_deg: float = 0.2
    blend_tau_s: float = 1.0
    blend_window_s: float = 10.0
