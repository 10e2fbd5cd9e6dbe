"""Atmospheric correction of total-station distances (DESIGN §4, Leica TM30 constants).

An EDM measures its distance through air of an assumed standard refractive index. The first
velocity correction ``dD1`` (ppm) brings the raw distance to the true one:
``D_true = D_raw * (1 + dD1 * 1e-6)``. The instrument itself multiplies the raw distance by
``(1 + ppm_set * 1e-6)`` with the ppm it was told to use (``TMC_SetAtmPpm``), so a reported
distance is ``D_true * (1 + ppm_set 1e-6) / (1 + dD1 1e-6)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

K1_TM30 = 286.34
K2_TM30 = 0.29525
ALPHA_PER_C = 1.0 / 273.15
HUMIDITY_COEF = 4.126e-4


def ppm_tm30(temp_c: float, pressure_hpa: float, humidity_pct: float) -> float:
    """First velocity correction dD1 in ppm from t (deg C), p (hPa), relative humidity (%)."""
    x = 7.5 * temp_c / (237.3 + temp_c) + 0.7857
    scale = 1.0 + ALPHA_PER_C * temp_c
    return float(
        K1_TM30 - (K2_TM30 * pressure_hpa / scale - HUMIDITY_COEF * humidity_pct / scale * 10.0**x)
    )


def corrected_distance(reported_m: float, ppm_set: float, ppm_atm: float) -> float:
    """True distance from a reported one (instrument ppm ``ppm_set``, atmosphere ``ppm_atm``)."""
    return reported_m * (1.0 + ppm_atm * 1e-6) / (1.0 + ppm_set * 1e-6)


def reported_distance(true_m: float, ppm_set: float, ppm_atm: float) -> float:
    """What an instrument reports for a true distance (the inverse of ``corrected_distance``)."""
    return true_m * (1.0 + ppm_set * 1e-6) / (1.0 + ppm_atm * 1e-6)


def weather_is_plausible(temp_c: float, pressure_hpa: float, humidity_pct: float) -> bool:
    """Values a weather station on a mountain site can give (rejects NaN and garbage)."""
    vals = (temp_c, pressure_hpa, humidity_pct)
    if not all(math.isfinite(v) for v in vals):
        return False
    # a saturated hygrometer reads a little over 100 %: plausible (clip it before use)
    return (
        -50.0 <= temp_c <= 60.0
        and 500.0 <= pressure_hpa <= 1100.0
        and -2.0 <= humidity_pct <= 110.0
    )


def standard_pressure_hpa(height_m: float) -> float:
    """ICAO standard-atmosphere pressure at a height above sea level (hPa)."""
    return float(1013.25 * (1.0 - 2.25577e-5 * height_m) ** 5.25588)


@dataclass(eq=False)
class WeatherScreen:
    """Refuses weather readings the air at the site cannot give.

    One wrong barometer biases every total-station distance by the same ppm (27 ppm for
    100 hPa: 5 mm at 200 m), an error the stations cannot see among themselves. Pressure is
    refused when it is more than ``band_hpa`` from the standard atmosphere at the site, or
    when it (or the temperature) jumps from the last accepted reading by more than the air
    can change in that time; after a long refusal the allowed change grows, so a real drift
    is accepted again.
    """

    expected_pressure_hpa: float
    band_hpa: float = 60.0
    jump_hpa: float = 3.0
    drift_hpa_per_h: float = 10.0
    jump_c: float = 5.0
    drift_c_per_h: float = 15.0
    last_reason: str | None = field(default=None, init=False)
    _last: tuple[float, float, float] | None = field(default=None, init=False)  # t, temp, pressure

    def check(
        self, t: float, temp_c: float, pressure_hpa: float, humidity_pct: float
    ) -> str | None:
        """The reason to refuse this reading, or None (and remember it as the last good one)."""
        reason = self._reason(t, temp_c, pressure_hpa, humidity_pct)
        self.last_reason = reason
        if reason is None:
            self._last = (t, temp_c, pressure_hpa)
        return reason

    def _reason(self, t: float, temp_c: float, p: float, humidity_pct: float) -> str | None:
        if not weather_is_plausible(temp_c, p, humidity_pct):
            return "out of range"
        if abs(p - self.expected_pressure_hpa) > self.band_hpa:
            return (
                f"pressure {p:.1f} hPa is {p - self.expected_pressure_hpa:+.0f} hPa "
                "from the site's standard atmosphere"
            )
        if self._last is not None:
            t0, temp0, p0 = self._last
            hours = abs(t - t0) / 3600.0
            if abs(p - p0) > self.jump_hpa + self.drift_hpa_per_h * hours:
                return f"pressure jumped {p - p0:+.1f} hPa"
            if abs(temp_c - temp0) > self.jump_c + self.drift_c_per_h * hours:
                return f"temperature jumped {temp_c - temp0:+.1f} C"
        return None
