"""The compiled kernels give what their Python source gives (numba's ``py_func``), and the
navigators' calls hit one compiled signature each (no recompilation mid-run)."""

from __future__ import annotations

import ast
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fusion import (
    error_model,
    ins_filter,
    jit,
    kalman,
    measurements,
    stewart_imu,
    stewart_output,
    strapdown,
)
from fusion.error_model import N_STATES
from fusion.rotation import mat_from_quat, quat_from_ypr
from fusion.warmup import warm_up
from tests.simulator.conftest import SHORT

RNG = np.random.default_rng(7)
REPO = Path(__file__).resolve().parents[2]


def _spd(n: int, scale: float) -> np.ndarray:
    a = RNG.normal(size=(n, n)) * scale
    return a @ a.T + np.eye(n) * scale * scale


def _both(fn, *args):  # type: ignore[no-untyped-def]
    return fn(*args), fn.py_func(*args)


def _close(a: object, b: object, rtol: float = 1e-12, atol: float = 0.0) -> None:
    if isinstance(a, tuple):
        assert isinstance(b, tuple) and len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _close(x, y, rtol, atol)
    else:
        assert_allclose(np.asarray(a), np.asarray(b), rtol=rtol, atol=atol)


def test_warm_up_compiles_every_kernel() -> None:
    t0 = time.perf_counter()
    took = warm_up()
    assert 0.0 < took <= time.perf_counter() - t0  # it reports the time it took
    if jit.COMPILED:
        for k in (
            strapdown.step_kernel,
            error_model.system_matrix_kernel,
            error_model.discretize_series,
            error_model.propagate_covariance,
            kalman.predict,
            kalman.innovation,
            kalman.joseph,
            measurements.antenna_rows,
            ins_filter.block_nis,
            stewart_imu.body_attitude_sigmas_deg,
            stewart_output.body_pose,
            ins_filter.position_sigmas,
            measurements.velocity_rows,
        ):
            assert k.signatures, k  # type: ignore[attr-defined]


# every kernel of fusion, and those warm_up does not run (plain Python: kernels called from
# kernels run too, so a kernel missing from warm_up, or reached by no warmed one, shows)
_REACH = """
import importlib, pkgutil, sys
import fusion
from fusion.warmup import warm_up
kernels = {}
for m in pkgutil.iter_modules(fusion.__path__):
    mod = importlib.import_module(f"fusion.{m.name}")
    for name, v in vars(mod).items():
        if getattr(v, "py_func", None) is v and v.__module__ == mod.__name__:
            kernels[v.__code__] = f"{mod.__name__}.{name}"
called = set()
sys.setprofile(lambda frame, event, arg: called.add(frame.f_code) if event == "call" else None)
warm_up()
sys.setprofile(None)
print(len(kernels), sorted(n for c, n in kernels.items() if c not in called))
"""


def test_warm_up_runs_every_kernel_of_fusion() -> None:
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run(
        [sys.executable, "-c", _REACH], env=env, cwd=REPO, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    count, missing = out.stdout.split(" ", 1)
    assert int(count) >= 20 and missing.strip() == "[]", out.stdout


def test_jit_imports_no_kernel_module() -> None:
    """The kernels import ``fusion.jit``; it imports none of them (warm-up is above them)."""
    tree = ast.parse((REPO / "fusion" / "jit.py").read_text())
    imported = {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)} | {
        a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
    }
    assert not {m for m in imported if m.startswith("fusion")}, imported


NAV = (0.45, 1.86, 1050.0, 0.2, -0.1, 0.01)
EARTH = (6.36e6, 6.38e6, 9.79, 0.48, 0.44, 0.9, 7.29e-5)


def test_strapdown_kernel_matches_its_source() -> None:
    q = tuple(float(v) for v in quat_from_ypr(0.3, -0.1, 0.05))
    for _ in range(20):
        dth = tuple(float(v) for v in RNG.normal(scale=1e-3, size=3))
        dv = tuple(float(v) for v in RNG.normal(scale=0.05, size=3))
        prev = tuple(float(v) for v in RNG.normal(scale=1e-3, size=3))
        bias = tuple(float(v) for v in RNG.normal(scale=1e-5, size=3))
        args = (NAV, q, prev, prev, dth, dv, bias, bias, 0.005, EARTH)
        got, ref = _both(strapdown.step_kernel, *args)
        _close(got, ref, rtol=1e-13)


