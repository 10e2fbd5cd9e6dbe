"""Error model: discretisation against the continuous Lyapunov equation; F against the
strapdown itself (finite differences of the nonlinear propagation)."""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg
from numpy.testing import assert_allclose

from fusion import earth
from fusion.error_model import (
    ImuErrorSpec,
    discretize_series,
    discretize_van_loan,
    noise_matrix,
    system_matrix,
)
from fusion.rotation import mat_from_quat, quat_from_rotvec_t, quat_from_ypr, quat_mult_t
from fusion.strapdown import Strapdown


def test_discretisation_matches_continuous_lyapunov() -> None:
    rng = np.random.default_rng(42)
    n = 6
    A = rng.normal(size=(n, n))
    F = A - (np.max(np.linalg.eigvals(A).real) + 0.5) * np.eye(n)  # stable
    G = rng.normal(size=(n, n))
    Qc = G @ G.T
    P_inf = scipy.linalg.solve_continuous_lyapunov(F, -Qc)
    for disc, dt, tol in ((discretize_van_loan, 0.1, 1e-9), (discretize_series, 0.002, 2e-3)):
        Phi, Qd = disc(F, Qc, dt)
        P = np.zeros((n, n))
        for _ in range(round(40.0 / dt)):
            P = Phi @ P @ Phi.T + Qd
        assert_allclose(P, P_inf, rtol=tol, atol=tol * np.max(np.abs(P_inf)))
    # and a finite horizon: P(t) from dP/dt = F P + P F^T + Qc by a fine Euler integration
    Phi, Qd = discretize_van_loan(F, Qc, 0.5)
    P = np.zeros((n, n))
    h = 1e-5
    for _ in range(round(0.5 / h)):
        P = P + h * (F @ P + P @ F.T + Qc)
    assert_allclose(Qd, P, rtol=1e-3, atol=1e-3 * np.max(np.abs(P)))


def test_series_and_van_loan_agree_on_the_sins_model() -> None:
    spec = ImuErrorSpec()
    lat = math.radians(25.65)
    C = mat_from_quat(tuple(quat_from_ypr(0.5, 0.1, -0.05)))  # type: ignore[arg-type]
    F = system_matrix(lat, 1200.0, np.array([0.3, -0.2, 0.05]), np.array([0.1, 0.2, 9.79]), C, spec)
    Qc = noise_matrix(spec)
    from fusion.error_model import initial_covariance

    P0 = initial_covariance(spec, (1e-3, 1e-3, 1e-2), 0.1, 0.1, lat, 1200.0)
    Phi1, Q1 = discretize_series(F, Qc, 0.05)
    Phi2, Q2 = discretize_van_loan(F, Qc, 0.05)
    P1 = Phi1 @ P0 @ Phi1.T + Q1
    P2 = Phi2 @ P0 @ Phi2.T + Q2
    d = np.sqrt(np.diag(P2))
    # the missing third-order terms are negligible in correlation units
    assert np.max(np.abs((P1 - P2) / np.outer(d, d))) < 1e-6
    dq = np.sqrt(np.diag(Q2))
    assert np.max(np.abs((Q1 - Q2) / np.outer(dq, dq))) < 1e-2


def _propagate(x: dict, steps: int, dt: float, w_i: tuple, f_i: tuple) -> Strapdown:
    sd = Strapdown(0.0, x["lat"], x["lon"], x["h"], x["v"], x["q"])
    gb, ab = x["gb"], x["ab"]
    for _ in range(steps):
        sd.step(
            tuple((w_i[i] - gb[i]) * dt for i in range(3)),  # type: ignore[arg-type]
            tuple((f_i[i] - ab[i]) * dt for i in range(3)),  # type: ignore[arg-type]
            dt,
        )
    return sd


