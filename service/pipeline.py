"""Bytes -> samples -> navigators -> estimates: the one path shared by live runs and replay.

Live, every chunk a transport moves goes through ``Ingest.chunk`` (capture, then decode) and
the fusion task feeds the samples to ``Pipeline.feed`` in arrival order; replay reads the
capture's records in file order and calls the same two objects. Which estimates are
published is decided by ``PoseDecimator`` on estimate time, so a replay also knows which
poses a live run published.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from api_schema.config import FeedNavConfig, ImuSensor
from fusion.navigator import CabinNavigator
from fusion.output_grid import OutputGrid
from fusion.stewart_navigator import StewartNavigator
from fusion.types import (
    ActuatorSample,
    GnssFix,
    ImuSample,
    NavEstimate,
    NavStatus,
    TsObservation,
    WeatherSample,
)

Sample = ImuSample | GnssFix | TsObservation | WeatherSample | ActuatorSample
BODIES: tuple[str, str] = ("cabin", "stewart")


class CabinNav(Protocol):
    def feed_imu(self, s: ImuSample) -> NavEstimate | None: ...
    def feed_gnss(self, f: GnssFix) -> None: ...
    def estimate(self) -> NavEstimate | None: ...
    def status(self) -> NavStatus: ...


class StewartNav(Protocol):
    def feed_imu(self, s: ImuSample) -> NavEstimate | None: ...
    def feed_ts(self, o: TsObservation) -> None: ...
    def feed_weather(self, w: WeatherSample) -> None: ...
    def feed_actuators(self, a: ActuatorSample) -> None: ...
    def feed_cabin(self, e: NavEstimate) -> None: ...
    def estimate(self) -> NavEstimate | None: ...
    def status(self) -> NavStatus: ...


@dataclass
class PipelineStats:
    samples: dict[str, int] = field(default_factory=dict)
    estimates: dict[str, int] = field(default_factory=dict)
    errors: dict[str, int] = field(default_factory=dict)
    unrouted: int = 0
    last_error: str | None = None


def _ignore(_: object) -> None:
    """The handler of a sample whose navigator is not there."""


class Pipeline:
    """Route each sample to its navigator; return the estimates it produced.

    A navigator that raises is counted (``stats.errors``) and the sample skipped: the
    service never stops on a numerical surprise.
    """

    def __init__(
        self,
        cfg: FeedNavConfig,
        cabin: CabinNav | None,
        stewart: StewartNav | None,
        status_every: int = 200,
    ) -> None:
        self.cfg = cfg
        self.cabin = cabin
        self.stewart = stewart
        self.imu_body: dict[str, str] = {
            s.name: s.body for s in cfg.sensors if isinstance(s, ImuSensor) and s.enabled
        }
        self.stats = PipelineStats()
        self._samples = self.stats.samples
        self._lazy: tuple[CabinNavigator, StewartNavigator] | None = None
        if isinstance(cabin, CabinNavigator) and isinstance(stewart, StewartNavigator):
            self._lazy = (cabin, stewart)
        # navigators' status() may update their state (mode on silence, cached sigmas): it is
        # asked only here, every ``status_every`` samples, so live and replay stay identical
        self.status_every = status_every
        self.statuses: dict[str, NavStatus] = {}
        self._n = 0
        # each sample type: the name it is counted under and its handler (a navigator that
        # is not there ignores its samples; they are counted all the same)
        c, st = cabin, stewart
        self._routes: dict[type, tuple[str, Callable[[Any], NavEstimate | None]]] = {
            ImuSample: ("imu", self._feed_imu),
            GnssFix: ("gnss", _ignore if c is None else c.feed_gnss),
            TsObservation: ("ts", _ignore if st is None else st.feed_ts),
            WeatherSample: ("weather", _ignore if st is None else st.feed_weather),
            ActuatorSample: ("actuators", _ignore if st is None else st.feed_actuators),
        }

    @classmethod
    def from_config(cls, cfg: FeedNavConfig, every_sample: bool = False) -> Pipeline:
        """Navigators that output the estimates published at ``output.pose_rate_hz`` (or,
        with ``every_sample``, one per IMU sample)."""
        from service.navconfig import build_navigators

        cabin, stewart = build_navigators(cfg, every_sample)
        return cls(cfg, cabin, stewart)

    def _error(self, where: str, err: Exception) -> None:
        self.stats.errors[where] = self.stats.errors.get(where, 0) + 1
        self.stats.last_error = f"{where}: {type(err).__name__}: {err}"

    def feed(self, s: Sample) -> list[NavEstimate]:
        """The estimates ``s`` produced (none or one)."""
        e = self.feed_one(s)
        return [] if e is None else [e]

    def feed_one(self, s: Sample) -> NavEstimate | None:
        """``feed`` without the list: the estimate ``s`` produced, or None (replay's loop)."""
        e = None
        route = self._routes.get(type(s))
        if route is None:
            self.stats.unrouted += 1
        else:
            kind, handle = route
            n = self._samples
            n[kind] = n.get(kind, 0) + 1
            try:
                e = handle(s)
                if e is not None:
                    est = self.stats.estimates
                    est[e.body] = est.get(e.body, 0) + 1
            except Exception as err:
                e = None
                self._error(type(s).__name__, err)
        self._n += 1
        if self._n % self.status_every == 1:
            self.refresh_status()
        return e

    def _feed_imu(self, s: ImuSample) -> NavEstimate | None:
        body = self.imu_body.get(s.sensor)
        if body == "cabin" and self.cabin is not None:
            e = self.cabin.feed_imu(s)
            lazy = self._lazy
            if lazy is not None:
                # every cabin estimate time, built only if the chain uses it
                st = lazy[0].last_state
                if st is not None:
                    try:
                        lazy[1].feed_cabin_state(st[0], st[1], st, lazy[0].build_estimate)
                    except Exception as err:
                        self._error("stewart.feed_cabin", err)
            elif e is not None and self.stewart is not None:
                try:
                    self.stewart.feed_cabin(e)
                except Exception as err:
                    self._error("stewart.feed_cabin", err)
            return e
        if body == "stewart" and self.stewart is not None:
            return self.stewart.feed_imu(s)
        self.stats.unrouted += 1
        return None

    def refresh_status(self) -> None:
        """Ask the navigators' status() (it may update their state: the mode on IMU silence,
        cached sigmas and sources) and keep it in ``statuses``. ``feed`` calls this every
        ``status_every`` samples, live and in replay alike; nothing else should call
        status() while samples are still to come, or a replay no longer reproduces live."""
        for body, nav in (("cabin", self.cabin), ("stewart", self.stewart)):
            if nav is None:
                continue
            try:
                self.statuses[body] = nav.status()
            except Exception as err:
                self._error(f"{body}.status", err)

    def status(self, body: str) -> NavStatus | None:
        """The navigator's status as of the last refresh (see ``status_every``)."""
        return self.statuses.get(body)


class PoseDecimator:
    """Choose the estimates to publish: ``rate_hz`` per body on a grid of estimate time.

    The rule is ``fusion.output_grid.OutputGrid`` (the navigators apply it too, so that they
    build only the estimates that are published): an estimate is taken when its time reaches
    the next slot (less 0.1 ms for rounding); the slot then advances by one period, or
    restarts from the estimate after a gap or a step backwards in time.
    """

    EPS_S = OutputGrid.EPS_S

    def __init__(self, rate_hz: float) -> None:
        self.rate_hz = rate_hz
        self.period = 1.0 / rate_hz
        self.grids: dict[str, OutputGrid] = {}
        self.seq: dict[str, int] = {}

    def take(self, e: NavEstimate) -> int | None:
        """The publication's seq if ``e`` is to be published, else None."""
        g = self.grids.get(e.body)
        if g is None:
            g = self.grids[e.body] = OutputGrid(self.rate_hz)
        if not g.take(e.t):
            return None
        seq = self.seq.get(e.body, 0)
        self.seq[e.body] = seq + 1
        return seq


StreamSink = Callable[[str, str, bytes, float], None]
