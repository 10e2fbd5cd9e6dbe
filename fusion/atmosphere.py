"""Atmospheric correction of total-station distances (DESIGN §4, Leica TM30 constants).

An EDM measures its distance through air of an assumed standard refractive index. The first
velocity correction ``dD1`` (ppm) brings the raw distance to the true one:
``D_true = D_raw * (1 + dD1 * 1e-6)``. The instrument itself multiplies the raw distance by
``(1 + ppm_set * 1e-6)`` with the ppm it was told to use (``TMC_SetAtmPpm``), so a reported
distance is ``D_true * (1 + ppm_set 1e-6) / (1 + dD1 1e-6)``.
"""

from __future__ import annotations

import math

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
