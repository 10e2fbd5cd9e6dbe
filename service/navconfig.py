"""FeedNavConfig (TOML, degrees, data-sheet units) -> the navigators' plain-number configs."""

from __future__ import annotations

import math
from typing import Any

from api_schema.config import (
    ActuatorSensor,
    FeedNavConfig,
    GnssSensor,
    ImuSensor,
    ImuSpec,
    TotalStationSensor,
)
from fusion.cabin_config import CabinNavigatorConfig
from fusion.error_model import ImuErrorSpec
from fusion.navigator import CabinNavigator
from fusion.rotation import mat_from_ypr
from fusion.stewart import ABRotatorParams, StewartParams
from fusion.stewart_config import StationConfig, StewartNavigatorConfig
from fusion.stewart_navigator import StewartNavigator


def imu_error_spec(spec: ImuSpec) -> ImuErrorSpec:
    return ImuErrorSpec.from_datasheet(
        gyro_arw_deg_rt_h=spec.gyro_arw_deg_rt_h,
        gyro_bias_instability_deg_h=spec.gyro_bias_instability_deg_h,
        gyro_bias_repeatability_deg_h=spec.gyro_bias_repeatability_deg_h,
        gyro_bias_corr_time_s=spec.gyro_bias_corr_time_s,
        accel_vrw_ug_rt_hz=spec.accel_vrw_ug_rt_hz,
        accel_bias_ug=spec.accel_bias_ug,
        accel_bias_instability_ug=spec.accel_bias_instability_ug,
        accel_bias_corr_time_s=spec.accel_bias_corr_time_s,
        gyro_scale_ppm=spec.gyro_scale_ppm,
        accel_scale_ppm=spec.accel_scale_ppm,
    )


def body_imu(cfg: FeedNavConfig, body: str) -> ImuSensor | None:
    for s in cfg.sensors:
        if isinstance(s, ImuSensor) and s.enabled and s.body == body:
            return s
    return None


def _shared(cfg: FeedNavConfig, body: str, output_rate_hz: float | None) -> dict[str, Any]:
    """The ``NavigatorConfig`` fields of ``body``'s navigator: the same keys for both."""
    f = cfg.filter
    kw: dict[str, Any] = {
        "origin_ecef": cfg.site.origin_ecef_m,
        "gate_probability": f.gate_probability,
        "fine_align_s": f.fine_align_s,
        "imu_timeout_s": f.imu_timeout_s,
        "ins_only_limit_s": f.ins_only_limit_s,
        "max_sigma_position_m": f.max_sigma_position_m,
        "max_sigma_attitude_deg": f.max_sigma_attitude_deg,
        "output_rate_hz": output_rate_hz,
    }
    imu = body_imu(cfg, body)
    if imu is not None:
        kw["imu_spec"] = imu_error_spec(imu.spec)
    return kw


def stewart_config(
    cfg: FeedNavConfig, output_rate_hz: float | None = None
) -> StewartNavigatorConfig:
    geo = cfg.geometry
    f = cfg.filter
    imu = body_imu(cfg, "stewart")
    stations = tuple(
        StationConfig(
            name=s.name,
            pos_F=s.station_F_m,
            hz_zero_azimuth_deg=s.hz_zero_azimuth_deg,
            prism=s.prism,
            angle_sigma_arcsec=s.angle_sigma_arcsec,
            distance_sigma_mm=s.distance_sigma_mm,
            distance_sigma_ppm=s.distance_sigma_ppm,
            time_sigma_s=s.time_sigma_s,
            instrument_delay_s=s.instrument_delay_s,
            delay_sigma_s=s.delay_sigma_s,
        )
        for s in cfg.sensors
        if isinstance(s, TotalStationSensor) and s.enabled
    )
    act = next((s for s in cfg.sensors if isinstance(s, ActuatorSensor) and s.enabled), None)
    ab = geo.ab_rotator
    st = geo.stewart
    kw: dict[str, Any] = {}
    if act is not None:
        kw["ab_sigma_arcsec"] = act.ab_sigma_arcsec
        kw["leg_sigma_mm"] = act.leg_sigma_mm
    if imu is not None:
        kw["imu_rotation_ypr_deg"] = imu.mounting.rotation_deg
        kw["imu_lever_s"] = imu.mounting.lever_arm_m
    return StewartNavigatorConfig(
        **_shared(cfg, "stewart", output_rate_hz),
        stations=stations,
        prisms_s=dict(geo.prisms_s_m),
        ab=ABRotatorParams(
            pivot_c=ab.pivot_c_m,
            base_offset=ab.base_offset_m,
            a_limit_rad=math.radians(ab.a_limit_deg),
            b_limit_rad=math.radians(ab.b_limit_deg),
        ),
        stewart=StewartParams(
            base_joints=tuple(st.base_joints_m),
            platform_joints=tuple(st.platform_joints_m),
            home_s_in_base=st.home_s_in_base_m,
            leg_min_m=st.leg_min_m,
            leg_max_m=st.leg_max_m,
            max_inclination_rad=math.radians(st.max_inclination_deg),
        ),
        latency_horizon_s=f.ts_latency_horizon_s,
        ts_timeout_s=f.ts_timeout_s,
        ts_ins_max_sigma_position_m=f.ts_ins_max_sigma_position_m,
        ts_ins_max_sigma_attitude_deg=f.ts_ins_max_sigma_attitude_deg,
        **kw,
    )


