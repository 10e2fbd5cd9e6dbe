"""service.app.RateMeter: the running count against the window's sum, as samples come and go."""

from __future__ import annotations

import random

import pytest

from service.app import RateMeter


def test_rate_is_the_windows_sum_over_its_length() -> None:
    rng = random.Random(3)
    m = RateMeter(window_s=5.0)
    assert m.rate(0.0) is None  # nothing yet
    seen: list[tuple[float, int]] = []
    t = 100.0
    for _ in range(3000):
        t += rng.expovariate(60.0)
        n = rng.randint(1, 4)
        m.record(t, n)
        seen.append((t, n))
        if rng.random() < 0.05:
            now = t + rng.uniform(0.0, 7.0)  # (host time only goes on)
            want = sum(k for ts, k in seen if ts >= now - 5.0) / 5.0
            assert m.rate(now) == pytest.approx(want, abs=1e-12)
            t = now
    assert m.total == sum(k for _, k in seen)
    assert m.rate(t + 10.0) == 0.0  # all expired: silent, not unknown
