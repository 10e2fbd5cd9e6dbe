"""Alignment: double vector and baselines on exact data, the swaying base, and the real
laser-gyro recording (issue 3's agreement test)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from adapters.psins import read_psins
from fusion import earth
from fusion.alignment import (
    FineAlignConfig,
    align,
    attitude_from_baselines,
    coarse_align_double_vector,
    coarse_align_inertial,
)
from fusion.error_model import ImuErrorSpec
from fusion.rotation import mat_from_ypr, rotvec_from_mat, ypr_from_mat

from .fusion_truth import Motion, generate

PSINS = (
    Path(__file__).resolve().parents[3] / "shared" / "data" / "psins-lasergyro" / "lasergyro.imu"
)


def test_double_vector_on_exact_static_data() -> None:
    lat = math.radians(25.65)
    C = mat_from_ypr(math.radians(123.0), math.radians(2.0), math.radians(-4.0))
    f_i = C.T @ np.array([0, 0, earth.gravity(lat, 1000.0)])
    w_i = C.T @ earth.earth_rate_n(lat)
    assert_allclose(coarse_align_double_vector(f_i, w_i, lat, 1000.0), C, atol=1e-12)


def test_attitude_from_baselines_exact() -> None:
    rng = np.random.default_rng(1)
    C = mat_from_ypr(0.4, -0.1, 0.2)
    vb = [rng.normal(size=3) for _ in range(4)]
    assert_allclose(attitude_from_baselines([C @ v for v in vb], vb), C, atol=1e-12)


def _imu_on_swaying_base(duration: float, seed: int):
    m = Motion(
        p0=(0.0, 0.0, 0.0),
        ypr0=(1.1, 0.02, -0.01),
        pos_terms=[((0.01, 0.01, 0.002), 0.15, 0.0)],
        att_terms=[((1e-4, 5e-4, 5e-4), 0.17, 0.3)],
    )
    tr = generate(m, duration, 50.0)
    spec = ImuErrorSpec()
    rng = np.random.default_rng(seed)
    dt = 0.02
    n = len(tr.t)
    bg = rng.normal(0, spec.gyro_bias_init, 3)
    dth = tr.dtheta + bg * dt + rng.normal(0, spec.gyro_arw * math.sqrt(dt), (n, 3))
    dv = tr.dvel + rng.normal(0, spec.accel_bias_init, 3) * dt
    dv = dv + rng.normal(0, spec.accel_vrw * math.sqrt(dt), (n, 3))
    return tr, dth, dv, spec


def test_fine_alignment_on_swaying_base_reaches_gyrocompass_accuracy() -> None:
    tr, dth, dv, spec = _imu_on_swaying_base(600.0, 3)
    lat, lon, h = tr.frame.F_to_geodetic(np.zeros(3))
    C0 = coarse_align_inertial(dth, dv, 0.02, lat, h)
    _, Ct = tr.imu_pose(np.array([0.0]))
    assert np.max(np.abs(rotvec_from_mat(C0 @ Ct[0].T))) < math.radians(1.0)
    res = align(tr.t, dth, dv, lat, lon, h, 0.0, 600.0, FineAlignConfig(spec=spec))
    _, Ce = tr.imu_pose(np.array([600.0]))
    err = np.array(ypr_from_mat(res.mat_ni)) - np.array(ypr_from_mat(Ce[0]))
    yaw_limit = spec.gyrocompass_yaw_sigma(lat, 600.0)
    assert abs(err[0]) < 3 * max(res.sigma_ypr[0], yaw_limit)
    assert np.all(np.abs(err[1:]) < 3 * np.array(res.sigma_ypr[1:]))
    # the stated sigma is no better than gyrocompassing allows
    assert res.sigma_ypr[0] > 0.7 * yaw_limit


@pytest.fixture(scope="module")
def lasergyro():
    if not PSINS.is_file():
        pytest.skip("shared data not present")
    return read_psins(PSINS)


def test_psins_header_and_units(lasergyro) -> None:
    r = lasergyro
    assert len(r.t) == 184718 and r.dt == 0.01 and not r.dropped
    assert (r.lat_deg, r.lon_deg, r.h_m) == (34.246048, 108.909664, 380.0)
    # a still sensor: mean specific force is gravity, mean rate is the Earth rate
    f = np.linalg.norm(r.dvel.sum(0)) / (len(r.t) * r.dt)
    w = np.linalg.norm(r.dtheta.sum(0)) / (len(r.t) * r.dt)
    assert f == pytest.approx(9.7955, abs=0.005)
    assert w == pytest.approx(earth.OMEGA_IE, rel=0.03)


def test_psins_windows_agree_at_1800s(lasergyro) -> None:
    """Issue 3: windows starting at 0, 600, 1200, 1500 s give the attitude at 1800 s."""
    r = lasergyro
    lat, lon = math.radians(r.lat_deg), math.radians(r.lon_deg)
    # the laser gyro's data sheet (feednav align's defaults)
    spec = ImuErrorSpec.from_turn_on_biases(
        gyro_arw_deg_rt_h=0.005, gyro_bias_deg_h=0.02, accel_vrw_ug_rt_hz=20.0, accel_bias_ug=100.0
    )
    res = [
        align(r.t, r.dtheta, r.dvel, lat, lon, r.h_m, s, 1800.0, FineAlignConfig(spec=spec))
        for s in (0.0, 600.0, 1200.0, 1500.0)
    ]
    ypr = np.degrees([x.ypr for x in res])
    sig = np.degrees([x.sigma_ypr for x in res])
    spread = ypr.max(0) - ypr.min(0)
    assert spread[0] < 0.05 and spread[1] < 0.01 and spread[2] < 0.01, spread
    assert np.all(np.abs(ypr - ypr.mean(0)) <= sig), (ypr, sig)
    # and it is the attitude the file states, roughly: yaw -90.6 deg
    assert abs(ypr[0, 0] + 90.6) < 0.5
