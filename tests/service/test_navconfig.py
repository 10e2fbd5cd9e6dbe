"""service.navconfig: the TOML's configuration (degrees, data-sheet units) becomes the
navigators' plain numbers, the plant's geometry included (fusion keeps no table of it)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

from api_schema.config import FeedNavConfig, ImuSpec
from api_schema.defaults import default_config
from fusion.rotation import mat_from_ypr
from service.navconfig import (
    build_navigators,
    cabin_config,
    imu_error_spec,
    stewart_config,
)
from tests.fusion.stewart_truth import reference_stations


def _cfg(edit: Callable[[dict[str, Any]], None] | None = None) -> FeedNavConfig:
    raw = default_config().model_dump(mode="json")
    if edit is not None:
        edit(raw)
    return FeedNavConfig.model_validate(raw)


def _sensor(raw: dict[str, Any], name: str) -> dict[str, Any]:
    return next(s for s in raw["sensors"] if s["name"] == name)


def test_the_stewart_navigator_gets_the_configured_stations_and_prisms() -> None:
    def edit(raw: dict[str, Any]) -> None:
        _sensor(raw, "ts4")["enabled"] = False
        _sensor(raw, "ts2")["angle_sigma_arcsec"] = 1.0
        raw["geometry"]["prisms_s_m"]["p3"] = [0.5, -0.5, -0.3]

    cfg = _cfg(edit)
    sc = stewart_config(cfg)
    assert [s.name for s in sc.stations] == ["ts1", "ts2", "ts3", "ts5", "ts6"]
    ts = {s.name: s for s in cfg.sensors}
    for st in sc.stations:
        src = ts[st.name]
        assert st.pos_F == src.station_F_m  # type: ignore[union-attr]
        assert st.hz_zero_azimuth_deg == src.hz_zero_azimuth_deg  # type: ignore[union-attr]
        assert st.prism == src.prism  # type: ignore[union-attr]
    assert sc.stations[1].angle_sigma_arcsec == 1.0 and sc.stations[0].angle_sigma_arcsec == 0.5
    assert sc.prisms_s["p3"] == (0.5, -0.5, -0.3) and set(sc.prisms_s) == {"p1", "p2", "p3"}


def test_the_tests_reference_stations_are_the_services() -> None:
    """The Stewart test truth and the service build the piers from the same defaults."""
    service = stewart_config(default_config()).stations
    truth = reference_stations()
    assert [(s.name, s.pos_F, s.hz_zero_azimuth_deg, s.prism) for s in service] == [
        (s.name, s.pos_F, s.hz_zero_azimuth_deg, s.prism) for s in truth
    ]
    assert len(service) == 6


def test_stewart_geometry_and_mounting_are_converted_to_radians_and_si() -> None:
    def edit(raw: dict[str, Any]) -> None:
        raw["geometry"]["ab_rotator"]["a_limit_deg"] = 30.0
        raw["geometry"]["stewart"]["max_inclination_deg"] = 20.0
        imu = _sensor(raw, "imu_stewart")
        imu["mounting"] = {"rotation_deg": [90.0, 0.0, 180.0], "lever_arm_m": [0.2, -0.1, 0.3]}
        _sensor(raw, "actuators")["leg_sigma_mm"] = 0.5

    sc = stewart_config(_cfg(edit), output_rate_hz=25.0)
    assert sc.ab.a_limit_rad == pytest.approx(math.radians(30.0))
    assert sc.stewart.max_inclination_rad == pytest.approx(math.radians(20.0))
    assert sc.stewart.home_s_in_base == default_config().geometry.stewart.home_s_in_base_m
    assert sc.imu_rotation_ypr_deg == (90.0, 0.0, 180.0) and sc.imu_lever_s == (0.2, -0.1, 0.3)
    assert sc.leg_sigma_mm == 0.5 and sc.output_rate_hz == 25.0


def test_the_cabin_navigator_gets_the_enabled_antennas_and_the_imu_mounting() -> None:
    def edit(raw: dict[str, Any]) -> None:
        _sensor(raw, "gnss5")["enabled"] = False
        imu = _sensor(raw, "imu_cabin")
        imu["mounting"] = {"rotation_deg": [30.0, 2.0, -1.0], "lever_arm_m": [0.5, 0.3, 0.2]}
        imu["rate_hz"] = 400.0
        raw["filter"]["float_policy"] = "refuse"

    cfg = _cfg(edit)
    cc = cabin_config(cfg)
    gnss = {s.name: s for s in cfg.sensors if s.kind == "gnss"}
    assert set(cc.antennas_c) == set(gnss) - {"gnss5"}
    assert cc.antennas_c["gnss2"] == gnss["gnss2"].antenna_c_m  # type: ignore[attr-defined]
    groups = {"gnss1": "beidou", "gnss2": "leica", "gnss3": "beidou", "gnss4": "leica"}
    assert cc.antenna_groups == groups | {"gnss6": "leica"}
    want = mat_from_ypr(math.radians(30.0), math.radians(2.0), math.radians(-1.0))
    assert_allclose(np.asarray(cc.mat_ci), want, atol=1e-15)
    assert cc.imu_lever_c == (0.5, 0.3, 0.2) and cc.imu_rate_hz == 400.0
    assert cc.float_policy == "refuse"


def test_imu_data_sheet_units_become_si() -> None:
    spec = imu_error_spec(ImuSpec(gyro_arw_deg_rt_h=0.002, gyro_scale_ppm=50.0, accel_bias_ug=200))
    assert spec.gyro_arw == pytest.approx(0.002 * math.pi / 180.0 / 60.0)  # deg/sqrt(h)
    assert spec.gyro_scale == pytest.approx(50e-6)
    assert spec.accel_bias_init == pytest.approx(200e-6 * 9.80665)


def test_a_body_without_an_imu_gets_no_navigator_and_the_rate_follows_the_pose_rate() -> None:
    def edit(raw: dict[str, Any]) -> None:
        _sensor(raw, "imu_stewart")["enabled"] = False
        raw["output"]["pose_rate_hz"] = 20.0

    cfg = _cfg(edit)
    cabin, stewart = build_navigators(cfg)
    assert stewart is None and cabin is not None
    assert cabin.cfg.output_rate_hz == 20.0
    cabin_all, _ = build_navigators(cfg, every_sample=True)
    assert cabin_all is not None and cabin_all.cfg.output_rate_hz is None
    both = build_navigators(default_config())
    assert all(n is not None for n in both)
