"""Raw chunks from gateways (``api_schema.raw``), as a fusion instance takes them in.

``Resequencer`` puts the chunks of each gateway back in the gateway's own order (its
``order`` counter: the order of its capture file; Zenoh keeps the order of one key only).
A chunk that arrives in order is passed on at once; one that arrives after a gap is held
until the missing ones arrive, for at most ``hold_s``; those still missing then are counted
``lost`` and the held ones passed on. A chunk that arrives after its place was given up is
passed on at once (counted ``late``): the decoders cope with the odd late frame, and no
sensor byte is thrown away. The first chunks of a gateway newly seen are held ``hold_s`` too,
so that the order starts from the smallest one that came (not from whichever came first).
``RawInput`` is one ``zenoh:`` sensor's account for ``/health``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from api_schema.raw import RawChunk

RawSink = Callable[[str, RawChunk, float], None]  # (stream, chunk, local receive time)
HOLD_S = 0.05
_M = 0xFFFFFFFF
_KEEP_GATEWAYS = 8


def _after(a: int, b: int) -> bool:
    """``a`` comes after ``b`` on a wrapping 32-bit counter."""
    return 0 < ((a - b) & _M) < 0x80000000


@dataclass
class _Gateway:
    expect: int
    held: dict[int, tuple[str, RawChunk, float]] = field(default_factory=dict)
    since: float | None = None  # when the current gap began to hold chunks
    starting: bool = False  # newly seen: everything held until hold_s has passed


class Resequencer:
    """Each gateway's chunks in its ``order``; see the module docstring."""

    def __init__(self, sink: RawSink, hold_s: float = HOLD_S) -> None:
        self.sink = sink
        self.hold_s = hold_s
        self._gw: dict[int, _Gateway] = {}
        self.lost = 0
        self.late = 0
        self.held = 0  # chunks that had to wait for a predecessor
        self.gateways_seen = 0

    def feed(self, stream: str, c: RawChunk, now: float) -> None:
        if c.gateway < 0:
            self.sink(stream, c, now)  # not a gateway's: nothing to order by
            return
        g = self._gw.get(c.gateway)
        if g is None:
            self.gateways_seen += 1
            if len(self._gw) >= _KEEP_GATEWAYS:
                oldest = next(iter(self._gw))
                self._flush(self._gw.pop(oldest))
            # a new gateway: hold what comes for hold_s, then start from the smallest order
            g = self._gw[c.gateway] = _Gateway(c.order, starting=True, since=now)
        if g.starting:
            if _after(g.expect, c.order):
                g.expect = c.order
            g.held[c.order] = (stream, c, now)
            self.held += 1
            return
        if c.order == g.expect:
            g.expect = (g.expect + 1) & _M
            self.sink(stream, c, now)
            if g.held:
                self._release(g)
        elif _after(c.order, g.expect):
            g.held[c.order] = (stream, c, now)
            self.held += 1
            if g.since is None:
                g.since = now
        else:
            self.late += 1
            self.sink(stream, c, now)

    def _release(self, g: _Gateway) -> None:
        while g.expect in g.held:
            stream, c, t = g.held.pop(g.expect)
            g.expect = (g.expect + 1) & _M
            self.sink(stream, c, t)
        # the next gap (if any) has held chunks since the first of them arrived
        g.since = min(t for _, _, t in g.held.values()) if g.held else None

    def _flush(self, g: _Gateway) -> None:
        for k in sorted(g.held, key=lambda k: (k - g.expect) & _M):
            stream, c, t = g.held[k]
            self.sink(stream, c, t)
        g.held.clear()
        g.since = None

    def deadline(self) -> float | None:
        """When the oldest hold gives up (None: nothing held)."""
        ts = [g.since for g in self._gw.values() if g.since is not None]
        return min(ts) + self.hold_s if ts else None

    def expire(self, now: float) -> None:
        """Give up the gaps held for ``hold_s``: count them lost, pass the held chunks on."""
        for g in self._gw.values():
            if g.starting and g.since is not None and now - g.since >= self.hold_s:
                g.starting = False
                self._release(g)
            while g.since is not None and now - g.since >= self.hold_s and g.held:
                nxt = min(g.held, key=lambda k: (k - g.expect) & _M)
                self.lost += (nxt - g.expect) & _M
                g.expect = nxt
                self._release(g)

    def as_dict(self) -> dict[str, int]:
        return {
            "lost": self.lost,
            "late": self.late,
            "held": self.held,
            "gateways_seen": self.gateways_seen,
        }


@dataclass
class RawInput:
    """The account of one ``zenoh:`` sensor's chunks."""

    name: str
    key: str
    chunks: int = 0
    bytes_rx: int = 0
    bytes_tx: int = 0
    lost: int = 0
    restarts: int = 0
    last_seq: int | None = None
    last_rx: float | None = None  # local time of the newest chunk
    last_latency_s: float | None = None  # local receive time less the gateway's

    def note(self, seq: int, direction: str, n: int, t: float, now: float) -> None:
        self.chunks += 1
        if direction == "rx":
            self.bytes_rx += n
        else:
            self.bytes_tx += n
        if seq >= 0:
            last = self.last_seq
            if last is not None and seq != (last + 1) & 0xFFFFFFFF:
                if seq == 0 or seq < last:
                    self.restarts += 1  # a gateway (re)started: its counter from 0
                else:
                    self.lost += seq - last - 1
            self.last_seq = seq
        self.last_rx = now
        self.last_latency_s = now - t