def test_system_matrix_matches_the_strapdown() -> None:
    """Propagate a nominal and a perturbed state for 2 s; their difference is Phi dx."""
    spec = ImuErrorSpec(gyro_bias_tau=1e9, accel_bias_tau=1e9)
    lat, lon, h = math.radians(25.65), math.radians(106.86), 1200.0
    q = tuple(float(c) for c in quat_from_ypr(0.7, 0.05, -0.08))
    v = (3.0, -2.0, 0.4)
    w_i = (0.01, -0.02, 0.015)
    f_i = (0.3, 0.5, 9.8)
    dt, steps = 0.005, 400
    nominal = {"lat": lat, "lon": lon, "h": h, "v": v, "q": q, "gb": (0, 0, 0), "ab": (0, 0, 0)}
    dx = np.array(
        [
            2e-4,
            -1e-4,
            3e-4,
            0.01,
            -0.02,
            0.005,
            3e-7,
            -2e-7,
            0.5,
            1e-5,
            -2e-5,
            1.5e-5,
            1e-3,
            -2e-3,
            1.5e-3,
        ]
    )
    # computed = true + error: attitude C' = (I - phi x) C, v' = v + dv, p' = p + dp; the
    # computed solution integrates the raw sensor (bias not removed)
    pert = dict(nominal)
    pert["q"] = quat_mult_t(quat_from_rotvec_t(tuple(-dx[0:3])), q)  # type: ignore[arg-type]
    pert["v"] = tuple(np.array(v) + dx[3:6])
    pert["lat"], pert["lon"], pert["h"] = lat + dx[6], lon + dx[7], h + dx[8]
    pert["gb"] = tuple(-dx[9:12])
    pert["ab"] = tuple(-dx[12:15])
    a = _propagate(nominal, steps, dt, w_i, f_i)
    b = _propagate(pert, steps, dt, w_i, f_i)
    Ca, Cb = mat_from_quat(a.q), mat_from_quat(b.q)
    E = Ca @ Cb.T  # = I + phi x
    got = np.concatenate(
        [
            0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]]),
            [b.ve - a.ve, b.vn - a.vn, b.vu - a.vu],
            [b.lat - a.lat, b.lon - a.lon, b.h - a.h],
        ]
    )
    # the linear prediction along the nominal trajectory (F re-evaluated every 0.1 s)
    sd = Strapdown(0.0, lat, lon, h, v, q)  # type: ignore[arg-type]
    Phi = np.eye(15)
    for _ in range(20):
        f_acc = np.zeros(3)
        Cm = mat_from_quat(sd.q)
        vm = np.array([sd.ve, sd.vn, sd.vu])
        latm, hm = sd.lat, sd.h
        for _ in range(20):
            f_acc += sd.step(tuple(x * dt for x in w_i), tuple(x * dt for x in f_i), dt)  # type: ignore[arg-type]
        F = system_matrix(latm, hm, vm, f_acc / 0.1, Cm, spec)
        Phi = discretize_van_loan(F, np.zeros((15, 15)), 0.1)[0] @ Phi
    pred = (Phi @ dx)[0:9]
    rm, rn = earth.radii(lat)
    scale = np.array([1, 1, 1, 1, 1, 1, rm, rn * math.cos(lat), 1.0])
    err = (got - pred) * scale
    ref = np.abs(pred * scale) + np.array([1e-6] * 3 + [1e-4] * 3 + [1e-3] * 3)
    assert np.all(np.abs(err) < 0.05 * ref), (got * scale, pred * scale)


def test_augmented_propagation_is_the_full_product() -> None:
    """propagate_augmented against Phi_n P Phi_n^T + Q_n with the whole (15 + m) matrices."""
    from fusion.error_model import N_STATES, propagate_augmented

    rng = np.random.default_rng(3)
    n = N_STATES + 6
    A = rng.normal(size=(n, n))
    P = A @ A.T + n * np.eye(n)
    Phi = np.eye(N_STATES) + 0.01 * rng.normal(size=(N_STATES, N_STATES))
    B = rng.normal(size=(N_STATES, N_STATES))
    Qd = 1e-3 * (B @ B.T)
    g = np.exp(-0.05 / rng.uniform(10.0, 100.0, 6))
    q = rng.uniform(0.1, 1.0, 6) * (1.0 - g * g)
    Phi_n = np.zeros((n, n))
    Phi_n[:N_STATES, :N_STATES] = Phi
    Phi_n[N_STATES:, N_STATES:] = np.diag(g)
    Q_n = np.zeros((n, n))
    Q_n[:N_STATES, :N_STATES] = Qd
    Q_n[N_STATES:, N_STATES:] = np.diag(q)
    want = Phi_n @ P @ Phi_n.T + Q_n
    Pc = Phi @ P[:N_STATES, :N_STATES] @ Phi.T + Qd
    got = propagate_augmented(P, np.ascontiguousarray(Pc), Phi, g, q)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
