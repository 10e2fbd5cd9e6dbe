"""Kalman filter steps as pure functions: prediction, the Joseph-form correction, chi-square gates.

A correction is ``innovation`` then ``joseph``: for a prior covariance P and a residual
z = h(nominal) - measured with z = H dx + v, v ~ N(0, R), they give the error-state estimate,
the posterior covariance and the normalised innovation squared (NIS), ready for gating and
consistency checks; ``InsFilter.update`` gates the blocks of S between the two.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import scipy.special
from numpy.typing import NDArray

from fusion.jit import kernel

Array = NDArray[np.float64]


@lru_cache(maxsize=256)
def chi2_threshold(probability: float, dof: int) -> float:
    """Gate on the NIS: P(chi2(dof) <= threshold) = probability.

    ``scipy.stats.chi2.ppf(probability, dof)``, by its own formula 2 gammaincinv(dof / 2, p)
    (the same number), without importing scipy.stats: 0.44 s of CPU at every start of a
    process (``feednav replay``, each Monte Carlo seed). Outside 0 < p < 1 or for dof <= 0
    it is asked (its edge values: 0, inf, NaN)."""
    if 0.0 < probability < 1.0 and dof > 0:
        return float(2 * scipy.special.gammaincinv(dof / 2, probability))
    from scipy import stats  # (the rare case, at its cost)

    return float(stats.chi2.ppf(probability, dof))


@kernel
def innovation(
    P: Array, H: Array, R: Array, z: Array, F: Array, lag: float
) -> tuple[Array, Array, Array, bool]:
    """H back-dated by ``lag`` seconds to the state now (H - H F lag, F the system matrix;
    none below a microsecond), P H^T, S = H P H^T + R, and whether z, H and R are finite."""
    if lag > 1e-6:
        H = H - (H @ F) * lag
    finite = bool(np.isfinite(z.sum() + H.sum() + R.sum()))
    PHt = P @ H.T
    return H, PHt, H @ PHt + R, finite


@kernel
def joseph(
    P: Array, PHt: Array, S: Array, H: Array, R: Array, z: Array
) -> tuple[Array, Array, float]:
    """The correction from ``innovation``'s products, with S inverted directly (S is at most
    a few tens of rows): dx = K z, K = P H^T S^-1; the Joseph-form posterior
    P+ = (I - K H) P (I - K H)^T + K R K^T (symmetrised); and z^T S^-1 z."""
    Sinv = np.linalg.inv(0.5 * (S + S.T))
    K = PHt @ Sinv
    dx = K @ z
    IKH = np.eye(P.shape[0]) - K @ H
    Pn = IKH @ P @ IKH.T + K @ R @ K.T
    return dx, 0.5 * (Pn + Pn.T), float((z @ Sinv) @ z)


@kernel
def predict(P: Array, Phi: Array, Qd: Array) -> Array:
    """P+ = Phi P Phi^T + Qd, symmetrised."""
    Pn: Array = Phi @ P @ Phi.T + Qd
    return 0.5 * (Pn + Pn.T)
