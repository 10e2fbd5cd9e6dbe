"""adapters.stats.WindowCount: the count over a window, kept as entries come, expire and
are pushed out by ``maxlen``."""

from __future__ import annotations

from adapters.stats import WindowCount


def test_count_follows_the_window_and_the_bound() -> None:
    w = WindowCount(2.0, maxlen=3)
    assert w.n == 0 and len(w) == 0
    w.add(10.0, 2)
    w.add(11.0, 5)
    w.expire(12.0)  # 10.0 is at the window's edge: kept
    assert (w.n, len(w)) == (7, 2)
    w.expire(12.5)
    assert (w.n, len(w)) == (5, 1)
    for t in (13.0, 13.1, 13.2):
        w.add(t, 1)
    assert (w.n, len(w)) == (3, 3)  # the oldest pushed out by maxlen, its count with it
    w.clear()
    assert (w.n, len(w)) == (0, 0)
