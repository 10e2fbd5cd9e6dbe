"""When a total station measured what it replies: angles at the call, distances by DistTime.

A tracking Leica instrument (PROTOCOLS.md, "Timing of a reply in tracking mode") measures the
angles of TMC_GetSimpleMea (2108) and TMC_GetFullMeas (2167) when it is asked, and reports the
slope distance its EDM finished last: measured at 5-7 Hz, ready a few hundred milliseconds
after it was taken, and repeated by every poll until the next one is ready. Only 2167 says
when that distance was taken (DistTime, ms on the instrument's own clock, which has an
unknown offset and drifts by tens of ppm against the host's).

:class:`ReplyDating` turns one reply into a :class:`fusion.types.TsObservation`:

- ``timing = "tracking"``: the angles at the middle of request and reply (known to a
  uniform spread over that interval); the distance, when the instrument dates it, at
  ``DistTime`` mapped to the host clock by :class:`InstrumentClock` less
  ``instrument_delay_s`` (there: the shortest age a distance has at its first reply); when it
  does not, between the previous poll and this one (the distance became ready in that
  interval) less ``instrument_delay_s`` (there: the mean delay from measurement to ready).
- ``timing = "reply"``: angles and distance both ``instrument_delay_s`` before the reply
  (the seed paper's instrument: one measuring cycle per call, answered when done).

A reply that repeats the previous reply's distance (same DistTime, or the same value where
no time is given) carries ``dist_fresh=False``; one that repeats its angles (an instrument
that answers every poll with its newest complete measurement) ``angles_fresh=False``. The
navigator uses each part once. An instrument seen to repeat whole measurements (angles with
the distance, see :attr:`ReplyDating.whole_measurements`) has its angles dated with its
distance from then on. The residual error of these dates (a wrong configured delay,
the envelope's small bias) is calibrated online by the navigator against the innovations.
"""

from __future__ import annotations

import math
from dataclasses import KW_ONLY, dataclass

from fusion.types import TsObservation

RPC_GET_SIMPLE_MEA = 2108
RPC_GET_FULL_MEAS = 2167
RC_GOOD = frozenset({0, 1283, 1284})

Value = int | float | str


class InstrumentClock:
    """The instrument clock's offset against the host's, plus a distance's shortest age.

    Every fresh distance gives y = (its first reply's host time) - DistTime = offset + its
    age at that reply, which is at least the EDM's shortest delay. The lower envelope of y
    over the first ``settle_s`` after the first sample is that offset plus the shortest age,
    to a few milliseconds (more samples near the floor would need faster polling); it is then
    held. It is not followed further: the minimum of a moving window jumps by milliseconds as
    samples leave it, and a drift of tens of ppm is a few milliseconds a minute. What remains
    (the envelope's bias, the drift) changes slowly and is calibrated online by the navigator
    against the innovations (``fusion.ts_timing``). A sample more than ``jump_s`` off (the
    instrument restarted its counter) starts the envelope again, counted in ``resets``.
    """

    def __init__(self, settle_s: float = 30.0, jump_s: float = 5.0) -> None:
        self.settle_s = settle_s
        self.jump_s = jump_s
        self.resets = 0
        self._t_first: float | None = None
        self._y: float | None = None

    def reset(self) -> None:
        self._t_first = None
        self._y = None

    def add(self, t: float, y: float) -> None:
        """Add a fresh distance's (host receive time, receive time - DistTime)."""
        if self._y is not None and abs(y - self._y) > self.jump_s:
            self.resets += 1
            self.reset()
        if self._t_first is None or self._y is None:
            self._t_first, self._y = t, y
        elif y < self._y and t - self._t_first <= self.settle_s:
            self._y = y

    def offset(self) -> float:
        """Host time = DistTime + this - the shortest age."""
        assert self._y is not None, "no sample yet"
        return self._y


