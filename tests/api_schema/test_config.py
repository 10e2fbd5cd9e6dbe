"""The configuration's own checks: transports, the Stewart's legs, unique names, one IMU a body."""

from __future__ import annotations

from typing import Any

import pytest
from pydantic import ValidationError

from api_schema.config import FeedNavConfig, StewartGeometry, WeatherSensor
from api_schema.defaults import default_config


def _raw() -> dict[str, Any]:
    return default_config().model_dump(mode="json")


def test_transport_scheme_is_checked() -> None:
    assert WeatherSensor(name="w", transport="serial:///dev/ttyS0?baud=19200").enabled
    with pytest.raises(ValidationError, match="transport must start with"):
        WeatherSensor(name="w", transport="http://host:1")


def test_a_stewart_has_six_legs_and_a_stroke() -> None:
    g = StewartGeometry()
    with pytest.raises(ValidationError, match="six base and six platform"):
        StewartGeometry(base_joints_m=g.base_joints_m[:5])
    with pytest.raises(ValidationError, match="leg_min_m must be below leg_max_m"):
        StewartGeometry(leg_min_m=3.0, leg_max_m=2.5)


def test_sensor_names_are_unique() -> None:
    raw = _raw()
    raw["sensors"][3]["name"] = raw["sensors"][2]["name"]
    with pytest.raises(ValidationError, match="repeated: gnss1"):
        FeedNavConfig.model_validate(raw)


def test_one_enabled_imu_per_body() -> None:
    raw = _raw()
    raw["sensors"][1]["body"] = "cabin"
    with pytest.raises(ValidationError, match="at most one enabled IMU per body"):
        FeedNavConfig.model_validate(raw)
    raw["sensors"][1]["enabled"] = False
    assert len(FeedNavConfig.model_validate(raw).sensors_of("imu")) == 1


def test_unknown_fields_are_refused() -> None:
    raw = _raw()
    raw["filter"]["no_such_knob"] = 1.0
    with pytest.raises(ValidationError, match="no_such_knob"):
        FeedNavConfig.model_validate(raw)
