"""Attitude algebra round trips, including near +-90 deg pitch."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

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
