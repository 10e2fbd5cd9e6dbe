"""The nominal-state history (``fusion.history``): states at past times with the corrections
applied since, as the delayed measurements need them."""

from __future__ import annotations

import math
import random

from fusion.history import CorrEntry, Entry, NominalHistory

LAT, LON, H = math.radians(25.65), math.radians(106.86), 1000.0


def _entry(t: float) -> Entry:
    return (t, LAT + 1e-8 * t, LON - 2e-8 * t, H + 0.01 * t, 0.1, -0.2, 0.01, 1.0, 0.0, 0.0, 0.0)


def _history(corrs_every: int, seed: int) -> tuple[NominalHistory, list[CorrEntry]]:
    rng = random.Random(seed)
    hist = NominalHistory(horizon_s=0.7)
    corrs: list[CorrEntry] = []
    for k in range(400):  # 2 s at 200 Hz
        t = 0.005 * k
        hist.push(_entry(t))
        if k % corrs_every == 0:
            c: CorrEntry = (t, *(rng.gauss(0.0, 1e-6) for _ in range(9)))  # type: ignore[assignment]
            hist.push_correction(c)
            corrs.append(c)
    return hist, [c for c in corrs if c[0] >= 2.0 - 0.005 - 0.7]


def test_a_state_in_the_past_carries_exactly_the_corrections_after_it() -> None:
    """The corrections after t are found by their times (bisect) and summed in their order:
    to the last bit what a scan of them all that skips the earlier ones gives (the history
    taken as unsorted), at times on and between the samples and on a correction's own."""
    hist, _ = _history(3, seed=1)
    scan, _ = _history(3, seed=1)
    scan._sorted = False  # every correction looked at
    for t0 in (1.3, 1.5, 1.6175, 1.80, 1.9925, 1.995):
        assert hist.lookup(t0) == scan.lookup(t0), t0
    # (1.8 is a correction's own time: that one is not after it) one more after it counts
    e = hist.lookup(1.8)
    hist.push_correction((1.995, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0))
    f = hist.lookup(1.8)
    assert e is not None and f is not None and abs(f[4] - (e[4] - 0.01)) < 1e-12
    assert f[2] != e[2]  # the velocity correction at 1.995 moved the position at 1.8 too
    # none after the newest: the state as it was kept
    assert hist.lookup(1.995) == _entry(1.995) == scan.lookup(1.995)


def test_corrections_out_of_time_order_are_all_still_found() -> None:
    """(The filter's time never goes back; if a correction came older than the last one, the
    history scans them all rather than miss it.)"""
    hist, _ = _history(7, seed=2)
    before = hist.lookup(1.9)
    hist.push_correction((1.95, 1e-5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    late = hist.lookup(1.9)
    hist.push_correction((1.92, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))  # older: unsorted
    assert hist.lookup(1.9) == late != before
    hist.push_correction((1.91, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0))  # after 1.9
    got = hist.lookup(1.9)
    assert got is not None and late is not None and abs(got[4] - (late[4] - 0.1)) < 1e-12


def test_the_horizon_keeps_what_a_delayed_measurement_can_ask_for() -> None:
    hist, _ = _history(5, seed=3)
    assert hist.oldest is not None and 1.995 - 0.7 - 0.005 <= hist.oldest <= 1.995 - 0.7
    assert hist.lookup(1.0) is None and hist.lookup(2.5) is None
    hist.clear()
    assert hist.oldest is None and hist.lookup(1.9) is None
