"""Counters every decoder keeps (frames, bytes, drops by reason, last sample time), and a
count over a sliding window of receive time (the sample rates of ``/health``)."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any


@dataclass(slots=True)
class DecoderStats:
    """What a decoder has seen since it was made.

    ``frames`` counts decoded frames (sentences, samples, replies), ``bytes`` every byte fed,
    ``dropped`` refused frames by reason, ``flagged`` frames passed on with a remark (e.g. a
    sequence gap), ``last_t`` the time of the newest sample handed out.
    """

    frames: int = 0
    bytes: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    flagged: dict[str, int] = field(default_factory=dict)
    last_t: float | None = None

    def drop(self, reason: str, n: int = 1) -> None:
        """Count ``n`` refused frames for ``reason``."""
        self.dropped[reason] = self.dropped.get(reason, 0) + n

    def flag(self, reason: str, n: int = 1) -> None:
        """Count ``n`` remarks for ``reason`` (the frame itself was used)."""
        self.flagged[reason] = self.flagged.get(reason, 0) + n

    def as_dict(self) -> dict[str, Any]:
        """Return a JSON-ready copy."""
        return {
            "frames": self.frames,
            "bytes": self.bytes,
            "dropped": dict(self.dropped),
            "flagged": dict(self.flagged),
            "last_t": self.last_t,
        }


class WindowCount:
    """Samples counted over the last ``window_s`` of time: ``add`` them as they come,
    ``expire`` what is older than the window at ``now``; ``n`` is kept as they come and go
    (no sum over the window per call). ``maxlen`` bounds the entries held."""

    __slots__ = ("_q", "maxlen", "n", "window_s")

    def __init__(self, window_s: float, maxlen: int | None = None) -> None:
        self.window_s = window_s
        self.maxlen = maxlen
        self.n = 0
        self._q: deque[tuple[float, int]] = deque()

    def add(self, t: float, n: int) -> None:
        self._q.append((t, n))
        self.n += n
        if self.maxlen is not None and len(self._q) > self.maxlen:
            self.n -= self._q.popleft()[1]

    def expire(self, now: float) -> None:
        q, cut = self._q, now - self.window_s
        while q and q[0][0] < cut:
            self.n -= q.popleft()[1]

    def clear(self) -> None:
        self._q.clear()
        self.n = 0

    def __len__(self) -> int:
        return len(self._q)
