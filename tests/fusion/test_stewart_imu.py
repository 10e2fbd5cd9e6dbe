"""The Stewart platform's IMU: a filter started on a body pose gives that pose back."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose

from fusion.earth import FastFrame
from fusion.ins_filter import InsFilter, InsFilterConfig
from fusion.rotation import mat_from_ypr
from fusion.stewart_imu import PlatformImu, floor_position
from tests.fusion.stewart_truth import reference_config

CFG = reference_config(imu_rotation_ypr_deg=(90.0, 0.0, 180.0), imu_lever_s=(0.2, -0.1, 0.3))
POS = np.array([2.0, -1.0, -160.0])
MAT = mat_from_ypr(0.4, 0.03, -0.02)
VEL = np.array([0.01, -0.02, 0.005])


def _started() -> tuple[PlatformImu, InsFilter]:
    imu = PlatformImu(CFG, FastFrame(CFG.origin_ecef))
    fcfg = InsFilterConfig(spec=CFG.imu_spec, history_s=1.0)
    return imu, imu.start_filter(fcfg, 10.0, POS, MAT, VEL, 0.5, 0.01, 0.02)


def test_the_mounting_puts_the_prisms_and_the_origin_in_the_sensor_frame() -> None:
    imu, _ = _started()
    lever = np.asarray(CFG.imu_lever_s)
    assert_allclose(imu.mat_si @ imu.origin_i + lever, 0.0, atol=1e-15)
    for k, p in CFG.prisms_s.items():
        assert_allclose(imu.mat_si @ imu.prism_i[k] + lever, p, atol=1e-15)


def test_the_started_filter_gives_the_body_pose_back() -> None:
    imu, f = _started()
    mat_Fn = imu.frame.mat_Fn(f.sd.lat, f.sd.lon)
    pos, mat_Fs, vel = imu.nominal_body(f, mat_Fn)
    assert_allclose(pos, POS, atol=1e-6)
    assert_allclose(mat_Fs, MAT, atol=1e-9)
    assert_allclose(vel, VEL, atol=1e-12)
    assert_allclose(imu.origin_at(f, 10.0, None), POS, atol=1e-6)
    assert imu.origin_at(f, 0.0, mat_Fn) is None  # older than the history
    sp, sa = imu.sigmas(f, None)
    assert_allclose(sp, 0.01, rtol=1e-9)
    assert_allclose(sa, 0.5, rtol=1e-9)
    sp2, _ = imu.sigmas(f, np.array([1e-4, 0.0, 3e-4]))
    assert_allclose(np.square(sp2), np.square(sp) + np.array([1e-4, 0.0, 3e-4]), rtol=1e-9)


def test_floor_position_only_raises_variances() -> None:
    _, f = _started()
    P = f.P
    floor_position(f, np.array([1e-6, 1e-6, 1e-6]))  # below 1 cm^2: nothing to raise
    assert f.P is P
    floor_position(f, np.array([4e-4, 1e-4, 9e-4]), var_vel=1.0, var_att=1e-4)
    assert_allclose(f.sigma_pos_m(), [0.02, 0.01, 0.03], rtol=1e-9)
    assert_allclose(np.diag(f.P)[3:6], 1.0)
    assert_allclose(np.diag(f.P)[0:3], 1e-4)
    assert_allclose(np.diag(f.P)[9:], np.diag(P)[9:])