def cabin_config(cfg: FeedNavConfig, output_rate_hz: float | None = None) -> CabinNavigatorConfig:
    f = cfg.filter
    imu = body_imu(cfg, "cabin")
    gnss = [s for s in cfg.sensors if isinstance(s, GnssSensor) and s.enabled]
    sc = f.gnss_sigma_mm
    kw: dict[str, Any] = {}
    if imu is not None:
        y, p, r = (math.radians(v) for v in imu.mounting.rotation_deg)
        kw["mat_ci"] = mat_from_ypr(y, p, r)
        kw["imu_lever_c"] = imu.mounting.lever_arm_m
        kw["imu_rate_hz"] = imu.rate_hz
    return CabinNavigatorConfig(
        **_shared(cfg, "cabin", output_rate_hz),
        antennas_c={s.name: s.antenna_c_m for s in gnss},
        antenna_groups={s.name: s.group for s in gnss},
        float_policy=f.float_policy,
        float_sigma_m=f.float_sigma_m,
        min_quality=f.min_gnss_quality,
        latency_horizon_s=f.latency_horizon_s,
        coarse_align_s=f.coarse_align_s,
        gnss_timeout_s=f.gnss_timeout_s,
        good_max_sigma_position_m=f.gnss_ins_max_sigma_position_m,
        good_max_sigma_attitude_deg=f.gnss_ins_max_sigma_attitude_deg,
        nees_window=f.nees_window,
        gnss_error_model=f.gnss_error_model,
        gnss_correlated_sigma_m=(
            1e-3 * sc[0] * math.sqrt(1.0 - f.gnss_white_share),
            1e-3 * sc[1] * math.sqrt(1.0 - f.gnss_white_share),
            1e-3 * sc[2] * math.sqrt(1.0 - f.gnss_white_share),
        ),
        gnss_corr_time_s=f.gnss_corr_time_s,
        gnss_rate_hz=max((s.rate_hz for s in gnss), default=20.0),
        default_sigma_enu_m=(1e-3 * sc[0], 1e-3 * sc[1], 1e-3 * sc[2]),
        **kw,
    )


def build_navigators(
    cfg: FeedNavConfig, every_sample: bool = False
) -> tuple[CabinNavigator | None, StewartNavigator | None]:
    """The cabin and Stewart navigators for ``cfg`` (None for a body without an IMU).

    They build an estimate only on the publication grid (``output.pose_rate_hz``, the
    estimates ``PoseDecimator`` publishes), or with ``every_sample`` one per IMU sample.
    """
    rate = None if every_sample else cfg.output.pose_rate_hz
    stewart = StewartNavigator(stewart_config(cfg, rate)) if body_imu(cfg, "stewart") else None
    cabin = CabinNavigator(cabin_config(cfg, rate)) if body_imu(cfg, "cabin") else None
    return cabin, stewart
