"""Distance intersection: covariance against Monte Carlo, residuals expose blunders."""

from __future__ import annotations

import math

import numpy as np
from scipy.stats import chi2 as chi2_dist

from api_schema.defaults import STATION_PIERS, station_position_F
from fusion.atmosphere import reported_distance
from fusion.trilateration import distance_sigma_m, intersect_distances, polar_fix

STATIONS = np.array([station_position_F(r, az) for r, az in STATION_PIERS])
PRISM = np.array([12.0, -8.0, -160.5])


def _sigmas(d: np.ndarray) -> np.ndarray:
    return np.array([distance_sigma_m(float(x)) for x in d])


def test_exact_distances_give_the_prism_from_a_cold_start() -> None:
    d = np.linalg.norm(PRISM - STATIONS, axis=1)
    res = intersect_distances(STATIONS, d, _sigmas(d))
    assert res.ok
    np.testing.assert_allclose(res.pos, PRISM, atol=1e-8)
    assert res.chi2 < 1e-6 and res.dof == 3


def test_covariance_agrees_with_monte_carlo_spread() -> None:
    rng = np.random.default_rng(7)
    d0 = np.linalg.norm(PRISM - STATIONS, axis=1)
    sig = _sigmas(d0)
    pos, chis = [], []
    for _ in range(4000):
        res = intersect_distances(STATIONS, d0 + sig * rng.normal(size=6), sig, x0=PRISM + 0.05)
        pos.append(res.pos)
        chis.append(res.chi2)
    ref = intersect_distances(STATIONS, d0, sig)
    mc = np.cov(np.array(pos).T)
    np.testing.assert_allclose(np.sqrt(np.diag(mc)), np.sqrt(np.diag(ref.cov)), rtol=0.05)
    corr = lambda c: c / np.sqrt(np.outer(np.diag(c), np.diag(c)))  # noqa: E731
    np.testing.assert_allclose(corr(mc), corr(ref.cov), atol=0.05)
    bias = np.abs(np.mean(pos, axis=0) - PRISM)
    assert np.all(bias < 4 * np.sqrt(np.diag(ref.cov) / len(pos)))  # unbiased
    assert abs(np.mean(chis) - 3.0) < 0.2  # chi-square with n - 3 dof


def _chi2_rejects(distances: np.ndarray, stations: np.ndarray) -> tuple[bool, int]:
    res = intersect_distances(stations, distances, _sigmas(distances))
    worst = int(np.argmax(np.abs(res.std_residuals)))
    return res.chi2 > chi2_dist.ppf(0.999, res.dof), worst


def test_wrong_station_coordinate_shows_in_the_residuals() -> None:
    rng = np.random.default_rng(8)
    d = np.linalg.norm(PRISM - STATIONS, axis=1)
    d = d + _sigmas(d) * rng.normal(size=6)
    assert not _chi2_rejects(d, STATIONS)[0]
    wrong = STATIONS.copy()
    los = (PRISM - STATIONS[2]) / np.linalg.norm(PRISM - STATIONS[2])
    wrong[2] += 0.010 * los  # 10 mm blunder along the line of sight
    rejected, worst = _chi2_rejects(d, wrong)
    assert rejected and worst == 2


def test_uncorrected_ppm_shows_in_the_residuals() -> None:
    rng = np.random.default_rng(9)
    d_true = np.linalg.norm(PRISM - STATIONS, axis=1)
    noise = _sigmas(d_true) * rng.normal(size=6)
    ppm = 35.0
    d_rep = np.array([reported_distance(float(x), 0.0, ppm) for x in d_true]) + noise
    assert _chi2_rejects(d_rep, STATIONS)[0]
    d_corr = d_rep * (1 + ppm * 1e-6)
    assert not _chi2_rejects(d_corr, STATIONS)[0]


def test_polar_fix_and_its_covariance() -> None:
    rng = np.random.default_rng(10)
    st = STATIONS[0]
    hz0 = math.radians(37.0)
    mat = np.array(
        [[math.cos(hz0), math.sin(hz0), 0], [-math.sin(hz0), math.cos(hz0), 0], [0, 0, 1.0]]
    )  # Rz(-hz0): Hz = 0 points at azimuth hz0
    loc = mat.T @ (PRISM - st)
    d = float(np.linalg.norm(loc))
    hz = math.atan2(loc[0], loc[1])
    v = math.acos(loc[2] / d)
    pos, cov = polar_fix(st, mat, hz, v, d, math.radians(0.5 / 3600), 1e-3)
    np.testing.assert_allclose(pos, PRISM, atol=1e-9)
    sa = math.radians(0.5 / 3600)
    samples = [
        polar_fix(
            st,
            mat,
            hz + sa * rng.normal(),
            v + sa * rng.normal(),
            d + 1e-3 * rng.normal(),
            sa,
            1e-3,
        )[0]
        for _ in range(3000)
    ]
    np.testing.assert_allclose(
        np.sqrt(np.diag(np.cov(np.array(samples).T))), np.sqrt(np.diag(cov)), rtol=0.06
    )
