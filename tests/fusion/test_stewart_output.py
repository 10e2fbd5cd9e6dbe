"""The Stewart navigator's published pose and its blend."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from fusion.earth import FastFrame
from fusion.rotation import mat_from_rotvec, mat_from_ypr, quat_from_mat, rows
from fusion.stewart_output import PoseBlend, published_pose, t3
from fusion.strapdown import Strapdown


def test_blend_holds_corrections_back_and_lets_them_decay() -> None:
    b = PoseBlend(window_s=2.0, tau_s=0.5)
    b.start(10.0)
    b.start(9.0)
    assert b.until == 12.0
    before = (np.zeros(3), np.eye(3), np.zeros(3))
    after = (np.array([0.01, 0.0, -0.02]), mat_from_rotvec((0.0, 0.0, 1e-3)), np.zeros(3))
    b.decay(1.0)  # nothing held: nothing to do
    b.add(before, after)
    assert b.active
    assert_allclose(b.pos, [0.01, 0.0, -0.02])
    assert_allclose(b.att, [0.0, 0.0, 1e-3], atol=1e-15)
    b.decay(0.5)
    assert_allclose(b.pos, np.array([0.01, 0.0, -0.02]) * math.exp(-1.0))
    b.decay(60.0)
    assert not b.active and not b.pos.any() and not b.att.any()
    b.add(before, after)
    b.zero()
    assert b.active and not b.pos.any()


@pytest.mark.parametrize("blending", [False, True])
def test_published_pose_is_the_nominal_body_less_the_blend(blending: bool) -> None:
    frame = FastFrame()
    lat, lon, h = frame.lat0 + 1e-6, frame.lon0 - 2e-6, frame.h0 - 160.0
    q_ni = tuple(quat_from_mat(mat_from_ypr(1.2, 0.1, -0.05)).tolist())
    sd = Strapdown(0.0, lat, lon, h, (0.1, -0.2, 0.05), q_ni)  # type: ignore[arg-type]
    mat_si = mat_from_ypr(math.pi / 2, 0.0, 0.0)
    origin_i = np.array([0.1, -0.3, 0.4])
    blend = PoseBlend(1.0, 0.1)
    if blending:
        blend.add(
            (np.zeros(3), np.eye(3), np.zeros(3)),
            (np.array([0.003, -0.001, 0.002]), mat_from_rotvec((1e-3, -2e-3, 5e-4)), np.zeros(3)),
        )
    mat_Fn = frame.mat_Fn(lat, lon)
    pos, vel, q, ypr = published_pose(sd, frame, rows(mat_Fn), rows(mat_si.T), t3(origin_i), blend)
    # the reference is scipy's: quaternions (x, y, z, w), 3-1-2 angles as intrinsic "ZXY"
    w, x, y, z = q_ni
    mat_Fi = mat_Fn @ Rotation.from_quat([x, y, z, w]).as_matrix()
    mat_Fs = Rotation.from_rotvec(-blend.att).as_matrix() @ mat_Fi @ mat_si.T
    want = frame.geodetic_to_F(lat, lon, h) + mat_Fi @ origin_i - blend.pos
    assert_allclose(pos, want, atol=1e-9)
    assert_allclose(vel, mat_Fn @ np.array([0.1, -0.2, 0.05]), atol=1e-12)
    assert q[0] >= 0.0
    assert_allclose(Rotation.from_quat([*q[1:], q[0]]).as_matrix(), mat_Fs, atol=1e-12)
    assert_allclose(ypr, Rotation.from_matrix(mat_Fs).as_euler("ZXY", degrees=True), atol=1e-9)
