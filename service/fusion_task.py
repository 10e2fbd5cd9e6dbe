"""The fusion task: samples from a bounded queue into the navigators, in small steps.

Adapters call ``submit`` (on the event loop; it never blocks: the queue is bounded and drops
its oldest sample when full, counting the drop per source). The task processes samples in
arrival order until a step has used ``budget_s``, then yields to the loop, so no step holds
the loop much longer than one navigator update. Each step is timed twice: wall time (what
the loop waited, including any preemption of this process by the OS on a busy host) and
this thread's CPU time (what the fusion itself cost); the slowest single sample is kept
with its kind, so ``/health`` says which update a long step was.
"""

from __future__ import annotations

import asyncio
import heapq
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from fusion.types import NavEstimate

if TYPE_CHECKING:  # (types only: a gateway imports the metrics without the navigators)
    from service.pipeline import Pipeline, PoseDecimator, Sample

SLOWEST_KEPT = 5
EstimateSink = Callable[[NavEstimate, int | None], None]
STEP_BUCKETS_S: tuple[float, ...] = (
    0.00005,
    0.0001,
    0.0002,
    0.0005,
    0.001,
    0.002,
    0.005,
    0.01,
    0.05,
)


@dataclass
class FusionStats:
    submitted: int = 0
    processed: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    steps: int = 0
    longest_step_s: float = 0.0
    longest_step_cpu_s: float = 0.0
    # the SLOWEST_KEPT slowest samples: (CPU s, kind, sample time), a min-heap
    slowest: list[tuple[float, str, float]] = field(default_factory=list)

    @property
    def slowest_sample_s(self) -> float:
        """CPU time of the slowest single sample so far."""
        return max(self.slowest)[0] if self.slowest else 0.0

    @property
    def slowest_sample_kind(self) -> str:
        """Its kind, e.g. "GnssFix" ("" before any)."""
        return max(self.slowest)[1] if self.slowest else ""

    def note_sample(self, cpu_s: float, kind: str, t: float) -> None:
        if len(self.slowest) < SLOWEST_KEPT:
            heapq.heappush(self.slowest, (cpu_s, kind, t))
        elif cpu_s > self.slowest[0][0]:
            heapq.heapreplace(self.slowest, (cpu_s, kind, t))

    def slowest_samples(self) -> list[dict[str, float | str]]:
        """The slowest samples, slowest first: CPU time, kind and the sample's own time."""
        return [{"cpu_s": c, "kind": k, "t": t} for c, k, t in sorted(self.slowest, reverse=True)]

    steps_over_2ms: int = 0
    step_hist: list[int] = field(default_factory=lambda: [0] * (len(STEP_BUCKETS_S) + 1))
    step_sum_s: float = 0.0
    queue_high_water: int = 0
    sink_errors: int = 0

    def observe(self, dt: float, cpu_s: float = 0.0) -> None:
        self.steps += 1
        self.step_sum_s += dt
        if dt > self.longest_step_s:
            self.longest_step_s = dt
        if cpu_s > self.longest_step_cpu_s:
            self.longest_step_cpu_s = cpu_s
        if dt > 0.002:
            self.steps_over_2ms += 1
        for i, b in enumerate(STEP_BUCKETS_S):
            if dt <= b:
                self.step_hist[i] += 1
                return
        self.step_hist[-1] += 1


class FusionTask:
    """Drive ``pipeline`` from a drop-oldest queue; hand each estimate to ``sink``."""

    def __init__(
        self,
        pipeline: Pipeline,
        decimator: PoseDecimator,
        sink: EstimateSink | None = None,
        queue_size: int = 20000,
        budget_s: float = 0.0005,
    ) -> None:
        self.pipeline = pipeline
        self.decimator = decimator
        self.sink = sink
        self.budget_s = budget_s
        self.stats = FusionStats()
        self.latest: dict[str, NavEstimate] = {}
        self.latest_wall: dict[str, float] = {}
        self._q: deque[tuple[str, Sample]] = deque()
        self._max = queue_size
        self._wake = asyncio.Event()
        self._stopping = False
        self.running = False

    def submit(self, source: str, sample: Sample) -> None:
        """Queue one sample (event-loop thread only); never blocks."""
        if self._stopping:
            return
        if len(self._q) >= self._max:
            old, _ = self._q.popleft()
            self.stats.dropped[old] = self.stats.dropped.get(old, 0) + 1
        self._q.append((source, sample))
        self.stats.submitted += 1
        if len(self._q) > self.stats.queue_high_water:
            self.stats.queue_high_water = len(self._q)
        if not self._wake.is_set():
            self._wake.set()

    @property
    def queued(self) -> int:
        return len(self._q)

    def stop(self) -> None:
        self._stopping = True
        self._wake.set()

    def _handle(self, sample: Sample) -> None:
        for e in self.pipeline.feed(sample):
            self.latest[e.body] = e
            self.latest_wall[e.body] = time.time()
            seq = self.decimator.take(e)
            if self.sink is not None:
                try:
                    self.sink(e, seq)
                except Exception:
                    self.stats.sink_errors += 1

    async def run(self) -> None:
        self.running = True
        perf, cpu = time.perf_counter, time.thread_time
        q = self._q
        stats = self.stats
        floor = 0.0  # CPU time a sample must beat to enter the slowest list
        try:
            while not self._stopping:
                await self._wake.wait()
                self._wake.clear()
                while q and not self._stopping:
                    t0 = t1 = perf()
                    c0 = c1 = cpu()
                    while q:
                        _, sample = q.popleft()
                        self._handle(sample)
                        stats.processed += 1
                        t2, c2 = perf(), cpu()
                        if c2 - c1 > floor:
                            stats.note_sample(c2 - c1, type(sample).__name__, sample.t)
                            if len(stats.slowest) == SLOWEST_KEPT:
                                floor = stats.slowest[0][0]
                        t1, c1 = t2, c2
                        if t2 - t0 >= self.budget_s:
                            break
                    stats.observe(t1 - t0, c1 - c0)
                    await asyncio.sleep(0)
        finally:
            self.running = False
