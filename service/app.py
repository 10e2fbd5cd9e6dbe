"""Composition and lifecycle of the running service.

Start: capture file, fusion task, HTTP server, sensor links, Zenoh session (a client waits
for its router while the navigators already align); then ready (liveliness token) and, in a
failover pair (``output.role``), the election (``service.failover``).
Stop (SIGINT/SIGTERM, owned here, not by uvicorn): the pair's seat yielded, not ready, sensor
links, fusion, Zenoh (undeclare, close), HTTP server, capture flushed and closed.

Sensors with ``zenoh:`` transports are read from a gateway's raw chunks (``service.gateway``):
each chunk is captured and decoded with the gateway's time exactly as a link's would be.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import time
from collections import deque
from typing import TYPE_CHECKING, Any

from adapters.stats import WindowCount
from api_schema.config import FeedNavConfig, Sensor
from api_schema.health import Health, NavigatorHealth, SensorHealth
from api_schema.raw import RawChunk
from fusion import jit, warmup
from fusion.types import Mode, NavEstimate, NavStatus
from service.base import ServiceBase, StartedFrom, sensor_problem
from service.bus import ZenohBus
from service.decoders import ZENOH_ACTUATORS_STREAM
from service.failover import Failover
from service.fusion_task import FusionTask
from service.gcwatch import GcWatch
from service.http import HttpServer
from service.messages import (
    is_valid_mode,
    navigator_health,
    pose_json,
    pose_payload,
)
from service.metrics import Metrics
from service.pipeline import Pipeline, PoseDecimator
from service.settings import (
    restart_needed,
)
from service.signals import install_stop_signals
from service.stats import Histogram

if TYPE_CHECKING:
    from typing_extensions import Unpack

__all__ = ["Service", "install_stop_signals"]

log = logging.getLogger("feednav.service")

LIVE_SECTIONS = ("filter", "geometry")
CATCH_UP_S = 2.0  # a takeover publishes the poses of this last while it waited, if unseen


class RateMeter:
    """Samples per second over the last ``window_s`` seconds of host time."""

    def __init__(self, window_s: float = 5.0) -> None:
        self.window_s = window_s
        self._w = WindowCount(window_s)
        self.total = 0
        self.last: float | None = None

    def record(self, t: float, n: int) -> None:
        self._w.add(t, n)
        self.total += n
        self.last = t
        self._w.expire(t)

    def rate(self, now: float) -> float | None:
        self._w.expire(now)
        if not len(self._w):
            return 0.0 if self.last is not None else None
        return self._w.n / self.window_s


class Service(ServiceBase):
    """The running FeedNav service (implements service.api.ServiceView)."""

    def __init__(
        self,
        cfg: FeedNavConfig,
        *,
        pipeline: Pipeline | None = None,
        **started: Unpack[StartedFrom],
    ) -> None:
        super().__init__(cfg, **started)
        self.pipeline = pipeline if pipeline is not None else Pipeline.from_config(cfg)
        self.decimator = PoseDecimator(cfg.output.pose_rate_hz)
        self.fusion = FusionTask(self.pipeline, self.decimator, sink=self._on_estimate)
        self.role = cfg.output.role
        self.failover: Failover | None = None
        self.bus = ZenohBus(
            cfg.output,
            on_actuators=self._on_zenoh_actuators,
            raw_inputs=self.links.raw_keys(),
            on_raw=self._on_raw,
            on_liveliness=self._on_liveliness,
            on_link_lost=self._on_link_lost,
        )
        self.links.raw_up = lambda: self.bus.is_open and bool(self.bus.gateways)
        if self.role != "single":
            self.failover = Failover(self.bus, self.role, self.instance, self._on_claim)
        self.metrics_ = Metrics(self.health, lambda: self.fusion.stats, self._histograms)
        # a pair's instance: its last poses, published or not (a takeover's catch-up)
        self.recent_poses: dict[str, deque[tuple[float, bytes]]] = {}
        self.takeover_catch_up: dict[str, int] = {}
        self.pose_floor_t: dict[str, float] = {}
        self.meters: dict[str, RateMeter] = {}
        self.watchdog_s = max(cfg.filter.imu_timeout_s, 2.0 / cfg.output.pose_rate_hz, 0.2)
        self.watchdog_publications = 0
        self.loop_lag = Histogram()
        self.gc_watch = GcWatch()
        self.pose_age: dict[str, Histogram] = {"cabin": Histogram(), "stewart": Histogram()}
        self.problems: list[str] = []

    # ---- ServiceView ----

    @property
    def ready(self) -> bool:
        return self._ready and not self._stopping

    def _histograms(self) -> dict[str, tuple[str, dict[str, str], Histogram]]:
        out: dict[str, tuple[str, dict[str, str], Histogram]] = {
            "feednav_loop_lag_seconds": (
                "how late a 20 ms timer fired (event-loop blocking)",
                {},
                self.loop_lag,
            )
        }
        for body, h in self.pose_age.items():
            out[f"feednav_pose_age_seconds{{{body}}}"] = (
                "publication time less the pose's time",
                {"body": body},
                h,
            )
        return out

    async def apply_config(self, new: FeedNavConfig) -> dict[str, Any]:
        """Persist ``new`` (atomic), then switch to it; the live sections take effect now."""
        sections, persisted = await self._persist(new)
        live = [s for s in sections if s in LIVE_SECTIONS]
        if live:
            # navigators restart from alignment with the new tuning and geometry; the
            # sensors (and their decoders) stay those this process started with
            raw = self.running.model_dump(mode="python")
            for section in live:
                raw[section] = getattr(new, section).model_dump(mode="python")
            self.running = FeedNavConfig.model_validate(raw)
            self.pipeline = Pipeline.from_config(self.running)
            self.fusion.pipeline = self.pipeline
        self._cfg = new
        return {
            "changed": sections,
            "applied": live,
            "restart_required": restart_needed(sections),
            "persisted": persisted,
        }

    # ---- data path ----

    def chunk(self, stream: str, direction: str, data: bytes, t: float) -> None:
        """A chunk for the bank to decode: capture it, decode it, queue its samples."""
        if self.capture is not None:
            self.capture.write(t, stream, direction, data)
        samples = self.bank.feed(stream, direction, data, t)
        if samples:
            self._samples(stream, samples, t)

    def _link_chunk(self, stream: str, direction: str, data: bytes, t: float) -> None:
        if self.links.is_decoded_by_bank(stream):
            self.chunk(stream, direction, data, t)
        elif self.capture is not None:
            self.capture.write(t, stream, direction, data)

    def _samples(self, stream: str, samples: list[Any], t: float | None = None) -> None:
        """Decoded samples of ``stream``, in arrival order, to the fusion task."""
        m = self.meters.get(stream)
        if m is None:
            m = self.meters[stream] = RateMeter()
        m.record(time.time() if t is None else t, len(samples))
        for s in samples:
            self.fusion.submit(stream, s)
        self._note_weather(stream, samples)

    def _on_zenoh_actuators(self, data: bytes, t: float) -> None:
        self.chunk(ZENOH_ACTUATORS_STREAM, "rx", data, t)

    def _on_raw(self, stream: str, c: RawChunk, now: float) -> None:
        """A gateway's chunk of a ``zenoh:`` sensor: decoded as read, at the gateway's time."""
        raw = self.links.raw.get(stream)
        if raw is not None:
            raw.note(c.seq, c.direction, len(c.data), c.t, now)
        self.chunk(stream, c.direction, c.data, c.t)

    def _on_liveliness(self, key: str, present: bool, now: float) -> None:
        if self.failover is not None:
            self.failover.on_liveliness(key, present, now)

    def _on_link_lost(self, now: float) -> None:
        if self.failover is not None:
            self.failover.on_link_lost(now)

    def _on_claim(self) -> None:
        """Just became the pair's publisher: at once, the poses of the last
        ``CATCH_UP_S`` that the previous publisher did not put (newer than the last one seen
        from it; the newest alone when none was seen), in order: a takeover loses none."""
        for body, recent in self.recent_poses.items():
            seen = self.bus.seen_t.get(body)
            todo = [(t, b) for t, b in recent if seen is None or t > seen]
            if seen is None:
                todo = todo[-1:]
            else:
                # and never back in time on the pose key: while this instance is behind the
                # previous publisher, its older poses are not put
                self.pose_floor_t[body] = seen
            for _, payload in todo:
                self.bus.publish_pose(body, payload)
            self.takeover_catch_up[body] = len(todo)

    def _publish(self, body: str, t: float, payload: bytes) -> None:
        floor = self.pose_floor_t.get(body)
        if floor is not None:
            if t <= floor:
                self.bus.remember_pose(body, payload)  # (queries, REST) but not put
                return
            del self.pose_floor_t[body]
        self.bus.publish_pose(body, payload)

    def _on_estimate(self, e: NavEstimate, seq: int | None) -> None:
        if seq is None:
            return
        p = pose_payload(e, seq, instance=self.instance)
        self.last_pose[e.body] = p
        payload = pose_json(p)
        if self.failover is not None:
            recent = self.recent_poses.get(e.body)
            if recent is None:
                n = max(1, int(CATCH_UP_S * self.running.output.pose_rate_hz))
                recent = self.recent_poses[e.body] = deque(maxlen=n)
            recent.append((float(e.t), payload))
        self._publish(e.body, float(e.t), payload)
        age = self.pose_age.get(e.body)
        if age is not None:
            # host time at publication less the pose's time: IMU smoothing + queue + fusion
            age.observe(max(0.0, time.time() - e.t))

    async def _watchdog(self) -> None:
        """A body without a new estimate for ``watchdog_s`` has its last pose repeated at the
        pose rate with mode ``invalid`` (same seq and t: nothing new is claimed)."""
        period = 1.0 / self.running.output.pose_rate_hz
        while True:
            t0 = time.perf_counter()
            await asyncio.sleep(period)
            # how late the loop woke us: what any blocking step cost everyone else
            self.loop_lag.observe(max(0.0, time.perf_counter() - t0 - period))
            now = time.time()
            for body, wall in list(self.fusion.latest_wall.items()):
                last = self.last_pose.get(body)
                if now - wall <= self.watchdog_s or last is None:
                    continue
                p = {**last, "mode": Mode.INVALID.value}
                self.last_pose[body] = p
                self._publish(body, float(p["t"]), pose_json(p))
                self.watchdog_publications += 1

    async def _health_loop(self) -> None:
        period = 1.0 / self.running.output.health_rate_hz
        while True:
            await asyncio.sleep(period)
            h = self.health()
            self.bus.publish_health(h.model_dump_json().encode())

    # ---- health ----

    def _sensor_health(self, s: Sensor, statuses: dict[str, NavStatus], now: float) -> SensorHealth:
        link = self.links.info(s.name)
        st = self.bank.stats(s.name)
        meter = self.meters.get(s.name)
        body = getattr(s, "body", None)
        used = rej = refq = old = 0
        for ns in statuses.values():
            c = ns.counters.get(s.name)
            if c is not None:
                used += c.used
                rej += c.rejected_gate
                refq += c.refused_quality
                old += c.too_old
        age = None if meter is None or meter.last is None else max(0.0, now - meter.last)
        nominal = getattr(s, "rate_hz", None)
        connected = bool(link.get("connected", False))
        problem = sensor_problem(s.kind, nominal, connected, age, link.get("last_error"))
        dropped = dict(st.dropped) if st is not None else {}
        queue_drops = self.fusion.stats.dropped.get(s.name)
        if queue_drops:
            dropped["fusion_queue_full"] = queue_drops
        detail = link.get("detail") or {}
        if detail.get("udp_overflow"):
            dropped["udp_overflow"] = int(detail["udp_overflow"])
        if detail.get("zenoh_lost"):
            dropped["zenoh_lost"] = int(detail["zenoh_lost"])
        return SensorHealth(
            name=s.name,
            kind=s.kind,
            body=body,
            connected=connected,
            state=str(link.get("state", "stopped")),
            bytes_rx=int(link.get("bytes_rx") or (st.bytes if st is not None else 0)),
            frames=st.frames if st is not None else 0,
            bad_frames=dropped,
            flagged=dict(st.flagged) if st is not None else {},
            last_sample_age=age,
            rate_hz=meter.rate(now) if meter is not None else None,
            nominal_rate_hz=nominal,
            reconnects=int(link.get("reconnects") or 0),
            used=used,
            rejected_outliers=rej,
            refused_quality=refq,
            too_old=old,
            ok=problem is None,
            problem=problem,
        )

    def health(self) -> Health:
        now = time.time()
        statuses: dict[str, NavStatus] = {}
        navs: list[NavigatorHealth] = []
        for body in ("cabin", "stewart"):
            st = self.pipeline.status(body)
            if st is not None:
                statuses[body] = st
                nh = navigator_health(st)
                wall = self.fusion.latest_wall.get(body)
                if wall is not None and now - wall > self.watchdog_s:
                    # no estimate for a while: the navigator's status (refreshed by samples)
                    # is stale; say what the watchdog publishes
                    nh = nh.model_copy(
                        update={
                            "mode": Mode.INVALID.value,
                            "detail": {**nh.detail, "no_estimate_for_s": f"{now - wall:.1f}"},
                        }
                    )
                navs.append(nh)
        sensors = [self._sensor_health(s, statuses, now) for s in self.running.sensors if s.enabled]
        problems = list(self.problems)
        problems += [f"{s.name}: {s.problem}" for s in sensors if s.problem]
        for n in navs:
            if not is_valid_mode(n.mode):
                problems.append(f"{n.body} navigator: {n.mode}")
        for st in statuses.values():
            problems += [f"{st.body} navigator: {p}" for p in st.problems]
        fs = self.fusion.stats
        if self.pipeline.stats.last_error:
            problems.append(f"navigator error: {self.pipeline.stats.last_error}")
        return self._health(
            now,
            role=self.role,
            publishing=self.bus.publishing,
            failover=(
                {**self.failover.as_dict(), "catch_up": dict(self.takeover_catch_up)}
                if self.failover is not None
                else {}
            ),
            navigators=navs,
            sensors=sensors,
            zenoh=self.bus.info(),
            problems=problems,
            fusion={
                "processed": fs.processed,
                "queued": self.fusion.queued,
                "dropped": dict(fs.dropped),
                "sink_errors": fs.sink_errors,
                "steps": fs.steps,
                "longest_step_s": fs.longest_step_s,
                "longest_step_cpu_s": fs.longest_step_cpu_s,
                "steps_over_2ms": fs.steps_over_2ms,
                "slowest_sample": {"kind": fs.slowest_sample_kind, "s": fs.slowest_sample_s},
                "slowest_samples": fs.slowest_samples(),
                "mean_step_s": fs.step_sum_s / fs.steps if fs.steps else None,
                "navigator_errors": dict(self.pipeline.stats.errors),
                "watchdog_publications": self.watchdog_publications,
                "loop_lag": self.loop_lag.as_dict(),
                "gc": self.gc_watch.as_dict(),
                "pose_age": {b: h.as_dict() for b, h in self.pose_age.items()},
            },
        )

    def status_line(self) -> str:
        """One line for a terminal: modes, pose rates, sensors up."""
        h = self.health()
        up = sum(1 for s in h.sensors if s.ok)
        parts = [f"sensors {up}/{len(h.sensors)} ok"]
        for n in h.navigators:
            p = self.last_pose.get(n.body)
            pos = ""
            if p is not None:
                x, y, z = (
                    float("nan") if p["position"][k] is None else p["position"][k] for k in "xyz"
                )
                pos = f" ({x:.3f},{y:.3f},{z:.3f})"
            parts.append(f"{n.body} {n.mode}{pos}")
        pub = self.bus.published
        parts.append("published " + "/".join(str(pub.get(b, 0)) for b in ("cabin", "stewart")))
        fs = self.fusion.stats
        parts.append(
            f"max step {fs.longest_step_s * 1e3:.2f} ms ({fs.longest_step_cpu_s * 1e3:.2f} ms CPU)"
        )
        return " | ".join(parts)

    # ---- lifecycle ----

    async def start(self, stop: asyncio.Event) -> bool:
        """Bring everything up; False if ``stop`` came first."""
        cfg = self.running
        self._start_capture()
        self.http = HttpServer(self, cfg.rest)
        await self.http.start()
        # the numerical kernels compile (first run of a checkout) or load from their cache
        # before any sample needs them; the HTTP server answers meanwhile
        took = await asyncio.to_thread(warmup.warm_up)
        log.info("fusion kernels ready in %.1f s (compiled: %s)", took, jit.COMPILED)
        self._tasks.append(asyncio.create_task(self.fusion.run(), name="fusion"))
        # sensors first: the navigators align while a client still waits for its router
        await self.links.start()
        self._tasks.append(asyncio.create_task(self._watchdog(), name="watchdog"))
        try:
            opened = await self.bus.open(stop)
        except Exception as err:
            endpoints = ", ".join(cfg.output.listen) or "(no listen endpoint)"
            raise RuntimeError(f"Zenoh session did not open ({endpoints}): {err}") from None
        if not opened:
            return False
        self._tasks.append(asyncio.create_task(self._health_loop(), name="health"))
        # everything imported and built so far lives as long as the process: out of the
        # collector's reach, a full collection takes ~0.1 ms instead of ~35 ms of held loop
        gc.collect()
        gc.freeze()
        self.gc_watch.install()  # from here on, every collection's pause is on record
        self._ready = True
        if self.failover is not None:
            self.failover.start()
            self.failover.set_ready(True)
        await self.bus.set_ready(True, self.instance)
        return True

    async def shutdown(self) -> None:
        """Stop in order: readiness, sensor links, fusion, Zenoh, HTTP, capture."""
        self._stopping = True
        if self.failover is not None:
            with contextlib.suppress(Exception):
                await self.failover.stop()  # the seat first: the standby takes over now
        with contextlib.suppress(Exception):
            await self.bus.set_ready(False, self.instance)
        await self.links.stop()
        self.fusion.stop()
        await self._stop_tasks_and_outputs(self.bus.close)
        self.gc_watch.uninstall()
