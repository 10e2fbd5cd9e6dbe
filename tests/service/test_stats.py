"""Histogram: buckets, cumulative counts, quantile bound."""

from __future__ import annotations

from service.stats import Histogram


def test_histogram_counts_and_quantiles() -> None:
    h = Histogram(buckets=(0.001, 0.01, 0.1))
    assert h.quantile(0.5) is None
    for v in [0.0005] * 50 + [0.005] * 45 + [0.05] * 4 + [1.0]:
        h.observe(v)
    assert h.counts == [50, 45, 4, 1] and h.n == 100 and h.max == 1.0
    assert h.cumulative() == [("0.001", 50.0), ("0.01", 95.0), ("0.1", 99.0), ("+Inf", 100.0)]
    assert h.quantile(0.5) == 0.001 and h.quantile(0.99) == 0.1
    assert h.quantile(1.0) == float("inf")
    d = h.as_dict()
    assert d["p99_le_s"] == 0.1 and abs(d["mean_s"] - h.total / 100) < 1e-15  # type: ignore[operator]