def test_biased_step_is_the_step_of_the_corrected_increments() -> None:
    q = tuple(float(v) for v in quat_from_ypr(0.3, -0.1, 0.05))
    dth, dv = (1e-4, -2e-4, 3e-5), (0.01, -0.02, 0.049)
    bg, ba, dt = (1e-6, 2e-6, -3e-6), (1e-4, -2e-4, 5e-5), 0.005
    prev, z = (1e-4, 1e-4, 0.0), (0.0, 0.0, 0.0)
    got = strapdown.step_kernel(NAV, q, prev, prev, dth, dv, bg, ba, dt, EARTH)
    a = tuple(x - b * dt for x, b in zip(dth, bg, strict=True))
    v = tuple(x - b * dt for x, b in zip(dv, ba, strict=True))
    ref = strapdown.step_kernel(NAV, q, prev, prev, a, v, z, z, dt, EARTH)
    assert got == ref and got[3] == a and got[4] == v


def test_small_rotation_branch_of_the_strapdown_kernel() -> None:
    """Below 1e-5 rad the quaternion of the rotation vector uses its series."""
    z = (0.0, 0.0, 0.0)
    nav = (*NAV[:3], 0.0, 0.0, 0.0)
    got = strapdown.step_kernel(
        nav, (1.0, 0.0, 0.0, 0.0), z, z, (1e-7, 0.0, 0.0), z, z, z, 0.005, (*EARTH[:6], 0.0)
    )
    qw, qx, _, _ = got[1]
    assert qx == pytest.approx(0.5e-7, rel=1e-9) and qw == pytest.approx(1.0, abs=1e-14)


def test_error_model_kernels_match_their_source() -> None:
    C = mat_from_quat(quat_from_ypr(1.2, 0.1, -0.2))
    args = (0.449, 6.36e6 + 1000.0, 6.38e6 + 1000.0, 9.79, 0.3, -0.2, 0.05, 0.1, 0.2, 9.79, C)
    got, ref = _both(error_model.system_matrix_kernel, *args, -1 / 3600, -1 / 1800)
    _close(got, ref)
    assert got[9, 9] == -1 / 3600 and got[14, 14] == -1 / 1800
    Qc = np.diag(RNG.uniform(1e-12, 1e-8, N_STATES))
    _close(*_both(error_model.discretize_series, got, Qc, 0.05), rtol=1e-12, atol=1e-30)
    P = _spd(N_STATES, 1e-3)
    P2, F2, Phi2 = error_model.propagate_covariance(
        P, *args[:4], args[4:7], args[7:10], C, (-1 / 3600, -1 / 1800), Qc, 0.05
    )
    Phi, Qd = error_model.discretize_series(got, Qc, 0.05)
    _close((F2, Phi2, P2), (got, Phi, kalman.predict(P, Phi, Qd)), rtol=1e-12, atol=1e-30)
    full = _spd(N_STATES, 1e-5)  # the non-diagonal branch
    _close(*_both(error_model.discretize_series, got, full, 0.05), rtol=1e-10, atol=1e-22)


def test_kalman_kernels_match_their_source_and_a_cholesky_update() -> None:
    P = _spd(N_STATES, 1e-2)
    Phi = np.eye(N_STATES) + RNG.normal(scale=1e-3, size=(N_STATES, N_STATES))
    _close(*_both(kalman.predict, P, Phi, _spd(N_STATES, 1e-4)), rtol=1e-10)
    H = RNG.normal(size=(5, N_STATES))
    R = _spd(5, 0.1)
    z = RNG.normal(size=5)
    F = RNG.normal(scale=1e-3, size=(N_STATES, N_STATES))
    for lag in (0.0, 0.1):
        got = kalman.innovation(P, H, R, z, F, lag)
        _close(got[:3], kalman.innovation.py_func(P, H, R, z, F, lag)[:3], rtol=1e-12)  # type: ignore[attr-defined]
        Hb = H - (H @ F) * lag
        _close(got[:3], (Hb, P @ Hb.T, Hb @ P @ Hb.T + R), rtol=1e-10)
        assert got[3] is True
    assert kalman.innovation(P, H, R, z * math.nan, F, 0.0)[3] is False
    _, PHt, S, _ = kalman.innovation(P, H, R, z, F, 0.0)
    dx, Pn, nis = kalman.joseph(P, PHt, S, H, R, z)
    dx_r, Pn_r, nis_r = kalman.joseph.py_func(P, PHt, S, H, R, z)  # type: ignore[attr-defined]
    _close((dx, Pn), (dx_r, Pn_r), rtol=1e-9, atol=1e-18)
    assert nis == pytest.approx(nis_r, rel=1e-10)
    # an independent reference: the same update through a Cholesky factor of S
    Lc = np.linalg.cholesky(0.5 * (S + S.T))
    K = np.linalg.solve(Lc.T, np.linalg.solve(Lc, PHt.T)).T
    IKH = np.eye(N_STATES) - K @ H
    Pn_ref = IKH @ P @ IKH.T + K @ R @ K.T
    _close((dx, Pn), (K @ z, 0.5 * (Pn_ref + Pn_ref.T)), rtol=1e-7, atol=1e-15)
    w = np.linalg.solve(Lc, z)
    assert nis == pytest.approx(float(w @ w), rel=1e-9)


