"""The integrity monitors: one inconsistent station is excluded and named, a filter
inconsistent as a whole excludes nobody and widens its own sigmas."""

from __future__ import annotations

from collections import deque

import numpy as np

from fusion.source_integrity import FilterConsistency, SourceIntegrity


def _chi2(rng: np.random.Generator, n: int, scale: float = 1.0) -> list[float]:
    return list(scale * rng.chisquare(1, n))


def test_one_biased_station_is_excluded_named_and_tried_again() -> None:
    rng = np.random.default_rng(0)
    mon = SourceIntegrity(window=100, nis_limit=3.0, ratio=3.0, hold_s=60.0, min_count=20)
    t = 0.0
    for k in range(200):
        t = 0.1 * k
        for name in ("ts1", "ts3", "ts4"):
            mon.add(name, _chi2(rng, 1)[0], t)
        mon.add("ts2", float((4.0 + rng.normal()) ** 2), t)  # a 4 sigma offset
    assert mon.excluded("ts2", t) and not mon.excluded("ts1", t)
    (p,) = mon.problems(t)
    assert p.startswith("ts2: excluded") and "median NIS" in p
    assert not mon.excluded("ts2", t + 61.0) and mon.exclusions() == {"ts2": 1}


def test_occasional_blunders_and_a_common_inconsistency_exclude_nobody() -> None:
    rng = np.random.default_rng(1)
    mon = SourceIntegrity()
    for k in range(400):
        t = 0.1 * k
        for i, name in enumerate(("ts1", "ts2", "ts3", "ts4")):
            v = _chi2(rng, 1, scale=4.0)[0]  # every station twice too confident
            if i == 0 and k % 10 == 0:
                v = 100.0  # one blunder in ten: the gate's business
            mon.add(name, v, t)
    assert mon.problems(40.0) == ()


def test_the_running_median_is_statistics_median_of_the_window() -> None:
    """The sorted copy of each window follows it through appends, drops and clears."""
    import statistics

    rng = np.random.default_rng(5)
    for window in (1, 2, 7, 100):
        mon = SourceIntegrity(window=window, min_count=1, nis_limit=1e9, hold_s=20.0)
        for k in range(400):
            v = float(rng.choice([rng.chisquare(1), 0.5, 2.0, 100.0]))  # with ties
            mon.add("s", v, float(k))
            st = mon._st["s"]
            assert st.ordered == sorted(st.nis)
            if st.nis:  # (empty while excluded)
                assert mon.median("s") == statistics.median(st.nis)
            if k == 200:
                mon.exclude("s", float(k), "test")
                assert not st.ordered and not st.nis


def test_the_whole_filter_widens_only_past_its_limit_and_on_a_full_window() -> None:
    """``FilterConsistency``: no scale before the window is full or below ``inflate_nis``;
    past it the square root of the window's mean, the sigmas times that, and a problem."""
    wf = FilterConsistency()
    w: deque[float] = deque([4.0] * 199, maxlen=200)
    assert wf.update(w) == 1.0 and wf.mean is None and wf.problems("stewart", "x") == ()
    w.append(4.0)
    assert wf.update(w) == 2.0 and wf.mean == 4.0
    assert wf.widen((1.0, 2.0, 3.0)) == (2.0, 4.0, 6.0)
    (p,) = wf.problems("stewart", "its last 200 measurements")
    assert p.startswith("stewart: innovations 4.0 times") and "2.00 times the filter's" in p
    w.extend([1.4] * 200)  # a consistent filter's window, or near it: left alone
    assert wf.update(w) == 1.0 and wf.problems("stewart", "x") == ()
    assert wf.widen((1.0, 2.0, 3.0)) == (1.0, 2.0, 3.0)
