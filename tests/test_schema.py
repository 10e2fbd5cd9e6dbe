"""The shared vocabulary: api_schema mirrors fusion's names; the default layout validates."""

from __future__ import annotations

import typing

import pytest
from pydantic import ValidationError

from api_schema.config import FeedNavConfig
from api_schema.defaults import default_config
from api_schema.pose import ModeName
from fusion.types import Mode


def test_mode_names_agree() -> None:
    assert set(typing.get_args(ModeName)) == {m.value for m in Mode}


def test_default_layout_validates_and_round_trips() -> None:
    cfg = default_config()
    again = FeedNavConfig.model_validate(cfg.model_dump(mode="json"))
    assert again == cfg
    assert len(cfg.sensors_of("gnss")) == 6
    assert len(cfg.sensors_of("total_station")) == 6


def test_bad_sensor_field_is_named() -> None:
    raw = default_config().model_dump(mode="json")
    raw["sensors"][2]["antenna_c_m"] = [0.0, "x", 1.0]
    with pytest.raises(ValidationError) as err:
        FeedNavConfig.model_validate(raw)
    assert "antenna_c_m" in str(err.value)


def test_unknown_prism_refused() -> None:
    raw = default_config().model_dump(mode="json")
    raw["sensors"][8]["prism"] = "nope"
    with pytest.raises(ValidationError, match="prism"):
        FeedNavConfig.model_validate(raw)
