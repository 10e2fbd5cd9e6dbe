"""OutputGrid: the publication grid, applied by the navigators and again by the service."""

from __future__ import annotations

import itertools
import random

from fusion.output_grid import OutputGrid


def _times(seed: int) -> list[float]:
    rng = random.Random(seed)
    t, out = 1000.0, []
    for i in range(5000):
        t += 0.005 + rng.gauss(0.0, 2e-5)
        if i in (1200, 3000):
            t += 0.37  # a gap
        if i == 4000:
            t -= 0.5  # a step back
        out.append(t)
    return out


def test_grid_keeps_the_rate_and_restarts_after_gaps() -> None:
    g = OutputGrid(50.0)
    taken = [t for t in _times(1) if g.take(t)]
    steps = [b - a for a, b in itertools.pairwise(taken)]
    regular = [d for d in steps if 0.0 < d < 0.03]
    assert len(regular) > 0.99 * (len(steps) - 3)
    assert all(0.014 < d < 0.026 for d in regular)  # the IMU sample nearest its slot
    assert abs(sum(regular) / len(regular) - 0.02) < 1e-4  # 50 Hz on average
    assert any(d < 0.0 for d in steps)  # the step back restarts the grid


def test_grid_upstream_gives_what_the_grid_downstream_would_take() -> None:
    for seed in range(5):
        ts = _times(seed)
        down = OutputGrid(50.0)
        picked = [t for t in ts if down.take(t)]
        up, again = OutputGrid(50.0), OutputGrid(50.0)
        pre = [t for t in ts if up.take(t)]
        assert [t for t in pre if again.take(t)] == pre == picked


def test_no_rate_takes_everything() -> None:
    g = OutputGrid(None)
    assert all(g.take(t) for t in (1.0, 1.001, 0.5))