def test_antenna_rows_match_their_source() -> None:
    geo = np.array([[0.4495, 1.8635, 1040.0 + i] for i in range(6)])
    lev = RNG.normal(scale=3.0, size=(6, 3))
    C = mat_from_quat(quat_from_ypr(0.7, 0.02, -0.01))
    from fusion import earth

    men = earth.mat_en(0.4495, 1.8635)
    r_imu = np.array(earth.geodetic_to_ecef_t(0.4495, 1.8635, 1041.0))
    mat_pos = np.diag([6.38e6 * math.cos(0.4495), 6.36e6, 1.0])
    sig = RNG.uniform(0.005, 0.01, size=(6, 3))
    for extra in (0, 2):
        args = (geo, lev, sig, C, men, r_imu, mat_pos, extra, 0.02)
        got = _both(measurements.antenna_rows, *args)
        _close(*got, rtol=1e-9)
        z, H, R = got[0]
        assert z.shape == (18 + extra,) and not H[18:].any() and not z[18:].any()
        assert_allclose(np.diag(R), [*(sig**2).ravel(), *([0.02**2] * extra)])


def test_velocity_rows_are_the_lever_arm_velocity() -> None:
    C = mat_from_quat(quat_from_ypr(0.7, 0.05, -0.02))
    w_Ii = np.array([1e-3, -2e-3, 5e-4])
    lever = np.array([3.0, -2.0, 1.5])
    vel = np.array([0.02, -0.01, 0.003])
    lat = 0.4495
    z, H = measurements.velocity_rows(C, w_Ii, lat, lever, vel, 0.01, 0.02)
    w_Ie_n = np.array([0.0, math.cos(lat), math.sin(lat)]) * 7.292115e-5
    arm = C @ np.cross(w_Ii - C.T @ w_Ie_n, lever)
    _close(z, (vel + arm)[:2] - [0.01, 0.02], rtol=1e-12)
    assert H[0, 3] == H[1, 4] == 1.0
    _close(H[:2, 0:3], np.array([[0, -arm[2], arm[1]], [arm[2], 0, -arm[0]]]), rtol=1e-12)
    _close((z, H), measurements.velocity_rows.py_func(C, w_Ii, lat, lever, vel, 0.01, 0.02))  # type: ignore[attr-defined]


def _kernels() -> list[object]:
    import importlib
    import pkgutil

    import fusion

    found: list[object] = []
    for m in pkgutil.iter_modules(fusion.__path__):
        for v in vars(importlib.import_module(f"fusion.{m.name}")).values():
            if hasattr(v, "py_func") and hasattr(v, "signatures") and v not in found:
                found.append(v)
    return found


@pytest.mark.skipif(not jit.COMPILED, reason="numba absent or disabled: nothing compiles")
def test_warm_up_covers_every_signature_a_replay_uses(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """After ``warm_up`` the navigators compile nothing more: a replay of a short paper
    capture (alignment, source change, tracking; both bodies) adds no signature."""
    from service.replay import replay_capture
    from simulator.emit import simulate

    scn = tmp_path / "short.toml"
    scn.write_text(SHORT)  # the simulator tests' 70 s cut of the paper scenario
    simulate(str(scn), tmp_path / "sim", seed=2)
    warm_up()
    kernels = _kernels()
    assert len(kernels) >= 10
    before = {id(k): len(k.signatures) for k in kernels}  # type: ignore[attr-defined]
    res = replay_capture(tmp_path / "sim" / "capture.jsonl", tmp_path / "out")
    assert res.estimates.get("cabin", 0) > 1000 and res.estimates.get("stewart", 0) > 1000
    grew = [k.__name__ for k in kernels if len(k.signatures) != before[id(k)]]  # type: ignore[attr-defined]
    assert grew == []


def test_cabin_point_matches_its_source() -> None:
    from fusion import cabin_estimate

    q1 = tuple(float(v) for v in quat_from_ypr(0.2, 0.01, -0.02))
    q2 = tuple(float(v) for v in quat_from_ypr(-2.0, 0.1, 0.05))
    q3 = tuple(float(v) for v in quat_from_ypr(3.0, -0.2, 0.3))  # w < 0 branch of q_Fc
    args = (q1, q2, q3, (0.1, -0.2, 1.5), (10.0, -20.0, -150.0), (1e-3, 2e-3, -1e-3))
    got, ref = _both(cabin_estimate.cabin_point, *args, (0.02, 0.01, -0.003))
    _close(got, ref, rtol=1e-13, atol=1e-15)
    assert got[2][0] >= 0.0
