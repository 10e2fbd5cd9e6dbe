"""The kinematic chain's calibration stays within what the plant allows; a loop of
re-openings is a fault to report."""

from __future__ import annotations

import numpy as np

from fusion.earth import FastFrame
from fusion.stewart import ChainPose
from fusion.stewart_chain import ChainAiding
from fusion.stewart_config import StewartNavigatorConfig
from fusion.stewart_modes import reopen_problem


def _pose(pos: tuple[float, float, float]) -> ChainPose:
    e = np.eye(3)
    return ChainPose(np.array(pos), e, np.eye(6) * 1e-6, np.zeros(3), e, None)  # type: ignore[arg-type]


def test_an_offset_past_the_plant_is_not_learnt_and_is_named() -> None:
    cfg = StewartNavigatorConfig()
    ch = ChainAiding(cfg, FastFrame(), np.zeros(3), np.eye(3))
    ch.calibrate(_pose((0.0, 0.0, 0.0)), 0.0, np.array([0.004, -0.002, 0.001]))
    assert np.allclose(ch.calib, [0.004, -0.002, 0.001])
    ch.calibrate(_pose((0.0, 0.0, 0.0)), 1.0, np.array([-248e3, 0.0, 0.0]))  # the field run's
    assert np.allclose(ch.calib, [0.004, -0.002, 0.001])
    assert ch.calibration_refused == 1
    (p,) = ch.calibration_problem(5.0)
    assert p.startswith("kinematic chain: filter - chain (-248000000, +0, +0) mm")
    assert ch.calibration_problem(11.0) == []  # only while it goes on


def test_reopening_in_a_loop_is_a_problem() -> None:
    cfg = StewartNavigatorConfig()
    assert reopen_problem(cfg, [10.0, 20.0], 30.0, "x") == []
    (p,) = reopen_problem(cfg, [10.0, 20.0, 29.0], 30.0, "ts rejected 12 times in a row")
    assert "re-opened 3 times in 60 s" in p and "ts rejected" in p
    assert reopen_problem(cfg, [10.0, 20.0, 29.0], 75.0, "x") == []
