"""TM30 first velocity correction and the reported/corrected distance pair."""

from __future__ import annotations

import math

import pytest

from fusion.atmosphere import (
    corrected_distance,
    ppm_tm30,
    reported_distance,
    weather_is_plausible,
)


def test_standard_atmosphere_is_near_zero_ppm() -> None:
    # Leica's reference atmosphere: 12 deg C, 1013.25 hPa, 60 % gives (almost) 0 ppm
    assert ppm_tm30(12.0, 1013.25, 60.0) == pytest.approx(0.0, abs=0.5)


def test_hand_computed_value_at_fast() -> None:
    t, p, h = 15.0, 890.0, 70.0
    x = 7.5 * t / (237.3 + t) + 0.7857
    expected = 286.34 - (0.29525 * p / (1 + t / 273.15) - 4.126e-4 * h / (1 + t / 273.15) * 10**x)
    assert ppm_tm30(t, p, h) == pytest.approx(expected, rel=1e-12)
    # DESIGN §4: +21 to +48 ppm at FAST
    assert 21.0 < ppm_tm30(t, p, h) < 48.0
    assert 21.0 < ppm_tm30(5.0, 880.0, 90.0) < 48.0 and 21.0 < ppm_tm30(28.0, 895.0, 80.0) < 48.0


def test_sensitivities_have_the_physical_sign() -> None:
    base = ppm_tm30(15.0, 890.0, 70.0)
    assert ppm_tm30(16.0, 890.0, 70.0) - base == pytest.approx(0.95, abs=0.15)  # ~ +1 ppm/K
    assert ppm_tm30(15.0, 893.33, 70.0) - base == pytest.approx(-1.0, abs=0.1)  # ~ -0.3 ppm/hPa
    assert ppm_tm30(15.0, 890.0, 80.0) > base


def test_reported_and_corrected_distance_are_inverse() -> None:
    d = 231.4567
    for ppm_set, ppm_atm in [(0.0, 35.0), (35.0, 35.0), (20.0, 41.5)]:
        rep = reported_distance(d, ppm_set, ppm_atm)
        assert corrected_distance(rep, ppm_set, ppm_atm) == pytest.approx(d, abs=1e-12)
    # instrument already set to the right ppm: nothing left to correct
    assert reported_distance(d, 35.0, 35.0) == pytest.approx(d, abs=1e-12)
    # uncorrected 35 ppm at 300 m is about 10 mm
    assert d - reported_distance(d, 0.0, 35.0) == pytest.approx(d * 35e-6, rel=1e-3)


def test_plausibility() -> None:
    assert weather_is_plausible(15.0, 890.0, 70.0)
    assert not weather_is_plausible(math.nan, 890.0, 70.0)
    assert not weather_is_plausible(15.0, 89.0, 70.0)
    assert not weather_is_plausible(15.0, 890.0, 170.0)


def test_standard_pressure_at_fast() -> None:
    from fusion.atmosphere import standard_pressure_hpa

    assert standard_pressure_hpa(0.0) == pytest.approx(1013.25)
    # FAST's total stations stand about 900 m above sea level
    assert 895.0 < standard_pressure_hpa(900.0) < 925.0


def test_weather_screen_refuses_a_wrong_barometer_and_jumps() -> None:
    from fusion.atmosphere import WeatherScreen, standard_pressure_hpa

    screen = WeatherScreen(standard_pressure_hpa(900.0))
    assert screen.check(0.0, 15.0, 890.0, 60.0) is None
    assert screen.check(1.0, 15.1, 890.2, 60.0) is None
    reason = screen.check(2.0, 15.0, 790.0, 60.0)  # 100 hPa low: 27 ppm on every distance
    assert reason is not None and "standard atmosphere" in reason
    reason = screen.check(3.0, 15.0, 880.0, 60.0)  # plausible level, impossible jump
    assert reason is not None and "jumped" in reason
    assert screen.check(4.0, 25.0, 890.2, 60.0) is not None  # temperature jump
    assert screen.check(5.0, float("nan"), 890.2, 60.0) == "out of range"
    assert screen.check(6.0, 15.2, 890.3, 60.0) is None
    # a slow real change after a long refusal is accepted again
    assert screen.check(6.0 + 3 * 3600.0, 15.0, 905.0, 60.0) is None
