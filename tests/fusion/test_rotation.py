"""Attitude algebra round trips, including near +-90 deg pitch; the tuple kernels against
scipy's ``Rotation`` and numpy's products."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from fusion import rotation as rot


def _random_ypr(rng: np.random.Generator) -> tuple[float, float, float]:
    return (
        rng.uniform(-math.pi, math.pi),
        rng.uniform(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3),
        rng.uniform(-math.pi, math.pi),
    )


def test_ypr_definition() -> None:
    # yaw positive counter-clockwise seen from above: body y (forward) turns towards -x (west)
    m = rot.mat_from_ypr(math.radians(90), 0.0, 0.0)
    assert_allclose(m @ [0, 1, 0], [-1, 0, 0], atol=1e-15)
    # pitch up raises the forward axis
    m = rot.mat_from_ypr(0.0, math.radians(10), 0.0)
    assert m[2, 1] > 0
    # roll positive: right wing (x) goes down
    m = rot.mat_from_ypr(0.0, 0.0, math.radians(10))
    assert (m @ [1, 0, 0])[2] < 0


def test_ypr_round_trip() -> None:
    rng = np.random.default_rng(2)
    for _ in range(500):
        ypr = _random_ypr(rng)
        m = rot.mat_from_ypr(*ypr)
        assert_allclose(m @ m.T, np.eye(3), atol=1e-14)
        assert_allclose(rot.ypr_from_mat(m), ypr, atol=1e-9)


@pytest.mark.parametrize("pitch_deg", [90.0, -90.0, 89.9999, -89.9999, 89.99999999])
def test_ypr_near_gimbal_lock_reproduces_matrix(pitch_deg: float) -> None:
    m = rot.mat_from_ypr(0.7, math.radians(pitch_deg), -0.3)
    ypr = rot.ypr_from_mat(m)
    assert_allclose(rot.mat_from_ypr(*ypr), m, atol=1e-7)
    assert abs(ypr[1] - math.radians(pitch_deg)) < 1e-6


def test_quat_mat_rotvec_round_trips() -> None:
    rng = np.random.default_rng(3)
    for _ in range(500):
        m = rot.mat_from_ypr(*_random_ypr(rng))
        q = rot.quat_from_mat(m)
        assert abs(np.linalg.norm(q) - 1) < 1e-14 and q[0] >= 0
        assert_allclose(rot.mat_from_quat(q), m, atol=1e-14)
        assert_allclose(np.array(rot.mat_from_quat_t(tuple(q))), m, atol=1e-14)
        rv = rot.rotvec_from_mat(m)
        assert_allclose(rot.mat_from_rotvec(rv), m, atol=1e-12)
        assert_allclose(rot.ypr_from_quat(q), rot.ypr_from_mat(m), atol=1e-9)
    # quaternion product composes like matrices
    q1 = rot.quat_from_ypr(0.1, 0.2, 0.3)
    q2 = rot.quat_from_ypr(-0.5, 0.1, 1.0)
    assert_allclose(
        rot.mat_from_quat(rot.quat_mult(q1, q2)),
        rot.mat_from_quat(q1) @ rot.mat_from_quat(q2),
        atol=1e-14,
    )
    # tiny rotation vectors keep full precision
    rv = np.array([1e-9, -2e-9, 3e-9])
    assert_allclose(rot.rotvec_from_quat(rot.quat_from_rotvec(rv)), rv, rtol=1e-9)
    assert_allclose(rot.skew([1, 2, 3]) @ [4, 5, 6], np.cross([1, 2, 3], [4, 5, 6]))


def test_orthonormalize() -> None:
    m = rot.mat_from_ypr(0.3, 0.2, 0.1) + 1e-6
    r = rot.orthonormalize(m)
    assert_allclose(r @ r.T, np.eye(3), atol=1e-14)
    assert_allclose(r, m, atol=1e-5)


def _xyzw(q: tuple[float, ...] | np.ndarray) -> list[float]:
    """(w, x, y, z) in scipy's order."""
    return [q[1], q[2], q[3], q[0]]


def _t(a: np.ndarray) -> tuple[float, ...]:
    return tuple(float(x) for x in a)


