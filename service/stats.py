"""Small in-process histograms the service keeps for /health and /metrics."""

from __future__ import annotations

from dataclasses import dataclass, field

LAG_BUCKETS_S: tuple[float, ...] = (0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.5)


@dataclass
class Histogram:
    """Counts per upper bucket bound (the last count is above every bound), sum and max."""

    buckets: tuple[float, ...] = LAG_BUCKETS_S
    counts: list[int] = field(default_factory=list)
    total: float = 0.0
    n: int = 0
    max: float = 0.0

    def __post_init__(self) -> None:
        if not self.counts:
            self.counts = [0] * (len(self.buckets) + 1)

    def observe(self, v: float) -> None:
        self.n += 1
        self.total += v
        if v > self.max:
            self.max = v
        for i, b in enumerate(self.buckets):
            if v <= b:
                self.counts[i] += 1
                return
        self.counts[-1] += 1

    def cumulative(self) -> list[tuple[str, float]]:
        out: list[tuple[str, float]] = []
        c = 0
        for b, k in zip(self.buckets, self.counts, strict=False):
            c += k
            out.append((repr(b), float(c)))
        out.append(("+Inf", float(c + self.counts[-1])))
        return out

    def quantile(self, q: float) -> float | None:
        """Upper bound of the bucket holding the q-quantile (None: no data, inf: above all)."""
        if self.n == 0:
            return None
        target = q * self.n
        c = 0
        for b, k in zip(self.buckets, self.counts, strict=False):
            c += k
            if c >= target:
                return b
        return float("inf")

    def as_dict(self) -> dict[str, object]:
        p99 = self.quantile(0.99)
        return {
            "n": self.n,
            "max_s": self.max,
            "mean_s": self.total / self.n if self.n else None,
            "p99_le_s": p99 if p99 is None or p99 != float("inf") else "inf",
        }
