"""A token bucket on receive time, with the credit of a silence: how fast a source may send.

A source sending faster than ``factor * rate_hz`` on average (a flood, a misconfigured rate)
runs out of tokens: the bucket refills at that rate on receive time and holds ``burst_s`` of
it. After a silence it holds what the silence earned, up to ``stall_s``: the frames a stalled
host (or link) kept in its buffer then arrive at once and are not refused. First contact
(and a :meth:`TokenBucket.reset`) counts as the end of a silence; the credit ends when
frames come at their own spacing again.
"""

from __future__ import annotations


class TokenBucket:
    """``take(t_rx)``: True when a frame received at ``t_rx`` is within the rate."""

    def __init__(self, rate_hz: float, factor: float, burst_s: float, stall_s: float) -> None:
        self.rate_hz = rate_hz
        self.factor = factor
        self.cap = max(2.0, rate_hz * burst_s)
        self.stall_cap = max(self.cap, rate_hz * stall_s)
        # first contact is like the end of a silence: what the socket buffered may come at once
        self.tokens = self.stall_cap
        self.t: float | None = None  # the receive time of the last refill

    def reset(self) -> None:
        """Back to first contact."""
        self.tokens = self.stall_cap
        self.t = None

    def take(self, t_rx: float) -> bool:
        """Refill for the time since the last frame, then take one token if there is one."""
        tt = self.t
        if tt is None:
            self.t = t_rx
        elif t_rx > tt:
            refill = (t_rx - tt) * self.rate_hz * self.factor
            tokens = self.tokens + refill
            cap = self.cap
            if refill > cap:  # a silence: the frames it held may all come now
                cap = refill if refill < self.stall_cap else self.stall_cap
            elif refill < 0.5 * self.factor and self.tokens > cap:
                cap = self.tokens  # a burst after a silence: keep its credit, no more
            self.tokens = tokens if tokens < cap else cap  # min(cap, tokens)
            self.t = t_rx
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True
