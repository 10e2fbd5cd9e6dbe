"""The cabin navigator's estimates: scalar and numpy paths agree; the sigma floors."""

from __future__ import annotations

import math

import numpy as np
from numpy.testing import assert_allclose

from fusion.cabin_estimate import CabinPoseBuilder, CabinState, correlated_floors, rotate
from fusion.earth import FastFrame
from fusion.rotation import mat_from_quat, mat_from_ypr, quat_from_mat, skew
from fusion.types import Mode

SIG = (0.004, 0.004, 0.006)


def test_floors_average_over_the_antennas_and_skip_unspanned_angles() -> None:
    square = {"a": (1.0, 1.0, 0.0), "b": (-1.0, 1.0, 0.0), "c": (-1.0, -1.0, 0.0)}
    square["d"] = (1.0, -1.0, 0.0)
    fp, fa = correlated_floors(square, ["a", "b", "c", "d", "unknown"], SIG)
    assert_allclose(fp, np.array(SIG) / 2.0)
    assert_allclose(fa, [SIG[0] / math.sqrt(8.0), SIG[2] / 2.0, SIG[2] / 2.0])
    # two antennas on the x axis: no pitch (about x) from them
    fp, fa = correlated_floors(square, ["a", "b"], SIG)
    assert_allclose(fp, np.array(SIG) / math.sqrt(2.0))
    assert fa[1] == 0.0 and fa[0] > 0.0 and fa[2] > 0.0
    fp, fa = correlated_floors(square, [], SIG)
    assert not fp.any() and not fa.any()


def test_rotate_is_the_quaternion_rotation() -> None:
    q = quat_from_mat(mat_from_ypr(0.7, -0.3, 0.2))
    v = (0.3, -1.2, 2.0)
    assert_allclose(rotate(tuple(q.tolist()), v), mat_from_quat(q) @ np.array(v), atol=1e-14)  # type: ignore[arg-type]


def test_scalar_estimate_and_numpy_pose_agree() -> None:
    frame = FastFrame()
    mat_ic = mat_from_ypr(math.pi / 2, 0.0, math.pi).T
    origin_i = (0.4, -0.2, 1.1)
    builder = CabinPoseBuilder(frame, mat_ic, origin_i, "cabin")
    lat, lon, h = frame.lat0 + 2e-6, frame.lon0 - 1e-6, frame.h0 - 160.0
    vel_n = np.array([0.02, -0.01, 0.003])
    q_ni = quat_from_mat(mat_from_ypr(1.0, 0.05, -0.08))
    omega = (0.01, -0.02, 0.03)
    q_Fn = tuple(quat_from_mat(frame.mat_Fn(lat, lon)).tolist())
    sig = (0.001, 0.002, 0.003)
    snap: CabinState = (
        5.0,
        Mode.GNSS_INS,
        lat,
        lon,
        h,
        *vel_n.tolist(),
        tuple(q_ni.tolist()),
        omega,
        q_Fn,
        sig,
        sig,
        ("a",),
        4.5,
    )  # type: ignore[assignment]
    est = builder.estimate(snap)
    zero = (np.zeros(3), np.zeros(3))
    pose = builder.pose(5.0, lat, lon, h, vel_n, q_ni, np.zeros((15, 15)), zero)
    assert est.sigma_pos_m == sig and est.sources == ("a",) and est.aiding_age_s == 0.5
    assert_allclose(est.pos_F, pose.pos_F, atol=1e-9)
    assert_allclose(est.quat_FB, pose.quat_FB, atol=1e-12)
    assert_allclose(est.ypr_deg, pose.ypr_deg, atol=1e-9)
    # the cabin point moves with the rotation: V + mat_Fi (omega x arm)
    mat_Fi = frame.mat_Fn(lat, lon) @ mat_from_quat(q_ni)
    arm = mat_Fi @ (skew(np.array(omega)) @ np.array(origin_i))
    assert_allclose(np.array(est.vel_F) - pose.vel_F, arm, atol=1e-12)
    assert pose.sigma_pos_m == (0.0, 0.0, 0.0)
    fp = np.array([0.001, 0.002, 0.003])
    floored = builder.pose(5.0, lat, lon, h, vel_n, q_ni, np.zeros((15, 15)), (fp, np.zeros(3)))
    assert_allclose(floored.sigma_pos_m, fp)
