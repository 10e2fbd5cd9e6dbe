"""The Stewart navigator's modes and sources (DESIGN §6).

``aligning`` until the filter has converged (at most ``fine_align_s``), then ``ts_ins`` while a
total station was used within ``ts_timeout_s``, ``kinematic`` while only the chain was (within
``chain_timeout_s``), ``ins_only`` with nothing aiding for at most ``ins_only_limit_s`` and
within the sigma limits, ``invalid`` beyond those. The sources are the stations and the chain
used within those timeouts.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

from fusion.stewart_config import StewartNavigatorConfig
from fusion.types import Mode, SourceCounters, Vec3


def fresh(t_used: float | None, t: float, timeout_s: float) -> bool:
    """A source last used at ``t_used`` still counts at ``t``."""
    return t_used is not None and t - t_used < timeout_s


def aligned(
    cfg: StewartNavigatorConfig, dt: float, sigp: Vec3 | None, siga: Vec3 | None, aided: bool
) -> bool:
    """Fine alignment is over ``dt`` after the start once past ``fine_align_s``, or earlier
    once the filter has converged (``min_align_s`` at least, sigmas below the ``aligned_*``
    limits)."""
    if dt >= cfg.fine_align_s:
        return True
    return (
        aided
        and dt >= cfg.min_align_s
        and sigp is not None
        and siga is not None
        and max(sigp) < cfg.aligned_sigma_pos_m
        and max(siga) < cfg.aligned_sigma_att_deg
    )


def next_mode(
    cfg: StewartNavigatorConfig,
    mode: Mode,
    t: float,
    t_init: float,
    sigp: Vec3 | None,
    siga: Vec3 | None,
    t_ts_used: float | None,
    t_chain_used: float | None,
    t_aid: float | None,
) -> Mode:
    """The mode at ``t`` of a filter started at ``t_init`` now in ``mode``, with the given
    sigmas and the last times a total station, the chain and any aiding were used."""
    ts_ok = fresh(t_ts_used, t, cfg.ts_timeout_s)
    chain_ok = fresh(t_chain_used, t, cfg.chain_timeout_s)
    if mode == Mode.ALIGNING and not aligned(cfg, t - t_init, sigp, siga, ts_ok or chain_ok):
        return Mode.ALIGNING
    within = (
        sigp is not None
        and siga is not None
        and max(sigp) < cfg.max_sigma_position_m
        and max(siga) < cfg.max_sigma_attitude_deg
    )
    if not within:
        return Mode.INVALID  # aided or not: sigmas past the limits are no pose to steer by
    if ts_ok:
        # ts_ins is the precision mode: a sigma past what its requirement allows (3 mm,
        # 0.1 deg at two sigma) is not a ts_ins pose, whatever aids it (the dating of an
        # instrument that repeats old measurements, say): invalid, honestly
        assert sigp is not None and siga is not None
        if max(sigp) > cfg.ts_ins_max_sigma_position_m or (
            max(siga) > cfg.ts_ins_max_sigma_attitude_deg
        ):
            return Mode.INVALID
        return Mode.TS_INS
    if chain_ok:
        return Mode.KINEMATIC
    if t_aid is not None and t - t_aid < cfg.ins_only_limit_s:
        return Mode.INS_ONLY
    return Mode.INVALID


def stations_used(
    cfg: StewartNavigatorConfig,
    stations: Iterable[str],
    counters: Mapping[str, SourceCounters],
    t: float | None,
) -> list[str]:
    """The stations used within ``ts_timeout_s`` of ``t`` (the newest IMU time)."""
    if t is None:
        return []
    return [n for n in stations if fresh(counters[n].last_t, t, cfg.ts_timeout_s)]


def sources(
    cfg: StewartNavigatorConfig,
    stations: Iterable[str],
    counters: Mapping[str, SourceCounters],
    t: float | None,
    t_chain_used: float | None,
) -> tuple[str, ...]:
    """The stations, then ``chain``, used within their timeouts of ``t``."""
    src = stations_used(cfg, stations, counters, t)
    if t is not None and fresh(t_chain_used, t, cfg.chain_timeout_s):
        src += ["chain"]
    return tuple(src)


def reopen_problem(
    cfg: StewartNavigatorConfig, reopen_t: Iterable[float], t: float, reason: str | None
) -> list[str]:
    """Re-opening the filter ``reopen_problem_count`` times within ``reopen_window_s`` (a
    loop of lock-outs) as a /health problem."""
    w = cfg.reopen_window_s
    n = sum(1 for r in reopen_t if r > t - w)
    if n < cfg.reopen_problem_count:
        return []
    return [
        f"stewart: the filter re-opened {n} times in {w:.0f} s (every aiding rejected; last: "
        f"{reason}): the aiding sources disagree with each other or with the IMU"
    ]
