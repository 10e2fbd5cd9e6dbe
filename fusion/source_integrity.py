"""Which sources a navigator can trust: innovation consistency per source (a total station
of the Stewart, a GNSS antenna of the cabin).

Every block a source's observation gives (a station's angles, its distance; an antenna's
position) leaves a NIS per degree of freedom, accepted by the gate or not. The median over a
source's last ``window`` blocks (judged from ``min_count`` blocks on) is robust to the odd
blunder, which the gate refuses anyway, and grows as k^2 with a persistent error of k sigma
(a station coordinate, a prism, a delay, a lever arm): a consistent source's is about 0.45
(chi-square, one degree of freedom) to 0.79 (three, per degree). A source whose median is
above ``nis_limit`` and above ``ratio`` times the median of the other sources' medians (so
that a filter inconsistent as a whole, which every source then sees, does not exclude them
all; at least two others must have their windows) is excluded for ``hold_s``; each further
exclusion doubles that (at most 16 times). ``exclude`` does the same on another test's
finding. An excluded source's measurements are refused (counted as ``refused_quality``),
and its exclusion is a problem in ``/health`` naming it and why. It is tried again after the
hold with a fresh window.
"""

from __future__ import annotations

import bisect
import math
import statistics
from collections import deque
from dataclasses import dataclass, field


@dataclass
class _Station:
    nis: deque[float]
    until: float = -math.inf
    exclusions: int = 0
    reason: str = ""
    since: float | None = None
    ordered: list[float] = field(default_factory=list)  # the window's values, sorted

    def push(self, v: float) -> None:
        """Append ``v`` to the window (dropping its oldest when full), kept sorted too: the
        median of every block then costs a bisection, not a sort of the window."""
        nis = self.nis
        if nis.maxlen is not None and len(nis) == nis.maxlen:
            del self.ordered[bisect.bisect_left(self.ordered, nis[0])]
        nis.append(v)
        bisect.insort(self.ordered, v)

    def median(self) -> float:
        """``statistics.median`` of the window (the mean of the two middle values if even)."""
        o = self.ordered
        n = len(o)
        i = n // 2
        return o[i] if n % 2 else (o[i - 1] + o[i]) / 2

    def clear(self) -> None:
        self.nis.clear()
        self.ordered.clear()


@dataclass
class SourceIntegrity:
    """Consistency windows and exclusions of a navigator's sources (see the module)."""

    window: int = 100
    nis_limit: float = 3.0
    ratio: float = 3.0
    hold_s: float = 60.0
    min_count: int = 20
    _st: dict[str, _Station] = field(default_factory=dict)

    def _get(self, name: str) -> _Station:
        st = self._st.get(name)
        if st is None:
            st = self._st[name] = _Station(deque(maxlen=self.window))
        return st

    def median(self, name: str) -> float | None:
        st = self._st.get(name)
        if st is None or len(st.nis) < self.min_count:
            return None
        return st.median()

    def add(self, name: str, nis_per_dof: float, t: float) -> None:
        """Record one block's NIS per degree of freedom at time ``t``; maybe exclude."""
        st = self._get(name)
        if t < st.until:
            return
        st.push(min(nis_per_dof, 100.0) if math.isfinite(nis_per_dof) else 100.0)
        if len(st.nis) < self.min_count:
            return
        m = st.median()
        if m <= self.nis_limit:
            return
        others = [
            v for k, v in ((k, self.median(k)) for k in self._st if k != name) if v is not None
        ]
        if len(others) < 2 or m <= self.ratio * statistics.median(others):
            return  # only against at least two others can one station be told apart
        self.exclude(
            name, t, f"median NIS {m:.1f} per dof over its last {len(st.nis)} measurements"
        )

    def exclude(self, name: str, t: float, reason: str) -> None:
        """Exclude ``name`` from ``t`` for its hold (doubling with each exclusion)."""
        st = self._get(name)
        st.exclusions += 1
        st.until = t + self.hold_s * 2 ** min(st.exclusions - 1, 4)
        st.since = t
        st.reason = reason
        st.clear()

    def excluded(self, name: str, t: float) -> bool:
        st = self._st.get(name)
        return st is not None and t < st.until

    def problems(self, t: float | None) -> tuple[str, ...]:
        """One line per source excluded at ``t``."""
        if t is None:
            return ()
        return tuple(
            f"{name}: excluded until t+{st.until - t:.0f} s, {st.reason} "
            f"(exclusion {st.exclusions})"
            for name, st in sorted(self._st.items())
            if t < st.until
        )

    def names(self) -> list[str]:
        return sorted(self._st)

    def exclusions(self) -> dict[str, int]:
        return {k: v.exclusions for k, v in self._st.items() if v.exclusions}


@dataclass
class FilterConsistency:
    """The filter as a whole: the mean NIS per degree of freedom of its accepted
    measurements over a full window (``update``). Past ``inflate_nis`` the published sigmas
    are the square root of that mean times the filter's (``scale``): a filter whose
    innovations contradict its covariance does not keep its sigmas, and its mode follows
    them past their limits. A consistent filter's mean is about 1 (0.9-1.3 over the field
    scenario's Stewart, windows of 200)."""

    inflate_nis: float = 1.5
    scale: float = 1.0
    mean: float | None = None

    def update(self, nis_per_dof: deque[float]) -> float:
        """The sigma scale for the window (1: none, or the window not yet full)."""
        if nis_per_dof.maxlen is None or len(nis_per_dof) < nis_per_dof.maxlen:
            self.scale, self.mean = 1.0, None
            return 1.0
        m = math.fsum(nis_per_dof) / len(nis_per_dof)
        self.mean = m
        self.scale = math.sqrt(m) if m > self.inflate_nis else 1.0
        return self.scale

    def widen(self, v: tuple[float, float, float]) -> tuple[float, float, float]:
        """Sigmas ``v`` times the scale now."""
        k = self.scale
        return (v[0] * k, v[1] * k, v[2] * k)

    def problems(self, body: str, over: str) -> tuple[str, ...]:
        """The problem of an inflation now, for ``body``'s window of ``over``."""
        if self.scale > 1.0 and self.mean is not None:
            return (
                f"{body}: innovations {self.mean:.1f} times their expected variance over "
                f"{over}; the published sigmas are {self.scale:.2f} times the filter's",
            )
        return ()
