"""The truth obeys its physics: focal surface, feed axis, tilt split, kinematics, smoothness."""

from __future__ import annotations

import math

import numpy as np

from adapters.actuators import ActuatorDecoder
from api_schema.config import ActuatorSensor
from fusion.stewart import StewartParams, forward_kinematics
from simulator import attitude as att
from simulator.feed_support import FeedSupportTruth
from simulator.streams import Window, actuator_chunk


def _times(truth: FeedSupportTruth, step: float = 0.5) -> np.ndarray:
    return np.arange(truth.t_begin, truth.t_end, step)


def test_planned_feed_on_focal_surface_with_axis_to_the_reflector(truth: FeedSupportTruth) -> None:
    t = _times(truth)
    st = truth.stewart_plan.state(t)
    s_hat = truth.planned_pointing(t)
    np.testing.assert_allclose(np.linalg.norm(st.pos, axis=1), truth.r_f, atol=1e-6)
    np.testing.assert_allclose(st.pos / truth.r_f, -s_hat, atol=1e-8)
    # s frame z axis along s_hat: the feed axis -z_s points from the feed to the vertex
    np.testing.assert_allclose(st.mat[:, :, 2], s_hat, atol=1e-8)
    # the true platform stays within its few-mm control error of the focal surface
    pos, _ = truth.stewart.pose(t)
    assert np.max(np.abs(np.linalg.norm(pos, axis=1) - truth.r_f)) < 0.010


def test_tilt_split_cabin_at_most_15_deg_and_ab_gives_the_rest(truth: FeedSupportTruth) -> None:
    t = _times(truth)
    mat_c = truth.cabin_plan.state(t).mat
    incl = np.degrees(np.arccos(mat_c[:, 2, 2]))
    assert incl.max() <= 15.0 + 1e-9
    s_hat = truth.planned_pointing(t)
    ab = truth.ab_angles(mat_c, s_hat)
    base_z = (mat_c @ truth.ab_matrix(ab))[:, :, 2]
    np.testing.assert_allclose(base_z, s_hat, atol=1e-9)
    _, za = truth.source_az_za(t)
    share = float(truth.scn.data["plan"]["cabin_tilt_share"])
    m = t > truth.scn.t_start + 180
    np.testing.assert_allclose(incl[m], share * np.degrees(za[m]), atol=0.01)


def test_speeds_within_the_cable_robot_limits(truth: FeedSupportTruth) -> None:
    t = _times(truth, 0.1)
    v = np.linalg.norm(truth.cabin_plan.state(t).vel, axis=1)
    assert v.max() <= 0.4
    assert v.max() > 0.2  # the source change really moves the cabin
    track = t > truth.scn.t_start + 180
    assert 0.005 < v[track].max() <= 0.022


def test_cabin_error_within_the_30_mm_control_accuracy(truth: FeedSupportTruth) -> None:
    t = _times(truth)
    pos, _ = truth.cabin.pose(t)
    plan = truth.cabin_plan.state(t).pos
    err = np.linalg.norm(pos - plan, axis=1)
    assert np.sqrt(np.mean(err**2)) > 0.003 and err.max() < 0.045


def test_cabin_modes_in_their_band() -> None:
    from simulator.scenario import Scenario

    modes = Scenario.load("paper").data["cabin"]["modes"]
    assert modes and all(0.12 <= m["freq_hz"] <= 0.2 for m in modes)
    assert all(0.004 <= m["damping"] <= 0.02 for m in modes)


def test_modes_show_in_the_spectrum(truth: FeedSupportTruth) -> None:
    t = np.arange(truth.t_begin, truth.t_end, 0.25)
    mode_part = sum(p.eval(t) @ shape for p, shape in truth.cabin.perturbations[1:])
    x = mode_part[:, 0] - mode_part[:, 0].mean()
    f = np.fft.rfftfreq(t.size, 0.25)
    psd = np.abs(np.fft.rfft(x)) ** 2
    assert 0.12 <= f[np.argmax(psd)] <= 0.2


