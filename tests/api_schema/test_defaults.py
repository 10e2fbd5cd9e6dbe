"""The reference layout: one pier table, the stations built from it, ports and names unique."""

from __future__ import annotations

import math

import pytest

from api_schema.config import TotalStationSensor
from api_schema.defaults import (
    INSTRUMENT_HEIGHT_M,
    PIER_DEPTH_M,
    REFLECTOR_RADIUS_M,
    STATION_PIERS,
    STATION_PRISMS,
    default_config,
    station_hz_zero_deg,
    station_position_F,
)


def test_stations_stand_on_their_piers() -> None:
    stations = [s for s in default_config().sensors if isinstance(s, TotalStationSensor)]
    assert len(stations) == len(STATION_PIERS) == len(STATION_PRISMS)
    for i, (s, (r, az), prism) in enumerate(
        zip(stations, STATION_PIERS, STATION_PRISMS, strict=True)
    ):
        x, y, z = s.station_F_m
        assert math.hypot(x, y) == pytest.approx(r, abs=1e-3)
        assert math.degrees(math.atan2(x, y)) % 360.0 == pytest.approx(az, abs=1e-3)
        ground = -math.sqrt(REFLECTOR_RADIUS_M**2 - r**2) - PIER_DEPTH_M
        assert z == pytest.approx(ground + INSTRUMENT_HEIGHT_M, abs=1e-4)
        assert s.prism == prism
        assert s.hz_zero_azimuth_deg == station_hz_zero_deg(i)
        assert s.station_F_m == station_position_F(r, az)


def test_names_and_ports_are_unique() -> None:
    sensors = default_config(host="10.0.0.1", base_port=20000).sensors
    names = [s.name for s in sensors]
    ports = [s.transport.rsplit(":", 1)[1] for s in sensors]
    assert len(set(names)) == len(names) and len(set(ports)) == len(ports)
    assert all(s.transport.split("//")[1].startswith("10.0.0.1:") for s in sensors)
