"""Stewart kinematics: FK convergence, IK o FK identity, guards, chain covariance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion.stewart import (
    ABRotatorParams,
    StewartParams,
    ab_from_mat,
    ab_transform,
    chain_pose,
    forward_kinematics,
    inverse_kinematics,
    legs_for_pose,
    rot_x,
    rot_y,
)

SP = StewartParams()
AB = ABRotatorParams()


def _rot(phi: np.ndarray) -> np.ndarray:
    a = float(np.linalg.norm(phi))
    k = np.array([[0, -phi[2], phi[1]], [phi[2], 0, -phi[0]], [-phi[1], phi[0], 0]])
    if a == 0.0:
        return np.eye(3)
    return np.eye(3) + math.sin(a) / a * k + (1 - math.cos(a)) / a**2 * k @ k


def _workspace(rng: np.random.Generator, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    home = np.array(SP.home_s_in_base)
    poses = []
    while len(poses) < n:
        pos = home + rng.uniform(-0.25, 0.25, 3)
        mat = _rot(rng.uniform(-1, 1, 3) * math.radians(12.0))
        legs = inverse_kinematics(SP, pos, mat)
        if np.all(legs > SP.leg_min_m) and np.all(legs < SP.leg_max_m):
            poses.append((pos, mat))
    return poses


def test_fk_converges_within_five_iterations_from_warm_start() -> None:
    rng = np.random.default_rng(1)
    worst_it, worst_res = 0, 0.0
    for pos, mat in _workspace(rng, 300):
        legs = inverse_kinematics(SP, pos, mat)
        # warm start: the pose one actuator sample (20 ms) earlier at 0.4 m/s and 5 deg/s
        warm_pos = pos + rng.normal(size=3) / math.sqrt(3) * 0.008
        warm_mat = _rot(rng.normal(size=3) / math.sqrt(3) * math.radians(0.1)) @ mat
        fk = forward_kinematics(SP, legs, warm_pos, warm_mat, tol_m=1e-10)
        assert fk.ok, fk.reason
        worst_it = max(worst_it, fk.iterations)
        worst_res = max(worst_res, fk.residual_m)
        np.testing.assert_allclose(fk.pos_base_s, pos, atol=1e-9)
        np.testing.assert_allclose(fk.mat_base_s, mat, atol=1e-9)
    assert worst_it <= 5
    assert worst_res < 1e-9


def test_fk_from_home_and_ik_fk_identity() -> None:
    rng = np.random.default_rng(2)
    for pos, mat in _workspace(rng, 100):
        legs = inverse_kinematics(SP, pos, mat)
        fk = forward_kinematics(SP, legs)
        assert fk.ok, fk.reason
        np.testing.assert_allclose(
            inverse_kinematics(SP, fk.pos_base_s, fk.mat_base_s), legs, atol=1e-10
        )
        np.testing.assert_allclose(fk.pos_base_s, pos, atol=1e-9)


def test_fk_refuses_bad_legs_and_wrong_assembly_mode() -> None:
    legs = inverse_kinematics(SP, np.array(SP.home_s_in_base), np.eye(3))
    assert not forward_kinematics(SP, legs + 1.0).ok  # out of stroke
    assert not forward_kinematics(SP, np.array([2.6, 2.6, np.nan, 2.6, 2.6, 2.6])).ok
    # the mirror pose above the base has the same legs: a warm start there must not win
    mirror = -np.array(SP.home_s_in_base)
    fk = forward_kinematics(SP, legs, mirror, np.eye(3))
    assert fk.ok and fk.pos_base_s[2] < 0.0


def test_ab_rotator_inverse() -> None:
    for a, b in [(0.1, -0.2), (-0.5, 0.3), (0.0, 0.0)]:
        _, mat = ab_transform(AB, a, b)
        np.testing.assert_allclose(mat, rot_x(a) @ rot_y(b))
        assert ab_from_mat(mat) == pytest.approx((a, b), abs=1e-12)


def test_chain_legs_for_pose_round_trip_and_covariance_by_monte_carlo() -> None:
    rng = np.random.default_rng(3)
    pos_c = np.array([10.0, -20.0, 160.0])
    mat_c = _rot(np.array([0.05, -0.1, 0.8]))
    ab = (math.radians(8.0), math.radians(-5.0))
    pos_c_base, mat_c_base = ab_transform(AB, *ab)
    pos_s_true = pos_c + mat_c @ (pos_c_base + mat_c_base @ (np.array(SP.home_s_in_base) + 0.05))
    mat_s_true = mat_c @ mat_c_base @ _rot(np.array([0.02, 0.03, -0.05]))
    legs = legs_for_pose(AB, SP, pos_c, mat_c, ab, pos_s_true, mat_s_true)
    cov_cab = np.diag([1e-4, 1e-4, 2e-4, 1e-7, 1e-7, 4e-7])
    sig_ab, sig_leg = math.radians(2.0 / 3600), 1e-3
    cp = chain_pose(AB, SP, pos_c, mat_c, ab, legs, cov_cab, sig_ab, sig_leg)
    assert cp is not None
    np.testing.assert_allclose(cp.pos_F, pos_s_true, atol=1e-9)
    np.testing.assert_allclose(cp.mat_Fs, mat_s_true, atol=1e-9)
    errs = []
    lc = np.linalg.cholesky(cov_cab)
    for _ in range(3000):
        e = lc @ rng.normal(size=6)
        pc = pos_c - e[0:3]  # estimate = true - error
        mc = _rot(-e[3:6]) @ mat_c
        abn = (ab[0] + sig_ab * rng.normal(), ab[1] + sig_ab * rng.normal())
        cpn = chain_pose(AB, SP, pc, mc, abn, legs + sig_leg * rng.normal(size=6), warm=cp.fk)
        assert cpn is not None
        dphi = cpn.mat_Fs @ mat_s_true.T  # est = exp(-phi) true
        phi = (
            -np.array([dphi[2, 1] - dphi[1, 2], dphi[0, 2] - dphi[2, 0], dphi[1, 0] - dphi[0, 1]])
            / 2
        )
        errs.append(np.concatenate([pos_s_true - cpn.pos_F, phi]))
    mc_cov = np.cov(np.array(errs).T)
    sd_pred = np.sqrt(np.diag(cp.cov))
    sd_mc = np.sqrt(np.diag(mc_cov))
    np.testing.assert_allclose(sd_mc, sd_pred, rtol=0.08)
    corr_pred = cp.cov / np.outer(sd_pred, sd_pred)
    corr_mc = mc_cov / np.outer(sd_mc, sd_mc)
    np.testing.assert_allclose(corr_mc, corr_pred, atol=0.08)


def test_near_singular_guard_refuses_and_reports_the_condition() -> None:
    legs = inverse_kinematics(SP, np.array(SP.home_s_in_base), np.eye(3))
    fk = forward_kinematics(SP, legs)
    assert fk.ok and 1.0 < fk.condition < SP.max_condition
    strict = StewartParams(max_condition=fk.condition * 0.5)
    bad = forward_kinematics(strict, legs)
    assert not bad.ok and "singular" in bad.reason
    # a flat platform in the base plane is singular for vertical motion: refused
    flat = inverse_kinematics(SP, np.array([0.0, 0.0, -1e-4]), np.eye(3))
    wide = StewartParams(leg_min_m=0.1)
    assert not forward_kinematics(wide, flat, np.array([0.0, 0.0, -1e-4]), np.eye(3)).ok
