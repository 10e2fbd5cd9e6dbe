"""``feednav gateway``: the sensor links alone, near the instruments, published on Zenoh.

The gateway runs what ``run`` runs up to the bytes: the transports with their reconnects,
the KVH/NMEA/WXT/actuator framing (for ``/health``'s counts only), and the GeoCOM driver,
which holds the one dialogue each total station gets (two fusion instances never both drive
an instrument, and no request waits on a network between the driver and its instrument).
Every chunk a link moves is captured, as ``run`` captures it, and put on
``<prefix>/raw/<sensor>`` with its time and direction (``api_schema.raw``): the replies and
readings (``rx``) and the requests the driver wrote (``tx``), so that a fusion instance's
GeoCOM decoder sees the dialogue from both sides, exactly as replay does. The driver's ppm
(``ppm_mode = "instrument"``) comes from the weather station the gateway reads.

A fusion instance reads these keys (``transport = "zenoh:<key>"``, or ``feednav run
--via-gateway``) and decodes the very bytes with the gateway's times: its capture holds the
gateway's records, and a replay of either gives the same poses.

While its session is up the gateway holds the liveliness token ``<prefix>/gateway/<instance>``
(the instances show their ``zenoh:`` sensors as connected while one is there).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import random
import time
from typing import TYPE_CHECKING, Any

import zenoh

from api_schema.config import FeedNavConfig, Sensor, ZenohOutput
from api_schema.health import Health, SensorHealth
from api_schema.raw import encode_raw
from service.base import ServiceBase, StartedFrom, sensor_problem
from service.fusion_task import FusionStats
from service.http import HttpServer
from service.metrics import Metrics
from service.settings import restart_needed
from service.zenoh_session import BusSession, add_session_ids, session_info, zenoh_config

if TYPE_CHECKING:
    from typing_extensions import Unpack

log = logging.getLogger("feednav.gateway")

# wait this long for the router before the links start, so that a gateway started with its
# router up publishes every chunk it captures (after that the links start anyway)
OPEN_BEFORE_LINKS_S = 3.0
# raw chunks wait up to 50 ms for room in a full transmit queue (a loaded host's Zenoh thread
# late by a few ms must not lose IMU frames), in a queue of 16 batches per priority
RAW_DROP_WAIT_US = 50_000
RAW_QUEUE_BATCHES = 16


class RawBus(BusSession):
    """The gateway's Zenoh session: one publisher per sensor, and its liveliness token."""

    def __init__(self, out: ZenohOutput, streams: list[str]) -> None:
        super().__init__(out)
        self.streams = streams
        self._pubs: dict[str, Any] = {}
        self._seq: dict[str, int] = {}
        self.gateway_id = random.getrandbits(32)
        self._order = 0
        self.published: dict[str, int] = {}
        self.unpublished = 0  # chunks before the session was up (captured, not published)

    async def open(self, stop: asyncio.Event | None = None) -> bool:
        session = await self._open_session(
            stop, lambda: zenoh_config(self.out, RAW_DROP_WAIT_US, RAW_QUEUE_BATCHES)
        )
        if session is None:
            return False
        await asyncio.to_thread(self._declare, session)
        self.session = session
        self.last_error = None
        return True

    def _declare(self, s: zenoh.Session) -> None:
        for name in self.streams:
            self._pubs[name] = s.declare_publisher(
                self.keys.raw(name),
                encoding=zenoh.Encoding.APPLICATION_OCTET_STREAM,
                # dropped (after DROP_WAIT_US) rather than hold the links behind a slow router
                congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.DATA_HIGH,
                express=True,
            )
        self._token = s.liveliness().declare_token(self.keys.gateway(self.out.instance))

    def put(self, stream: str, t: float, direction: str, data: bytes) -> None:
        """Publish one chunk (loop thread); every chunk takes a seq, published or not."""
        seq = self._seq.get(stream, 0)
        self._seq[stream] = seq + 1
        order = self._order
        self._order = order + 1
        pub = self._pubs.get(stream)
        if pub is None or self._closing or self.session is None:
            self.unpublished += 1
            return
        try:
            pub.put(encode_raw(t, direction, seq, data, self.gateway_id, order))
            self.published[stream] = self.published.get(stream, 0) + 1
        except Exception as err:
            self.put_errors += 1
            self.last_error = f"put: {err}"

    def info(self) -> dict[str, object]:
        d = session_info(
            self.out,
            self.is_open,
            gateway_id=self.gateway_id,
            raw_published=dict(self.published),
            unpublished=self.unpublished,
            put_errors=self.put_errors,
            open_attempts=self.attempts,
            liveliness=self._token is not None,
            last_error=self.last_error,
        )
        add_session_ids(d, None if self._closing else self.session)
        return d

    def _declared(self) -> list[Any]:
        return list(self._pubs.values())

    def _forget(self) -> None:
        self._pubs.clear()


