"""Kalman steps: Joseph form equals the textbook update and stays symmetric; gates."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats
from numpy.testing import assert_allclose

from fusion import kalman


def test_joseph_update_matches_textbook_and_is_symmetric() -> None:
    rng = np.random.default_rng(5)
    A = rng.normal(size=(15, 15))
    P = A @ A.T + np.eye(15)
    H = rng.normal(size=(6, 15))
    R = np.diag(rng.uniform(0.1, 1.0, 6))
    z = rng.normal(size=6)
    c = kalman.correct(P, z, H, R)
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    assert_allclose(c.dx, K @ z, rtol=1e-10)
    assert_allclose(c.P, (np.eye(15) - K @ H) @ P, rtol=1e-8, atol=1e-10)
    assert_allclose(c.P, c.P.T, atol=0)
    assert np.all(np.linalg.eigvalsh(c.P) > 0)
    assert c.nis == pytest.approx(float(z @ np.linalg.solve(S, z)))


def test_chi2_threshold() -> None:
    assert kalman.chi2_threshold(0.9999, 3) == pytest.approx(scipy.stats.chi2.ppf(0.9999, 3))
    assert kalman.chi2_threshold(0.99, 1) == pytest.approx(6.6349, rel=1e-4)
