"""Kalman steps: ``innovation`` + ``joseph`` against the textbook update in numpy (stays
symmetric and positive definite), the back-dated H; gates."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats
from numpy.testing import assert_allclose

from fusion import kalman


def _problem(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(15, 15))
    P = A @ A.T + np.eye(15)
    H = rng.normal(size=(6, 15))
    R = np.diag(rng.uniform(0.1, 1.0, 6))
    return P, H, R, rng.normal(size=6)


def test_joseph_update_matches_textbook_and_is_symmetric() -> None:
    P, H, R, z = _problem(5)
    H2, PHt, S, finite = kalman.innovation(P, H, R, z, np.zeros((15, 15)), 0.0)
    assert finite and H2 is H
    dx, Pn, nis = kalman.joseph(P, PHt, S, H, R, z)
    # the reference: the gain from a solve with S (not its inverse), the short-form posterior
    S_ref = H @ P @ H.T + R
    assert_allclose(S, S_ref, rtol=1e-12)
    K = np.linalg.solve(S_ref, H @ P).T
    assert_allclose(dx, K @ z, rtol=1e-10)
    assert_allclose(Pn, (np.eye(15) - K @ H) @ P, rtol=1e-8, atol=1e-10)
    assert_allclose(Pn, Pn.T, atol=0)
    assert np.all(np.linalg.eigvalsh(Pn) > 0)
    assert nis == pytest.approx(float(z @ np.linalg.solve(S_ref, z)), rel=1e-12)


def test_innovation_back_dates_H_and_flags_non_finite_input() -> None:
    P, H, R, z = _problem(6)
    F = np.random.default_rng(7).normal(scale=1e-3, size=(15, 15))
    Hb, PHt, S, finite = kalman.innovation(P, H, R, z, F, 0.2)
    assert finite
    assert_allclose(Hb, H - 0.2 * H @ F, rtol=1e-12)
    assert_allclose(PHt, P @ Hb.T, rtol=1e-12)
    assert_allclose(S, Hb @ P @ Hb.T + R, rtol=1e-12)
    assert kalman.innovation(P, H, R, z, F, 1e-7)[0] is H  # below a microsecond: as it is
    bad = z.copy()
    bad[2] = np.nan
    assert kalman.innovation(P, H, R, bad, F, 0.0)[3] is False


def test_chi2_threshold() -> None:
    assert kalman.chi2_threshold(0.9999, 3) == pytest.approx(scipy.stats.chi2.ppf(0.9999, 3))
    assert kalman.chi2_threshold(0.99, 1) == pytest.approx(6.6349, rel=1e-4)
    # bit for bit scipy.stats' own value (the gates must not move), edges included
    for p in (1e-6, 0.5, 0.9, 0.99, 0.999, 0.9999, 0.99999, 1.0 - 1e-9, 0.0, 1.0):
        for dof in (*range(1, 41), 0, -1):
            want = float(scipy.stats.chi2.ppf(p, dof))
            got = kalman.chi2_threshold(p, dof)
            assert got == want or (math.isnan(got) and math.isnan(want)), (p, dof)