class Gateway(ServiceBase):
    """The running gateway (implements service.api.ServiceView; no poses)."""

    def __init__(self, cfg: FeedNavConfig, **started: Unpack[StartedFrom]) -> None:
        super().__init__(cfg, **started)
        self.bus = RawBus(cfg.output, [s.name for s in self.links.sensors])
        self.metrics_ = Metrics(self.health, FusionStats)

    # ---- ServiceView

    @property
    def ready(self) -> bool:
        return self._ready and self.bus.is_open and not self._stopping

    async def apply_config(self, new: FeedNavConfig) -> dict[str, Any]:
        """Persist ``new`` (atomic); everything a gateway runs takes effect at its restart."""
        sections, persisted = await self._persist(new)
        self._cfg = new
        return {
            "changed": sections,
            "applied": [],
            "restart_required": restart_needed(sections) or bool(sections),
            "persisted": persisted,
        }

    # ---- data path

    def _link_chunk(self, stream: str, direction: str, data: bytes, t: float) -> None:
        if self.capture is not None:
            self.capture.write(t, stream, direction, data)
        self.bus.put(stream, t, direction, data)

    def _samples(self, stream: str, samples: list[Any]) -> None:
        self._note_weather(stream, samples)

    # ---- health

    def _sensor_health(self, s: Sensor) -> SensorHealth:
        link = self.links.info(s.name)
        connected = bool(link.get("connected", False))
        age = link.get("last_sample_age_s")
        nominal = getattr(s, "rate_hz", None)
        problem = sensor_problem(s.kind, nominal, connected, age, link.get("last_error"))
        dropped = dict(link.get("bad_frames") or {})
        detail = link.get("detail") or {}
        if detail.get("udp_overflow"):
            dropped["udp_overflow"] = int(detail["udp_overflow"])
        return SensorHealth(
            name=s.name,
            kind=s.kind,
            body=getattr(s, "body", None),
            connected=connected,
            state=str(link.get("state", "stopped")),
            bytes_rx=int(link.get("bytes_rx") or 0),
            frames=int(link.get("frames") or 0),
            bad_frames=dropped,
            flagged=dict(link.get("flagged") or {}),
            last_sample_age=None if age is None else float(age),
            rate_hz=link.get("rate_hz"),
            nominal_rate_hz=nominal,
            reconnects=int(link.get("reconnects") or 0),
            ok=problem is None,
            problem=problem,
        )

    def health(self) -> Health:
        now = time.time()
        sensors = [self._sensor_health(s) for s in self.links.sensors]
        problems = [f"{s.name}: {s.problem}" for s in sensors if s.problem]
        if not self.bus.is_open:
            problems.append(f"zenoh: not connected ({self.bus.last_error or 'opening'})")
        return self._health(
            now,
            role="gateway",
            publishing=False,
            navigators=[],
            sensors=sensors,
            zenoh=self.bus.info(),
            problems=problems,
        )

    # ---- lifecycle

    async def start(self, stop: asyncio.Event) -> bool:
        cfg = self.running
        self._start_capture()
        self.http = HttpServer(self, cfg.rest)
        await self.http.start()
        opening = asyncio.create_task(self.bus.open(stop), name="zenoh-open")
        self._tasks.append(opening)
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(asyncio.shield(opening), OPEN_BEFORE_LINKS_S)
        if opening.done() and opening.exception() is not None:
            endpoints = ", ".join(cfg.output.listen) or "(no listen endpoint)"
            raise RuntimeError(
                f"Zenoh session did not open ({endpoints}): {opening.exception()}"
            ) from None
        await self.links.start()
        opened = await opening
        if not opened:
            return False
        self._ready = True
        return True

    async def shutdown(self) -> None:
        self._stopping = True
        await self.links.stop()
        await self._stop_tasks_and_outputs(self.bus.close)
