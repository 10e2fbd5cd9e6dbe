"""The cabin navigator's mode once aligned and its reset triggers."""

from __future__ import annotations

import math
from collections import deque

from fusion.cabin_config import CabinNavigatorConfig
from fusion.cabin_modes import aided_mode, divergence_reason
from fusion.types import Mode

CFG = CabinNavigatorConfig()
OK = (0.001, 0.001, 0.001)
V = 0.001  # m/s


def test_gnss_ins_then_ins_only_then_invalid() -> None:
    t = 100.0
    assert aided_mode(CFG, t, OK, OK, t - CFG.gnss_timeout_s, 0.0, sigma_vel_mps=V) == Mode.GNSS_INS
    assert (
        aided_mode(CFG, t, OK, OK, t - 2.0 * CFG.gnss_timeout_s, 0.0, sigma_vel_mps=V)
        == Mode.INS_ONLY
    )
    assert (
        aided_mode(CFG, t, OK, OK, t - 1.5 * CFG.ins_only_limit_s, 0.0, sigma_vel_mps=V)
        == Mode.INVALID
    )
    # never aided: coasting counts from the alignment
    assert aided_mode(CFG, t, OK, OK, None, t - 1.0, sigma_vel_mps=V) == Mode.INS_ONLY
    assert (
        aided_mode(CFG, t, OK, OK, None, t - 1.5 * CFG.ins_only_limit_s, sigma_vel_mps=V)
        == Mode.INVALID
    )
    big = (2.0 * CFG.max_sigma_position_m, 0.0, 0.0)
    assert aided_mode(CFG, t, big, OK, t, 0.0, sigma_vel_mps=V) == Mode.INVALID
    assert aided_mode(
        CFG, t, OK, (0.0, 2.0 * CFG.max_sigma_attitude_deg, 0.0), t, 0.0, sigma_vel_mps=V
    ) == (Mode.INVALID)


def test_a_sigma_past_the_requirement_at_two_sigma_is_invalid() -> None:
    """Aided a moment ago, but with a sigma the requirement does not hold at two sigma (the
    first fixes after an IMU gap): invalid, not gnss_ins; just inside it: gnss_ins."""
    t = 100.0
    assert CFG.good_max_sigma_position_m < CFG.max_sigma_position_m
    for k in range(3):
        wide = [0.001, 0.001, 0.001]
        wide[k] = 1.1 * CFG.good_max_sigma_position_m
        assert aided_mode(CFG, t, tuple(wide), OK, t, 0.0, sigma_vel_mps=V) == Mode.INVALID  # type: ignore[arg-type]
        wide[k] = 0.9 * CFG.good_max_sigma_position_m
        assert aided_mode(CFG, t, tuple(wide), OK, t, 0.0, sigma_vel_mps=V) == Mode.GNSS_INS  # type: ignore[arg-type]
    tilt = (0.0, 1.1 * CFG.good_max_sigma_attitude_deg, 0.0)
    assert aided_mode(CFG, t, OK, tilt, t, 0.0, sigma_vel_mps=V) == Mode.INVALID
    # coasting too
    assert aided_mode(CFG, t, OK, tilt, t - 2.0 * CFG.gnss_timeout_s, 0.0, sigma_vel_mps=V) == (
        Mode.INVALID
    )


def test_a_velocity_not_known_again_is_invalid() -> None:
    """Fixes a moment ago, position and attitude sigmas small, but the velocity still wide
    (just after an IMU gap): invalid until it is known within 10 mm/s."""
    t = 100.0
    v = CFG.good_max_sigma_velocity_mps
    assert aided_mode(CFG, t, OK, OK, t, 0.0, sigma_vel_mps=1.1 * v) == Mode.INVALID
    assert aided_mode(CFG, t, OK, OK, t, 0.0, sigma_vel_mps=0.9 * v) == Mode.GNSS_INS


def test_divergence_reasons() -> None:
    t = 50.0
    nis: deque[float] = deque(maxlen=4)
    assert divergence_reason(CFG, t, 1.0, None, nis) is None
    assert divergence_reason(CFG, t, math.nan, None, nis) == "non-finite state"
    assert divergence_reason(CFG, t, 1.0, t - CFG.reject_streak_s, nis) == ("all antennas rejected")
    assert divergence_reason(CFG, t, 1.0, t - 0.5 * CFG.reject_streak_s, nis) is None
    nis.extend([10.0 * CFG.divergence_nis] * 3)
    assert divergence_reason(CFG, t, 1.0, None, nis) is None  # the window is not full yet
    nis.append(10.0 * CFG.divergence_nis)
    assert divergence_reason(CFG, t, 1.0, None, nis) == "innovations inconsistent (NIS)"
    nis.extend([1.0] * 4)
    assert divergence_reason(CFG, t, 1.0, None, nis) is None
