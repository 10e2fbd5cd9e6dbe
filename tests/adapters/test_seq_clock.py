"""The sequence clock's step detection (its smoothing is tested through the KVH decoder)."""

from __future__ import annotations

import pytest

from adapters.seq_clock import SeqClock


def test_clock_step_resets_and_counts() -> None:
    rate = 100.0
    clk = SeqClock(rate)
    for n in range(500):
        clk.date(n, 1000.0 + n / rate)
    t_late = [clk.date(n, 1000.0 + n / rate + 5.0) for n in range(500, 600)]
    assert clk.resets == 1
    assert t_late[-1] == pytest.approx(1000.0 + 599 / rate + 5.0, abs=1e-3)
    back = [clk.date(n, 1000.0 + n / rate + 2.0) for n in range(600, 700)]
    assert clk.resets == 2
    assert back[-1] == pytest.approx(1000.0 + 699 / rate + 2.0, abs=1e-3)
