"""IMU increments integrate back to the truth when the errors are off."""

from __future__ import annotations

import numpy as np
import pytest

from simulator import attitude as att
from simulator.feed_support import FeedSupportTruth, Trajectory
from simulator.inertial import EarthF, imu_increments


def _strapdown(
    c0: np.ndarray,
    v0: np.ndarray,
    r0: np.ndarray,
    dth: np.ndarray,
    dv: np.ndarray,
    dt: float,
    ef: EarthF,
) -> tuple[np.ndarray, np.ndarray]:
    """Plain F-frame mechanization (coning and sculling terms, midpoint frame rotation)."""
    om = ef.omega_F
    rot_e = att.rotvec_to_mat(-om * dt)
    rot_e_half = att.rotvec_to_mat(-om * dt / 2)
    c, v, r = c0.copy(), v0.copy(), r0.copy()
    prev_th, prev_v = dth[0], dv[0]
    pos = np.empty((dth.shape[0], 3))
    mats = np.empty((dth.shape[0], 3, 3))
    for k in range(dth.shape[0]):
        th, dvk = dth[k], dv[k]
        coning = np.cross(prev_th, th) / 12.0
        scul = (np.cross(prev_th, dvk) + np.cross(prev_v, th)) / 12.0
        dv_i = dvk + 0.5 * np.cross(th, dvk) + scul
        c_mid = rot_e_half @ c
        r_mid = r + 0.5 * v * dt
        g = ef.gravity_F(r_mid[None])[0]
        v_new = v + c_mid @ dv_i + (g - 2.0 * np.cross(om, v)) * dt
        r = r + 0.5 * (v + v_new) * dt
        v = v_new
        c = rot_e @ c @ att.rotvec_to_mat(th + coning)
        prev_th, prev_v = th, dvk
        pos[k], mats[k] = r, c
    return pos, mats


def _check(
    truth: FeedSupportTruth,
    traj: Trajectory,
    t0: float,
    seconds: float,
    lever: np.ndarray,
    rot_deg: tuple[float, float, float],
) -> tuple[float, float]:
    ef = EarthF(truth.origin_ecef)
    rate = 200.0
    edges = t0 + np.arange(int(seconds * rate) + 1) / rate
    mat_Bi = att.mat_from_ypr(np.radians(np.array(rot_deg)))
    dth, dv = imu_increments(traj, edges, mat_Bi, lever, ef)
    st = traj.state(edges)
    mat = st.mat
    w = att.body_rate(st.ypr, st.ypr_d)
    # the IMU's own point and frame
    r_i = st.pos + np.einsum("nij,j->ni", mat, lever)
    v_i = st.vel + np.einsum("nij,nj->ni", mat, np.cross(w, lever))
    c_i = mat @ mat_Bi
    pos, mats = _strapdown(c_i[0], v_i[0], r_i[0], dth, dv, 1.0 / rate, ef)
    dpos = float(np.max(np.linalg.norm(pos - r_i[1:], axis=1)))
    dang = float(
        np.max(np.linalg.norm(att.mat_to_rotvec(np.swapaxes(mats, -1, -2) @ c_i[1:]), axis=1))
    )
    return dpos, dang


@pytest.mark.parametrize(
    ("body", "after_start_s", "lever", "rot_deg"),
    [
        # the cabin 20 s in the middle of the slew (up to 0.35 m/s), the IMU off the
        # reference point and rotated
        pytest.param("cabin", 80.0, (0.5, 0.3, 0.2), (30.0, 2.0, -1.0), id="cabin-changing-source"),
        pytest.param("stewart", 300.0, (0.3, 0.0, 0.1), (0.0, 0.0, 0.0), id="stewart-tracking"),
    ],
)
def test_increments_integrate_back(
    truth: FeedSupportTruth,
    body: str,
    after_start_s: float,
    lever: tuple[float, float, float],
    rot_deg: tuple[float, float, float],
) -> None:
    traj = truth.cabin if body == "cabin" else truth.stewart
    t0 = truth.scn.t_start + after_start_s
    dpos, dang = _check(truth, traj, t0, 20.0, np.array(lever), rot_deg)
    assert dpos < 1e-4, dpos
    assert dang < 1e-8, dang


def test_increments_see_gravity_and_earth_rate(truth: FeedSupportTruth) -> None:
    ef = EarthF(truth.origin_ecef)
    edges = truth.t_begin + 10.0 + np.arange(2001) / 200.0
    dth, dv = imu_increments(truth.cabin, edges, np.eye(3), np.zeros(3), ef)
    g = np.linalg.norm(dv.sum(axis=0)) / 10.0
    assert abs(g - 9.7876) < 0.01  # normal gravity near 25.65 deg N, 1 km up
    w = np.linalg.norm(dth.sum(axis=0)) / 10.0
    assert 0.5 * 7.29e-5 < w < 5e-4  # Earth rate plus the slow cabin motion, not zero
