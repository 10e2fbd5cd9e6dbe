"""The Stewart navigator's modes and sources."""

from __future__ import annotations

from fusion.stewart_modes import aligned, fresh, next_mode, sources
from fusion.types import Mode, SourceCounters
from tests.fusion.stewart_truth import reference_config

CFG = reference_config()
GOOD = (0.001, 0.001, 0.001)
BAD = (1.0, 1.0, 1.0)


def _mode(
    mode: Mode = Mode.TS_INS,
    t: float = 100.0,
    sigp: tuple[float, float, float] | None = GOOD,
    siga: tuple[float, float, float] | None = GOOD,
    t_ts_used: float | None = None,
    t_chain_used: float | None = None,
    t_aid: float | None = None,
) -> Mode:
    return next_mode(CFG, mode, t, 0.0, sigp, siga, t_ts_used, t_chain_used, t_aid)


def test_fresh_is_strictly_within_the_timeout() -> None:
    assert fresh(9.5, 10.0, 1.0) and not fresh(9.0, 10.0, 1.0) and not fresh(None, 10.0, 1.0)


def test_alignment_ends_after_fine_align_s_or_once_converged_and_aided() -> None:
    assert aligned(CFG, CFG.fine_align_s, None, None, False)
    dt = CFG.min_align_s
    assert aligned(CFG, dt, GOOD, GOOD, True)
    assert not aligned(CFG, dt, GOOD, GOOD, False)
    assert not aligned(CFG, dt, BAD, GOOD, True)
    assert not aligned(CFG, 0.5 * dt, GOOD, GOOD, True)
    t = 0.5 * CFG.fine_align_s
    assert _mode(Mode.ALIGNING, t, sigp=BAD, t_ts_used=t) == Mode.ALIGNING
    assert _mode(Mode.ALIGNING, t, t_ts_used=t) == Mode.TS_INS


def test_total_stations_then_chain_then_coasting_then_invalid() -> None:
    t = 100.0
    assert _mode(t_ts_used=t - 0.1, t_chain_used=t - 0.1) == Mode.TS_INS
    assert _mode(t_ts_used=t - CFG.ts_timeout_s, t_chain_used=t - 0.1) == Mode.KINEMATIC
    assert _mode(t_aid=t - 1.0) == Mode.INS_ONLY
    assert _mode(t_aid=t - CFG.ins_only_limit_s) == Mode.INVALID
    assert _mode(t_aid=t - 1.0, siga=BAD) == Mode.INVALID
    assert _mode(t_aid=t - 1.0, sigp=None) == Mode.INVALID
    assert _mode() == Mode.INVALID


def test_sources_are_the_fresh_stations_then_the_chain() -> None:
    c = {"a": SourceCounters(last_t=9.9), "b": SourceCounters(last_t=0.0), "c": SourceCounters()}
    assert sources(CFG, c, c, 10.0, 9.9) == ("a", "chain")
    assert sources(CFG, c, c, 10.0, None) == ("a",)
    assert sources(CFG, c, c, None, 9.9) == ()


def test_ts_ins_with_a_sigma_past_its_requirement_is_invalid() -> None:
    """ts_ins promises the Stewart's 3 mm / 0.1 deg: a sigma past half of it (two sigma)
    is no ts_ins pose; the chain's kinematic mode keeps the general limits."""
    t = 100.0
    wide = (0.0, 0.0, 1.1 * CFG.ts_ins_max_sigma_position_m)
    assert wide[2] < CFG.max_sigma_position_m
    assert _mode(t_ts_used=t - 0.1, sigp=wide) == Mode.INVALID
    tilt = (0.0, 1.1 * CFG.ts_ins_max_sigma_attitude_deg, 0.0)
    assert _mode(t_ts_used=t - 0.1, siga=tilt) == Mode.INVALID
    assert _mode(t_chain_used=t - 0.1, sigp=wide) == Mode.KINEMATIC