@dataclass(eq=False)
class ReplyDating:
    """One station's measurement replies as observations, dated and marked fresh or repeated
    (see the module docstring)."""

    station: str
    _: KW_ONLY
    timing: str = "tracking"
    instrument_delay_s: float = 0.010
    time_sigma_s: float = 0.002

    def __post_init__(self) -> None:
        self.clock = InstrumentClock()
        self._prev: tuple[float, float, float, float | None] | None = None
        self._t_prev_call: float | None = None
        # an instrument that answers each poll with its newest complete measurement repeats
        # angles and distance together: its angles are as old as its distance
        self._repeats_both = 0
        self._repeats_dist_only = 0

    @property
    def whole_measurements(self) -> bool:
        """True once the instrument is seen to repeat whole measurements (angles with the
        distance, in nine of ten repeats, over twenty at least) rather than measuring angles
        at each call as GeoCOM documents: its angles are then dated with its distance."""
        n = self._repeats_both + self._repeats_dist_only
        return self.timing == "tracking" and n >= 20 and self._repeats_both >= 0.9 * n

    def reset(self) -> None:
        """A new connection: nothing repeats across it."""
        self._prev = None
        self._t_prev_call = None

    def observe(
        self,
        rpc: int,
        rc: int,
        values: tuple[Value, ...],
        t_tx: float,
        t_rx: float,
        ppm_set: float,
    ) -> TsObservation | str:
        """The observation of a 2108 or 2167 reply, or the reason there is none."""
        if rc not in RC_GOOD:
            return f"rc_{rc}"
        full = rpc == RPC_GET_FULL_MEAS
        need = 8 if full else 3
        if len(values) < need:
            return "values"
        try:
            hz, v = float(values[0]), float(values[1])
            d = float(values[6] if full else values[2])
            dist_ms = float(values[7]) if full else math.nan
        except (TypeError, ValueError):
            return "values"
        if not all(math.isfinite(x) for x in (hz, v, d)) or not 0.0 < d < 1e5:
            return "values"
        if abs(hz) > 4 * math.pi or abs(v) > 4 * math.pi:
            return "values"
        timed = full and math.isfinite(dist_ms) and dist_ms > 0.0
        dist_time = dist_ms * 1e-3 if timed else None
        prev = self._prev
        if prev is None:
            angles_fresh = dist_fresh = True
        else:
            angles_fresh = (hz, v) != (prev[0], prev[1])
            dist_fresh = (dist_time != prev[3]) if timed else (d != prev[2])
        self._prev = (hz, v, d, dist_time)
        t_call = 0.5 * (t_tx + t_rx)
        t_prev_call, self._t_prev_call = self._t_prev_call, t_call
        if not dist_fresh:
            if angles_fresh:
                self._repeats_dist_only += 1
            else:
                self._repeats_both += 1
        delay = self.instrument_delay_s
        if self.timing == "reply":
            t_ang = t_dist = t_rx - delay
            s_ang = s_dist = self.time_sigma_s
        else:
            t_ang = t_call
            s_ang = max(t_rx - t_tx, 0.0) / math.sqrt(12.0)
            if dist_time is not None:
                if dist_fresh:
                    self.clock.add(t_rx, t_rx - dist_time)
                t_dist = dist_time + self.clock.offset() - delay
                t_dist = min(t_dist, t_tx)  # no distance is taken after it was asked for
                s_dist = self.time_sigma_s
            else:
                # ready somewhere between the previous call and this one
                t_ready = t_call if t_prev_call is None else 0.5 * (t_prev_call + t_call)
                span = 0.0 if t_prev_call is None else t_call - t_prev_call
                t_dist = t_ready - delay
                s_dist = math.sqrt(self.time_sigma_s**2 + span * span / 12.0)
        if self.whole_measurements:
            t_ang, s_ang = t_dist, s_dist  # the angles were taken with the distance
        return TsObservation(
            t=t_ang,
            station=self.station,
            hz_rad=hz,
            v_rad=v,
            slope_m=d,
            ppm_set=ppm_set,
            rc=rc,
            t_rx=t_rx,
            t_dist=t_dist,
            time_sigma_s=s_ang,
            dist_time_sigma_s=s_dist,
            angles_fresh=angles_fresh,
            dist_fresh=dist_fresh,
            dist_timed=dist_time is not None,
            angles_at_call=self.timing == "tracking" and not self.whole_measurements,
            age_unknown=self.whole_measurements and dist_time is None,
        )
