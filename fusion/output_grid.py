"""Which estimates a navigator outputs: a fixed rate on a grid of estimate time.

The service publishes poses at ``pose_rate_hz`` (``service.pipeline.PoseDecimator``, which
uses this same rule); the navigators apply it themselves, on every estimate time they would
have produced, so they build only the estimates that are published and the published ones
are exactly those the decimator would have chosen from an estimate per IMU sample.
"""

from __future__ import annotations


class OutputGrid:
    """Take an estimate when its time reaches the next slot (less ``EPS_S`` for rounding).

    The slot then advances by one period, or restarts from the estimate after a gap or a
    step backwards in time. ``rate_hz`` None or 0 takes every estimate.
    """

    EPS_S = 1e-4

    __slots__ = ("due", "period")

    def __init__(self, rate_hz: float | None) -> None:
        self.period = 1.0 / rate_hz if rate_hz else 0.0
        self.due: float | None = None

    def take(self, t: float) -> bool:
        """True if the estimate of time ``t`` is output (and the grid moves on)."""
        period = self.period
        if period <= 0.0:
            return True
        due = self.due
        if due is None:
            self.due = t + period
            return True
        if due - 2.0 * period < t < due - self.EPS_S:
            return False
        nxt = due + period
        if not (due - self.EPS_S <= t < nxt):
            nxt = t + period
        self.due = nxt
        return True
