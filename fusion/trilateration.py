"""Total-station fixes of one prism: distance intersection and the single-station polar fix.

Distance intersection (the paper's TS method): the prism position x minimises
``sum_i ((|x - s_i| - d_i) / sigma_i)^2`` over the stations s_i, solved by Gauss-Newton. Its
covariance is ``(H^T W H)^-1`` with H the unit line-of-sight rows; the standardized
residuals and the chi-square ``sum r_i^2`` (dof = n - 3) expose a wrong station coordinate or
an uncorrected atmosphere. The polar fix places the prism from one station's Hz, V and
slope distance in that station's levelled frame (see ``fusion.ts_measurements``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def distance_sigma_m(distance_m: float, sigma_mm: float = 0.5, sigma_ppm: float = 1.0) -> float:
    """A distance's 1-sigma from the data sheet's "a mm + b ppm" (added, as sheets mean it)."""
    return sigma_mm * 1e-3 + sigma_ppm * 1e-6 * abs(distance_m)


@dataclass(frozen=True)
class IntersectionResult:
    """A distance intersection: position in F, 3x3 covariance and the residuals."""

    pos: Array
    cov: Array
    residuals_m: Array
    std_residuals: Array
    chi2: float
    dof: int
    iterations: int
    ok: bool
    reason: str = ""


def _initial_guess(stations: Array, distances: Array) -> Array:
    """Linear solution of |x - s_i|^2 = d_i^2 differenced against the first station."""
    centroid = stations.mean(axis=0)
    guess = centroid + np.array([0.0, 0.0, float(np.mean(distances))])
    if len(stations) < 4:
        return np.asarray(guess, dtype=float)
    s0, d0 = stations[0], distances[0]
    a = 2.0 * (stations[1:] - s0)
    b = d0**2 - distances[1:] ** 2 + np.sum(stations[1:] ** 2, axis=1) - float(np.dot(s0, s0))
    sol, _, rank, _ = np.linalg.lstsq(a, b, rcond=None)
    if rank < 3 or not np.all(np.isfinite(sol)):
        return np.asarray(guess, dtype=float)
    return np.asarray(sol, dtype=float)


def intersect_distances(
    stations_F: Array,
    distances_m: Array,
    sigmas_m: Array,
    x0: Array | None = None,
    tol_m: float = 1e-9,
    max_iter: int = 20,
) -> IntersectionResult:
    """Weighted Gauss-Newton distance intersection of n >= 3 stations (positions in F)."""
    s = np.asarray(stations_F, dtype=float).reshape(-1, 3)
    d = np.asarray(distances_m, dtype=float).ravel()
    sig = np.asarray(sigmas_m, dtype=float).ravel()
    n = len(d)
    nan3 = np.full(3, np.nan)
    if (
        n < 3
        or len(s) != n
        or len(sig) != n
        or not (np.all(np.isfinite(s)) and np.all(np.isfinite(d)) and np.all(sig > 0))
    ):
        return IntersectionResult(
            nan3,
            np.full((3, 3), np.nan),
            np.full(n, np.nan),
            np.full(n, np.nan),
            math.nan,
            n - 3,
            0,
            False,
            "need at least three finite stations",
        )
    x = _initial_guess(s, d) if x0 is None else np.asarray(x0, dtype=float).copy()
    w = 1.0 / sig
    it = 0
    h = np.zeros((n, 3))
    for it in range(1, max_iter + 1):  # noqa: B007
        diff = x[None, :] - s
        rng = np.linalg.norm(diff, axis=1)
        h = diff / rng[:, None]
        r = d - rng
        dx, *_ = np.linalg.lstsq(h * w[:, None], r * w, rcond=None)
        x = x + dx
        if float(np.linalg.norm(dx)) < tol_m:
            break
    diff = x[None, :] - s
    rng = np.linalg.norm(diff, axis=1)
    h = diff / rng[:, None]
    resid = d - rng
    hw = h * w[:, None]
    info = hw.T @ hw
    if np.linalg.cond(info) > 1e12:
        return IntersectionResult(
            x,
            np.full((3, 3), np.nan),
            resid,
            resid * w,
            math.nan,
            n - 3,
            it,
            False,
            "geometry too weak (near-singular normal matrix)",
        )
    cov = np.linalg.inv(info)
    # standardized residuals use the residual covariance R - H P H^T (redundancy numbers)
    r_cov = np.diag(sig**2) - h @ cov @ h.T
    std = resid / np.sqrt(np.clip(np.diag(r_cov), 1e-30, None)) if n > 3 else resid * w
    chi2 = float(np.sum((resid * w) ** 2))
    return IntersectionResult(x, cov, resid, std, chi2, n - 3, it, True)


def polar_fix(
    station_F: Array,
    mat_F_station: Array,
    hz_rad: float,
    v_rad: float,
    slope_m: float,
    sigma_angle_rad: float,
    sigma_dist_m: float,
) -> tuple[Array, Array]:
    """Prism position in F (and its 3x3 covariance) from one station's Hz, V, slope distance.

    ``mat_F_station`` takes the station's levelled frame (x east, y north, z up along the
    station's own vertical, rotated so that Hz is clockwise from the station frame's north)
    to F; the direction there is (sin V sin Hz, sin V cos Hz, cos V).
    """
    sv, cv = math.sin(v_rad), math.cos(v_rad)
    sh, ch = math.sin(hz_rad), math.cos(hz_rad)
    u = np.array([sv * sh, sv * ch, cv])
    du_dhz = np.array([sv * ch, -sv * sh, 0.0])
    du_dv = np.array([cv * sh, cv * ch, -sv])
    pos = np.asarray(station_F, float) + slope_m * (mat_F_station @ u)
    jac = mat_F_station @ np.column_stack([slope_m * du_dhz, slope_m * du_dv, u])
    cov = jac @ np.diag([sigma_angle_rad**2, sigma_angle_rad**2, sigma_dist_m**2]) @ jac.T
    return pos, cov
