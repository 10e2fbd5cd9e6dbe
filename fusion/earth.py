"""WGS84 Earth model and the frames e (ECEF), n (local ENU) and F (the FAST frame).

Positions on the ellipsoid are geodetic (lat, lon in rad, h ellipsoidal in m). ``mat_en`` takes
local ENU vectors to ECEF. The FAST frame F is the ENU tangent frame fixed at its origin
(DESIGN §2); it is reached through ECEF, never by a flat-earth shortcut.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

A = 6378137.0  # semi-major axis, m
FLATTENING = 1.0 / 298.257223563
B = A * (1.0 - FLATTENING)
E2 = FLATTENING * (2.0 - FLATTENING)  # first eccentricity squared
EP2 = E2 / (1.0 - E2)  # second eccentricity squared
OMEGA_IE = 7.292115e-5  # Earth rate, rad/s
GM = 3.986004418e14  # m^3/s^2
# Somigliana normal gravity
GAMMA_E = 9.7803253359  # at the equator, m/s^2
GAMMA_P = 9.8321849378  # at the poles
SOMIGLIANA_K = (B * GAMMA_P) / (A * GAMMA_E) - 1.0
_M = OMEGA_IE**2 * A**2 * B / GM

FAST_ORIGIN_ECEF: tuple[float, float, float] = (-1668557.9202, 5506865.9640, 2744946.0867)


def radii(lat: float) -> tuple[float, float]:
    """Meridian (R_M) and prime-vertical (R_N) radii of curvature at ``lat``, m."""
    s2 = math.sin(lat) ** 2
    w = math.sqrt(1.0 - E2 * s2)
    rn = A / w
    rm = rn * (1.0 - E2) / (w * w)
    return rm, rn


def gravity(lat: float, h: float) -> float:
    """Normal gravity magnitude (Somigliana with the second-order height term), m/s^2."""
    s2 = math.sin(lat) ** 2
    g0 = GAMMA_E * (1.0 + SOMIGLIANA_K * s2) / math.sqrt(1.0 - E2 * s2)
    return g0 * (
        1.0 - 2.0 / A * (1.0 + FLATTENING + _M - 2.0 * FLATTENING * s2) * h + 3.0 * h * h / (A * A)
    )


def earth_rate_n(lat: float) -> Array:
    """Earth rate resolved in local ENU, rad/s."""
    return np.array([0.0, OMEGA_IE * math.cos(lat), OMEGA_IE * math.sin(lat)])


def transport_rate_n(lat: float, h: float, vel_n: Array | tuple[float, float, float]) -> Array:
    """omega_en^n of paper eq. 13, rad/s."""
    rm, rn = radii(lat)
    ve, vn = float(vel_n[0]), float(vel_n[1])
    return np.array([-vn / (rm + h), ve / (rn + h), ve * math.tan(lat) / (rn + h)])


def geodetic_to_ecef(lat: float, lon: float, h: float) -> Array:
    """ECEF position of a geodetic point, m."""
    sl, cl = math.sin(lat), math.cos(lat)
    rn = A / math.sqrt(1.0 - E2 * sl * sl)
    return np.array(
        [(rn + h) * cl * math.cos(lon), (rn + h) * cl * math.sin(lon), (rn * (1.0 - E2) + h) * sl]
    )


def geodetic_to_ecef_t(lat: float, lon: float, h: float) -> tuple[float, float, float]:
    """Same as ``geodetic_to_ecef`` as a tuple of floats (cheap, for per-sample code)."""
    sl, cl = math.sin(lat), math.cos(lat)
    rn = A / math.sqrt(1.0 - E2 * sl * sl)
    return (
        (rn + h) * cl * math.cos(lon),
        (rn + h) * cl * math.sin(lon),
        (rn * (1.0 - E2) + h) * sl,
    )


def ecef_to_geodetic(r: Array | tuple[float, float, float]) -> tuple[float, float, float]:
    """Geodetic (lat, lon, h) of an ECEF point (iterated to sub-micrometre near the surface)."""
    x, y, z = float(r[0]), float(r[1]), float(r[2])
    lon = math.atan2(y, x)
    p = math.hypot(x, y)
    if p < 1e-9:
        lat = math.copysign(math.pi / 2.0, z)
        return lat, lon, abs(z) - B
    # Bowring's initial value, then Newton-like fixed point iterations
    theta = math.atan2(z * A, p * B)
    lat = math.atan2(z + EP2 * B * math.sin(theta) ** 3, p - E2 * A * math.cos(theta) ** 3)
    h = 0.0
    for _ in range(4):
        sl = math.sin(lat)
        rn = A / math.sqrt(1.0 - E2 * sl * sl)
        cl = math.cos(lat)
        h = p / cl - rn if abs(cl) > 1e-8 else abs(z) - B
        lat_new = math.atan2(z, p * (1.0 - E2 * rn / (rn + h)))
        if abs(lat_new - lat) < 1e-15:
            lat = lat_new
            break
        lat = lat_new
    sl = math.sin(lat)
    rn = A / math.sqrt(1.0 - E2 * sl * sl)
    cl = math.cos(lat)
    h = p / cl - rn if abs(cl) > 1e-8 else abs(z) - B
    return lat, lon, h


def mat_en(lat: float, lon: float) -> Array:
    """Rotation taking local ENU vectors to ECEF (columns: east, north, up)."""
    sl, cl = math.sin(lat), math.cos(lat)
    so, co = math.sin(lon), math.cos(lon)
    return np.array(
        [
            [-so, -sl * co, cl * co],
            [co, -sl * so, cl * so],
            [0.0, cl, sl],
        ]
    )


class FastFrame:
    """The F frame: ENU tangent frame at a fixed ECEF origin (DESIGN §2)."""

    def __init__(self, origin_ecef: Array | tuple[float, float, float] = FAST_ORIGIN_ECEF) -> None:
        self.origin_ecef: Array = np.asarray(origin_ecef, dtype=float).reshape(3).copy()
        self.lat0, self.lon0, self.h0 = ecef_to_geodetic(self.origin_ecef)
        self.mat_eF: Array = mat_en(self.lat0, self.lon0)
        self.mat_Fe: Array = self.mat_eF.T.copy()
        self._o = tuple(float(v) for v in self.origin_ecef)
        self._m = tuple(tuple(float(v) for v in row) for row in self.mat_Fe)

    def ecef_to_F(self, r: Array) -> Array:
        """ECEF point (3,) or points (N, 3) to F."""
        r = np.asarray(r, dtype=float)
        return (r - self.origin_ecef) @ self.mat_eF

    def F_to_ecef(self, pos_F: Array) -> Array:
        """F point (3,) or points (N, 3) to ECEF."""
        pos_F = np.asarray(pos_F, dtype=float)
        return pos_F @ self.mat_Fe + self.origin_ecef

    def geodetic_to_F(self, lat: float, lon: float, h: float) -> Array:
        return self.ecef_to_F(geodetic_to_ecef(lat, lon, h))

    def geodetic_to_F_t(self, lat: float, lon: float, h: float) -> tuple[float, float, float]:
        """Tuple version of ``geodetic_to_F`` in scalar code (for per-sample outputs)."""
        x, y, z = geodetic_to_ecef_t(lat, lon, h)
        o, m = self._o, self._m
        dx, dy, dz = x - o[0], y - o[1], z - o[2]
        return (
            m[0][0] * dx + m[0][1] * dy + m[0][2] * dz,
            m[1][0] * dx + m[1][1] * dy + m[1][2] * dz,
            m[2][0] * dx + m[2][1] * dy + m[2][2] * dz,
        )

    def F_to_geodetic(
        self, pos_F: Array | tuple[float, float, float]
    ) -> tuple[float, float, float]:
        return ecef_to_geodetic(self.F_to_ecef(np.asarray(pos_F, dtype=float)))

    def mat_Fn(self, lat: float, lon: float) -> Array:
        """Rotation taking the local ENU frame at (lat, lon) to F."""
        return self.mat_Fe @ mat_en(lat, lon)
