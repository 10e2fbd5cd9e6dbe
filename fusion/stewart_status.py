"""What the Stewart navigator's ``status()`` reports beside its modes and sigmas: the
``/health`` detail strings, the problems, and the copies of its counters."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

from fusion.source_integrity import FilterConsistency, SourceIntegrity
from fusion.stewart_chain import ChainAiding
from fusion.stewart_config import StewartNavigatorConfig
from fusion.stewart_modes import reopen_problem
from fusion.stewart_ts import TsAiding
from fusion.stewart_ts_timing import StationTiming
from fusion.types import SourceCounters


def status_detail(
    ts: TsAiding,
    chain: ChainAiding,
    timing: StationTiming,
    stations_used: Sequence[str],
    reopenings: int,
    nis_src: Mapping[str, Sequence[float]],
    imu_counts: tuple[int, int, int],
) -> dict[str, str]:
    """The detail of the Stewart's status: atmosphere, weather screen, chain calibration,
    stations in use, re-openings, mean NIS per source, IMU frames lost / bridged / refused
    (``imu_counts``) and the stations' timing."""
    gaps, bridged, refused = imu_counts
    return {
        "ppm": "none" if ts.ppm is None else f"{ts.ppm:.1f}",
        "weather": ts.weather_screen.last_reason or "ok",
        "chain_calibration_mm": ",".join(f"{1e3 * v:.2f}" for v in chain.calib),
        "stations_used": ",".join(stations_used),
        "reopenings": str(reopenings),
        **{f"nis.{k}": f"{math.fsum(v) / len(v):.2f}" for k, v in nis_src.items() if v},
        "imu_gaps": str(gaps),
        "imu_bridged": str(bridged),
        "imu_refused": str(refused),
        **timing.detail(),
    }


def status_problems(
    cfg: StewartNavigatorConfig,
    integrity: tuple[SourceIntegrity, FilterConsistency],
    chain: ChainAiding,
    timing: StationTiming,
    reopen_t: Iterable[float],
    t: float | None,
    last_reset_reason: str | None,
) -> tuple[str, ...]:
    """The Stewart's ``/health`` problems at ``t``: excluded stations, the filter's sigmas
    inflated (``integrity``: the stations' and the whole filter's), a re-opening loop, a
    chain calibration past its bound, and the stations' timing findings."""
    stations, whole = integrity
    out = [*stations.problems(t), *whole.problems("stewart", "its last 200 measurements")]
    if t is not None:
        out += reopen_problem(cfg, reopen_t, t, last_reset_reason)
        out += chain.calibration_problem(t)
    if cfg.calibrate_ts_timing:
        out += timing.problems(t)
    return tuple(out)


def copy_counters(counters: Mapping[str, SourceCounters]) -> dict[str, SourceCounters]:
    """Snapshots of the counters, for a status that must not change with them."""
    return {k: _copy(v) for k, v in counters.items()}


def _copy(c: SourceCounters) -> SourceCounters:
    return SourceCounters(c.used, c.rejected_gate, c.refused_quality, c.too_old, c.last_t)