def test_trajectory_derivatives_are_consistent(truth: FeedSupportTruth) -> None:
    """Velocity and acceleration (and the body rate) match finite differences: C2 motion."""
    t = truth.scn.t_start + np.array([50.0, 150.0, 400.0])
    tp, tm = t + 1e-3, t - 1e-3
    h = ((tp - tm) / 2.0)[:, None]  # the spacing that POSIX-sized floats really have
    for traj in (truth.cabin, truth.stewart):
        s0, sp, sm = traj.state(t), traj.state(tp), traj.state(tm)
        np.testing.assert_allclose((sp.pos - sm.pos) / (2 * h), s0.vel, rtol=1e-4, atol=1e-7)
        np.testing.assert_allclose((sp.vel - sm.vel) / (2 * h), s0.acc, rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose((sp.ypr_d - sm.ypr_d) / (2 * h), s0.ypr_dd, rtol=1e-4, atol=1e-8)
        w = att.body_rate(s0.ypr, s0.ypr_d)
        wd = att.body_rate_dot(s0.ypr, s0.ypr_d, s0.ypr_dd)
        dmat = np.swapaxes(s0.mat, -1, -2) @ (sp.mat - sm.mat) / (2 * h[:, :, None])
        np.testing.assert_allclose(dmat[:, [2, 0, 1], [1, 2, 0]], w, rtol=1e-4, atol=1e-9)
        w_p = att.body_rate(sp.ypr, sp.ypr_d)
        w_m = att.body_rate(sm.ypr, sm.ypr_d)
        np.testing.assert_allclose((w_p - w_m) / (2 * h), wd, rtol=1e-4, atol=1e-9)


def test_encoder_values_reproduce_the_stewart_pose(truth: FeedSupportTruth) -> None:
    """Error-free encoders + true cabin pose -> forward kinematics -> the true Stewart pose."""
    s = ActuatorSensor(name="actuators", transport="udp://127.0.0.1:9")
    ta = truth.scn.t_start + 100.0
    chunk = actuator_chunk(
        Window(truth, 0, ta, ta + 0.2, errors=False), s, truth.scn.data["actuators"]
    )
    dec = ActuatorDecoder()
    samples = [x for t, d in zip(chunk.t, chunk.data, strict=True) for x in dec.feed(d, t)]
    assert len(samples) == 10
    g = truth.cfg.geometry
    params = StewartParams(
        base_joints=tuple(tuple(b) for b in g.stewart.base_joints_m),
        platform_joints=tuple(tuple(p) for p in g.stewart.platform_joints_m),
        home_s_in_base=g.stewart.home_s_in_base_m,
    )
    for smp in samples:
        t = np.array([smp.t])
        fk = forward_kinematics(params, np.asarray(smp.legs_m))
        assert fk.ok, fk.reason
        c_pos, c_ypr = truth.cabin.pose(t)
        mat_c = att.mat_from_ypr(c_ypr)[0]
        mat_ab = truth.ab_matrix(np.asarray([smp.ab_rad]))[0]
        base_pos = c_pos[0] + mat_c @ (truth.pivot_c + mat_ab @ truth.base_offset)
        mat_s = mat_c @ mat_ab @ fk.mat_base_s
        pos_s = base_pos + mat_c @ mat_ab @ fk.pos_base_s
        s_pos, s_ypr = truth.stewart.pose(t)
        np.testing.assert_allclose(pos_s, s_pos[0], atol=1e-6)
        dang = att.mat_to_rotvec(mat_s.T @ att.mat_from_ypr(s_ypr)[0])
        assert np.linalg.norm(dang) < 1e-7
        legs = np.asarray(smp.legs_m)
        assert np.all((legs > g.stewart.leg_min_m) & (legs < g.stewart.leg_max_m))
    assert math.isfinite(samples[0].ab_rad[0])
