"""Garbage-collector pauses, timed: a long cyclic collection holds the event loop like any step.

``GcWatch`` hooks ``gc.callbacks`` and keeps, per generation, the number of collections,
their total and longest pause. ``/health`` shows them next to the fusion task's steps, so a
long step can be told apart from a collection.
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass, field
from typing import Any


@dataclass
class GenStats:
    collections: int = 0
    total_s: float = 0.0
    longest_s: float = 0.0


@dataclass
class GcWatch:
    gens: list[GenStats] = field(default_factory=lambda: [GenStats() for _ in range(3)])
    _t0: float = 0.0
    _installed: bool = False

    def _cb(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
            return
        dt = time.perf_counter() - self._t0
        g = self.gens[min(int(info.get("generation", 0)), 2)]
        g.collections += 1
        g.total_s += dt
        if dt > g.longest_s:
            g.longest_s = dt

    def install(self) -> None:
        if not self._installed:
            gc.callbacks.append(self._cb)
            self._installed = True

    def uninstall(self) -> None:
        if self._installed:
            gc.callbacks.remove(self._cb)
            self._installed = False

    def as_dict(self) -> dict[str, dict[str, float]]:
        return {
            f"gen{i}": {
                "collections": g.collections,
                "total_s": g.total_s,
                "longest_s": g.longest_s,
            }
            for i, g in enumerate(self.gens)
        }
