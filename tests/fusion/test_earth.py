"""Earth model and frames: round trips and known values."""

from __future__ import annotations

import math

import numpy as np
from numpy.testing import assert_allclose

from fusion import earth


def test_fast_origin_geodetic_matches_design() -> None:
    lat, lon, h = earth.ecef_to_geodetic(earth.FAST_ORIGIN_ECEF)
    assert abs(math.degrees(lat) - 25.6529389) < 1e-6
    assert abs(math.degrees(lon) - 106.8565944) < 1e-6
    assert abs(h - 1138.70) < 0.01


def test_geodetic_ecef_round_trip() -> None:
    rng = np.random.default_rng(1)
    for _ in range(200):
        lat = rng.uniform(-math.pi / 2 + 1e-6, math.pi / 2 - 1e-6)
        lon = rng.uniform(-math.pi, math.pi)
        h = rng.uniform(-500.0, 20000.0)
        r = earth.geodetic_to_ecef(lat, lon, h)
        lat2, lon2, h2 = earth.ecef_to_geodetic(r)
        assert abs(lat2 - lat) < 1e-12
        assert abs(math.remainder(lon2 - lon, 2 * math.pi)) < 1e-12
        assert abs(h2 - h) < 1e-6
        assert_allclose(earth.geodetic_to_ecef_t(lat, lon, h), r, rtol=0, atol=1e-9)


def test_fast_frame_round_trip_and_axes() -> None:
    ff = earth.FastFrame()
    assert_allclose(ff.ecef_to_F(ff.origin_ecef), 0.0, atol=1e-9)
    p = np.array([120.0, -80.0, 140.0])
    assert_allclose(ff.ecef_to_F(ff.F_to_ecef(p)), p, atol=1e-9)
    lat, lon, h = ff.F_to_geodetic(p)
    assert_allclose(ff.geodetic_to_F(lat, lon, h), p, atol=1e-7)
    assert_allclose(ff.geodetic_to_F_t(lat, lon, h), p, atol=1e-7)
    # 1 m up at the origin is +z of F; a northward step is +y
    lat0, lon0, h0 = ff.lat0, ff.lon0, ff.h0
    assert_allclose(ff.geodetic_to_F(lat0, lon0, h0 + 1.0), [0, 0, 1.0], atol=1e-9)
    rm, _ = earth.radii(lat0)
    assert_allclose(ff.geodetic_to_F(lat0 + 1.0 / (rm + h0), lon0, h0), [0, 1.0, 0], atol=1e-6)
    # at the origin n == F; 100 m away they differ by about 0.001 deg (DESIGN §2)
    assert_allclose(ff.mat_Fn(lat0, lon0), np.eye(3), atol=1e-12)
    lat1, lon1, _ = ff.F_to_geodetic(np.array([100.0, 0.0, 0.0]))
    m = ff.mat_Fn(lat1, lon1)
    ang = math.degrees(math.acos((np.trace(m) - 1) / 2))
    assert 0.0007 < ang < 0.0012


def test_gravity_and_radii() -> None:
    assert abs(earth.gravity(0.0, 0.0) - 9.7803253359) < 1e-9
    assert abs(earth.gravity(math.pi / 2, 0.0) - 9.8321849378) < 1e-8
    # free-air gradient about 3.086e-6 s^-2
    lat = math.radians(25.65)
    grad = (earth.gravity(lat, 1000.0) - earth.gravity(lat, 0.0)) / 1000.0
    assert abs(grad + 3.086e-6) < 0.01e-6
    rm, rn = earth.radii(0.0)
    assert abs(rn - earth.A) < 1e-6
    assert abs(rm - earth.A * (1 - earth.E2)) < 1e-6
    w = earth.earth_rate_n(lat)
    assert_allclose(np.linalg.norm(w), earth.OMEGA_IE)
    t = earth.transport_rate_n(lat, 0.0, (10.0, 0.0, 0.0))
    assert t[0] == 0.0 and t[1] > 0 and t[2] > 0