# Shepperd's four branches: trace > 0, and each diagonal element the largest
_BRANCHES = [
    rot.mat_from_ypr(0.3, -0.2, 0.1),
    Rotation.from_rotvec((math.pi - 1e-3, 0.0, 0.0)).as_matrix(),
    Rotation.from_rotvec((0.0, math.pi - 1e-3, 0.0)).as_matrix(),
    Rotation.from_rotvec((0.0, 0.0, math.pi - 1e-3)).as_matrix(),
    Rotation.from_rotvec((0.5, -2.5, 1.5)).as_matrix(),
]


def test_tuple_kernels_against_scipy() -> None:
    rng = np.random.default_rng(11)
    mats = [*_BRANCHES, *Rotation.random(300, random_state=12).as_matrix()]
    for m in mats:
        ref = Rotation.from_matrix(m)
        q = rot.quat_from_mat_t(rot.rows(m))
        want = ref.as_quat()
        want = want if want[3] >= 0.0 else -want  # w >= 0
        assert q[0] >= 0.0
        assert_allclose(_xyzw(q), want, atol=1e-14)
        d = np.subtract(rot.ypr_from_mat_t(rot.rows(m)), ref.as_euler("ZXY"))
        assert_allclose((d + math.pi) % (2 * math.pi) - math.pi, 0.0, atol=1e-12)  # +-pi alike
        unit = _t(np.roll(ref.as_quat(), 1))
        assert_allclose(np.array(rot.mat_from_quat_t(unit)), m, atol=1e-14)  # type: ignore[arg-type]
        scaled = _t(np.array(unit) * rng.uniform(0.5, 2.0))
        n2 = sum(x * x for x in scaled)
        assert_allclose(np.array(rot.mat_from_quat_scaled_t(scaled, 2.0 / n2)), m, atol=1e-14)  # type: ignore[arg-type]
        assert_allclose(np.array(rot.quat_unit_t(scaled)), unit, atol=1e-15)  # type: ignore[arg-type]
    for _ in range(200):
        a, b = Rotation.random(2, random_state=rng.integers(1 << 30))
        pq = rot.quat_mult_t(_t(np.roll(a.as_quat(), 1)), _t(np.roll(b.as_quat(), 1)))  # type: ignore[arg-type]
        assert_allclose(Rotation.from_quat(_xyzw(pq)).as_matrix(), (a * b).as_matrix(), atol=1e-14)
        phi = rng.normal(scale=1e-4, size=3)
        got = rot.quat_rotate_small_t(_t(phi), _t(np.roll(b.as_quat(), 1)))  # type: ignore[arg-type]
        assert abs(sum(x * x for x in got) - 1.0) < 1e-15
        # (1, phi/2) is the rotation by phi to second order
        want_m = (Rotation.from_rotvec(phi) * b).as_matrix()
        assert_allclose(Rotation.from_quat(_xyzw(got)).as_matrix(), want_m, atol=1e-11)
        A, B = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
        v = rng.normal(size=3)
        assert_allclose(np.array(rot.mat_mul_t(rot.rows(A), rot.rows(B))), A @ B, atol=1e-14)
        assert_allclose(rot.mat_vec_t(rot.rows(A), _t(v)), A @ v, atol=1e-14)  # type: ignore[arg-type]


def test_numpy_functions_are_the_tuple_kernels() -> None:
    """``mat_from_quat``, ``quat_from_mat`` and ``ypr_from_mat`` hand their arithmetic to
    the kernels unchanged (the published numbers depend on it)."""
    for m in _BRANCHES:
        q = rot.quat_from_mat(m)
        assert tuple(q) == rot.quat_from_mat_t(rot.rows(m))
        assert rot.ypr_from_mat(m) == rot.ypr_from_mat_t(rot.rows(m))
        n2 = sum(float(c) * float(c) for c in q)  # as mat_from_quat sums (q @ q may not)
        assert rot.mat_from_quat(q).tolist() == [
            list(r)
            for r in rot.mat_from_quat_scaled_t(_t(q), 2.0 / n2)  # type: ignore[arg-type]
        ]
