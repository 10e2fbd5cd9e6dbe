"""Measurement models against references written here in numpy: the antenna rows from
``earth.geodetic_to_ecef`` and an explicit rotation, their H against a finite difference."""

from __future__ import annotations

import math

import numpy as np
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from fusion import earth
from fusion.measurements import antenna_rows

LAT, LON, H = 0.4495, 1.8635, 1041.0  # near FAST


def _enu_to_ecef(lat: float, lon: float) -> np.ndarray:
    """Columns: east, north, up in ECEF."""
    e = [-math.sin(lon), math.cos(lon), 0.0]
    n = [-math.sin(lat) * math.cos(lon), -math.sin(lat) * math.sin(lon), math.cos(lat)]
    u = [math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat)]
    return np.array([e, n, u]).T


def _residuals(lat: float, lon: float, h: float, C: np.ndarray, lev, meas_ecef) -> np.ndarray:  # type: ignore[no-untyped-def]
    """ENU residual of each antenna: predicted (IMU + C lever) minus measured, stacked."""
    M = _enu_to_ecef(lat, lon)
    r_imu = earth.geodetic_to_ecef(lat, lon, h)
    return np.concatenate(
        [M.T @ (r_imu + M @ (C @ lv) - m) for lv, m in zip(lev, meas_ecef, strict=True)]
    )


def _kernel(lat: float, lon: float, h: float, C: np.ndarray, geo, lev, sig, extra=0, es=0.0):  # type: ignore[no-untyped-def]
    rm, rn = earth.radii(lat)
    mat_pos = np.array([[0.0, (rn + h) * math.cos(lat), 0.0], [rm + h, 0.0, 0.0], [0, 0, 1.0]])
    r_imu = np.array(earth.geodetic_to_ecef_t(lat, lon, h))
    return antenna_rows(geo, lev, sig, C, earth.mat_en(lat, lon), r_imu, mat_pos, extra, es)


def test_antenna_rows_are_the_enu_residuals_and_their_jacobian() -> None:
    rng = np.random.default_rng(21)
    C = Rotation.from_euler("ZXY", [0.7, 0.02, -0.01]).as_matrix()  # C_i^n
    lev = rng.normal(scale=3.0, size=(6, 3))
    geo = np.column_stack(
        [
            LAT + rng.normal(scale=1e-6, size=6),
            LON + rng.normal(scale=1e-6, size=6),
            H + rng.normal(scale=2.0, size=6),
        ]
    )
    meas = [earth.geodetic_to_ecef(*g) for g in geo]
    sig = rng.uniform(0.005, 0.01, size=(6, 3))
    assert_allclose(earth.mat_en(LAT, LON), _enu_to_ecef(LAT, LON), atol=1e-15)
    for extra in (0, 2):
        z, Hm, R = _kernel(LAT, LON, H, C, geo, lev, sig, extra, 0.02)
        assert z.shape == (18 + extra,) and Hm.shape == (18 + extra, 15)
        assert_allclose(z[:18], _residuals(LAT, LON, H, C, lev, meas), atol=1e-7)
        assert not z[18:].any() and not Hm[18:].any()
        assert_allclose(np.diag(R), [*(sig**2).ravel(), *([0.02**2] * extra)])
        assert not (R - np.diag(np.diag(R))).any()
    z, Hm, _ = _kernel(LAT, LON, H, C, geo, lev, sig)
    for i in range(6):
        rows = Hm[3 * i : 3 * i + 3]
        v = rng.normal(size=3)
        assert_allclose(rows[:, 0:3] @ v, np.cross(C @ lev[i], v), rtol=1e-12)  # skew(arm)
        assert not rows[:, 3:6].any() and not rows[:, 9:].any()
    # H dx is the change of the residuals when the nominal state carries the error dx:
    # attitude C_nominal = R(-phi) C_true, position nominal = true + (dL, dlambda, dh)
    truth = (LAT, LON, H, C)
    meas_true = [
        earth.geodetic_to_ecef(LAT, LON, H) + _enu_to_ecef(LAT, LON) @ C @ lv for lv in lev
    ]
    assert_allclose(_residuals(*truth, lev, meas_true), 0.0, atol=1e-8)
    phi = np.array([2e-5, -1e-5, 3e-5])
    dpos = np.array([3e-8, -2e-8, 0.05])  # about 0.2 m, 0.1 m, 5 cm
    C_nom = Rotation.from_rotvec(-phi).as_matrix() @ C
    nom = (LAT + dpos[0], LON + dpos[1], H + dpos[2], C_nom)
    dz = _residuals(*nom, lev, meas_true)
    dx = np.zeros(15)
    dx[0:3], dx[6:9] = phi, dpos
    got = _kernel(*nom, geo, lev, sig)[1]
    # what H leaves out: the tilt of n over the position error times the lever (3e-8 rad x
    # 6 m) and second-order terms, below a micrometre against the 5-20 cm of dz
    assert_allclose(got @ dx, dz, atol=1e-6)


def test_antenna_positions_error_states_as_one_loop_would() -> None:
    """AntennaPositions with Gauss-Markov states: z corrected by each antenna's nominal value
    and +I in H at its states, bit for bit as antenna by antenna (and an antenna without
    states left alone)."""
    from fusion.measurements import AntennaPositions, GnssVelocity, NominalState

    rng = np.random.default_rng(11)
    names = ["a", "b", "c", "d"]
    levers = {n: rng.normal(size=3) for n in names}
    lat, lon, h = 0.8, 0.1, 50.0
    fixes = {
        n: (lat + 1e-7 * k, lon - 1e-7, h + 0.1 * k, rng.uniform(0.005, 0.02, 3))
        for k, n in enumerate(names)
    }
    gm = {n: (15 + 3 * i, rng.normal(size=3) * 1e-3) for i, n in enumerate(names) if n != "c"}
    q = np.array([0.9, 0.1, -0.2, 0.3])
    q /= np.linalg.norm(q)
    st = NominalState(
        1.0, lat, lon, h, np.array([0.1, 0.2, 0.0]), q,
        Rotation.from_quat(q[[1, 2, 3, 0]]).as_matrix(),
        np.zeros(3), np.zeros(3), np.array([0.01, -0.02, 0.03]),
    )  # fmt: skip
    vel = GnssVelocity((0.1, 0.2), rng.normal(size=3), 0.05)
    m = AntennaPositions(fixes, levers, velocity=vel, gm=gm, n_states=27).evaluate(st)
    plain = AntennaPositions(fixes, levers, velocity=vel).evaluate(st)
    assert m is not None and plain is not None
    z, H = plain.z.copy(), np.zeros((plain.H.shape[0], 27))
    H[:, :15] = plain.H
    for i, n in enumerate(names):
        if n in gm:
            j, value = gm[n]
            z[3 * i : 3 * i + 3] += value
            H[3 * i, j] = H[3 * i + 1, j + 1] = H[3 * i + 2, j + 2] = 1.0
    assert np.array_equal(m.z, z) and np.array_equal(m.H, H) and np.array_equal(m.R, plain.R)
    assert m.blocks == plain.blocks
