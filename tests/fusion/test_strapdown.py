"""Strapdown: exact reproduction of a truth trajectory, coning error order, Schuler drift."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fusion import earth
from fusion.rotation import mat_from_quat, quat_from_mat, quat_from_ypr, rotvec_from_mat
from fusion.strapdown import Strapdown

from .fusion_truth import Motion, generate


def _coning_drift(h: float, a: float, om: float, duration: float, correct: bool) -> float:
    """z drift rate (rad/s) of the strapdown attitude on classical coning."""
    n = round(duration / h)
    t = h * np.arange(-1, n + 1)
    sa, ca = math.sin(a), math.cos(a)
    d = np.stack(
        [
            sa * (np.cos(om * t[1:]) - np.cos(om * t[:-1])),
            sa * (np.sin(om * t[1:]) - np.sin(om * t[:-1])),
            np.full(n + 1, -(1 - ca) * om * h),
        ],
        1,
    )
    q0 = (math.cos(a / 2), math.sin(a / 2), 0.0, 0.0)
    sd = Strapdown(0.0, 0.3, 0.0, 0.0, (0.0, 0.0, 0.0), q0, earth_rate=0.0)
    sd.dth_prev = tuple(d[0]) if correct else None  # type: ignore[assignment]
    for k in range(1, n + 1):
        if not correct:
            sd.dth_prev = None
        sd.step(tuple(d[k]), (0.0, 0.0, 0.0), h)  # type: ignore[arg-type]
    T = n * h
    c, s = math.cos(a / 2), math.sin(a / 2)
    q_true = (c, s * math.cos(om * T), s * math.sin(om * T), 0.0)
    err = rotvec_from_mat(mat_from_quat(q_true).T @ mat_from_quat(sd.q))
    return float(err[2]) / T


def test_coning_error_falls_as_theory_says() -> None:
    a, om = math.radians(1.0), 2 * math.pi * 5.0
    for h in (0.01, 0.005, 0.0025):
        x = om * h
        corrected = abs(_coning_drift(h, a, om, 2.0, True))
        plain = abs(_coning_drift(h, a, om, 2.0, False))
        # theory: corrected a^2 om (om h)^4 / 60, uncorrected a^2 om (om h)^2 / 12
        assert corrected == pytest.approx(a * a * om * x**4 / 60, rel=0.08)
        assert plain == pytest.approx(a * a * om * x**2 / 12, rel=0.08)


def test_error_free_increments_reproduce_truth() -> None:
    m = Motion(v0=(0.02, -0.01, 0.005))
    tr = generate(m, 60.0, 200.0, lever_c=np.array([0.5, 0.3, 0.2]))
    ff = tr.frame
    p0, C0 = tr.imu_pose(np.array([0.0]))
    lat, lon, h = ff.F_to_geodetic(p0[0])
    pa, _ = tr.imu_pose(np.array([-1e-4]))
    pb, _ = tr.imu_pose(np.array([1e-4]))
    vn = ff.mat_Fn(lat, lon).T @ ((pb[0] - pa[0]) / 2e-4)
    q0 = quat_from_mat(ff.mat_Fn(lat, lon).T @ C0[0])
    sd = Strapdown(0.0, lat, lon, h, tuple(vn), tuple(q0))  # type: ignore[arg-type]
    for k in range(len(tr.t)):
        sd.step(tuple(tr.dtheta[k]), tuple(tr.dvel[k]), 0.005)  # type: ignore[arg-type]
    pT, CT = tr.imu_pose(np.array([tr.t[-1]]))
    pos = ff.geodetic_to_F(sd.lat, sd.lon, sd.h)
    assert_allclose(pos[:2], pT[0][:2], atol=1e-4)
    assert abs(pos[2] - pT[0][2]) < 2e-3  # the free vertical channel
    att = rotvec_from_mat(ff.mat_Fn(sd.lat, sd.lon) @ mat_from_quat(sd.q) @ CT[0].T)
    assert np.max(np.abs(att)) < 1e-9


def _stationary(bias_gyro: np.ndarray, bias_acc: np.ndarray, T: float, dt: float = 0.05):
    lat, lon, h = math.radians(25.65), math.radians(106.86), 1138.0
    q = quat_from_ypr(0.0, 0.0, 0.0)
    C = mat_from_quat(q)
    w_i = C.T @ earth.earth_rate_n(lat)
    f_i = C.T @ np.array([0.0, 0.0, earth.gravity(lat, h)])
    dth = tuple((w_i + bias_gyro) * dt)
    dv = tuple((f_i + bias_acc) * dt)
    sd = Strapdown(0.0, lat, lon, h, (0.0, 0.0, 0.0), tuple(q))  # type: ignore[arg-type]
    rm, rn = earth.radii(lat)
    out = []
    for _ in range(round(T / dt)):
        sd.step(dth, dv, dt)  # type: ignore[arg-type]
        sd.h, sd.vu = h, 0.0  # altitude held (the vertical channel is unstable on its own)
        out.append(((sd.lon - lon) * (rn + h) * math.cos(lat), (sd.lat - lat) * (rm + h)))
    return np.array(out)


SCHULER = 2 * math.pi * math.sqrt(earth.A / 9.79)


def test_schuler_oscillation_of_an_accelerometer_bias() -> None:
    nab = 100e-6 * 9.80665
    e = _stationary(np.zeros(3), np.array([nab, 0.0, 0.0]), SCHULER)
    ws2 = 9.79 / earth.A
    peak = 2 * nab / ws2
    # east error follows nab/ws^2 (1 - cos ws t): peak at half a period, back near 0 after one
    half = len(e) // 2
    assert e[half, 0] == pytest.approx(peak, rel=0.03)
    assert abs(e[-1, 0]) < 0.05 * peak
    assert np.max(np.abs(e[:, 0])) < 1.05 * peak


def test_stationary_table1_errors_stay_within_what_they_allow() -> None:
    rng = np.random.default_rng(7)
    eps = 0.01 * math.pi / 180 / 3600
    gb = rng.choice([-1.0, 1.0], 3) * eps
    ab = rng.choice([-1.0, 1.0], 3) * 100e-6 * 9.80665
    e = _stationary(gb, ab, SCHULER)
    ws2 = 9.79 / earth.A
    # accelerometer part <= 2 nab / ws^2, gyro part <= R eps T (+ 2 R eps / ws)
    bound = 2 * 100e-6 * 9.80665 / ws2 + earth.A * eps * (SCHULER + 2 / math.sqrt(ws2))
    drift = np.hypot(e[:, 0], e[:, 1])
    assert np.max(drift) < bound
    assert np.max(drift) > 0.2 * bound  # and it does drift: the errors are really applied


def test_advance_is_step_biased_at_the_sample_time() -> None:
    """``advance`` (the filter's step) moves the state as ``step_biased`` does, sets the time
    and returns the state as a history entry."""
    q = tuple(float(c) for c in quat_from_ypr(0.3, 0.01, -0.02))
    a = Strapdown(10.0, 0.7, 0.2, 30.0, (1.0, -0.5, 0.01), q)  # type: ignore[arg-type]
    b = Strapdown(10.0, 0.7, 0.2, 30.0, (1.0, -0.5, 0.01), q)  # type: ignore[arg-type]
    rng = np.random.default_rng(5)
    for k in range(50):
        dth = tuple(float(x) for x in rng.normal(size=3) * 1e-3)
        dv = tuple(float(x) for x in rng.normal(size=3) * 1e-2 + (0.0, 0.0, 0.049))
        bg, ba = (1e-6, -2e-6, 3e-7), (1e-4, 2e-4, -3e-4)
        t = 10.0 + 0.005 * (k + 1)
        got = a.advance(t, dth, dv, bg, ba, 0.005)  # type: ignore[arg-type]
        want = b.step_biased(dth, dv, bg, ba, 0.005)  # type: ignore[arg-type]
        assert got[:2] == want
        assert got[2] == (t, b.lat, b.lon, b.h, b.ve, b.vn, b.vu, *b.q)
        assert a.q == b.q
        assert (a.lat, a.lon, a.h, a.ve, a.vn, a.vu) == (b.lat, b.lon, b.h, b.ve, b.vn, b.vu)
        assert a.t == t
