"""A 40 s soak of ``feednav demo`` on the simulator's streams (marked slow; the hour is a bench).

Stated bounds: zero frames lost on the loopback links (every frame the simulator sent is
counted by the service, decoded or refused, and none refused); resident memory over the last
two thirds of the run grows by less than ``RSS_GROWTH_BOUND_MB`` (the steady state is flat;
bench/bench_soak.py reports the slope over an hour).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.faults.soak import run_soak

SOAK_S = 40.0
RSS_GROWTH_BOUND_MB = 8.0


@pytest.mark.slow
def test_demo_soak_loses_nothing_and_memory_stays_flat(tmp_path: Path) -> None:
    r = run_soak(SOAK_S, tmp_path)
    assert r.duration_s >= SOAK_S
    assert sum(r.sent.values()) > 0.9 * SOAK_S * (2 * 200 + 6 * 60 + 50 + 1)
    assert r.lost == {n: 0 for n in r.sent}, r.lost
    assert all(not b for b in r.bad_frames.values()), r.bad_frames
    assert r.fusion["dropped"] == {} and r.fusion["navigator_errors"] == {}
    assert r.rss_growth_mb < RSS_GROWTH_BOUND_MB, r.rss_mb
    assert r.modes["cabin"] == "gnss_ins", r.modes
