"""Zenoh: pose publishers and queryables, health, liveliness, the actuator subscription,
the raw sensor chunks of a gateway (``zenoh:`` transports), and a failover pair's view.

zenoh-python has no asyncio API: ``open`` and ``close`` run in a worker thread; callbacks
run on Zenoh's threads and only hand their data to the event loop
(``call_soon_threadsafe``; raw chunks in batches); queries are answered on the loop and
finalised with ``with query:``; everything is undeclared before the session closes. A client
whose router is not up yet keeps retrying (capped backoff) until it connects or the service
stops; once connected, Zenoh itself reconnects after a lost router (every 0.25 s at first).

In a failover pair (``output.role`` primary or standby) every instance declares the same
publishers, but ``publishing`` (set by ``service.failover``) lets only the active one put
poses; the others watch the pose and health keys, and answer a ``get`` with what the active
one last published.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import zenoh

from api_schema.config import ZenohOutput
from api_schema.raw import RawChunk, decode_raw
from service.rawinput import RawSink, Resequencer
from service.zenoh_session import BusSession, add_session_ids, session_info

log = logging.getLogger("feednav.bus")

ActuatorBytes = Callable[[bytes, float], None]
LivelinessSink = Callable[[str, bool, float], None]  # (key, present, monotonic time)


class RawBatcher:
    """Raw chunks from Zenoh's threads to the loop: one wake-up per batch, order kept."""

    def __init__(self, sink: RawSink) -> None:
        self.sink = sink
        self.loop: asyncio.AbstractEventLoop | None = None
        self._q: deque[tuple[str, RawChunk, float]] = deque()
        self._pending = False

    def push(self, stream: str, chunk: RawChunk, t_local: float) -> None:  # Zenoh thread
        self._q.append((stream, chunk, t_local))
        if not self._pending and self.loop is not None:
            self._pending = True
            with contextlib.suppress(RuntimeError):
                self.loop.call_soon_threadsafe(self._drain)

    def _drain(self) -> None:  # loop
        self._pending = False
        q = self._q
        while q:
            stream, chunk, t = q.popleft()
            self.sink(stream, chunk, t)


class ZenohBus(BusSession):
    """One Zenoh session with FeedNav's declarations."""

    def __init__(
        self,
        out: ZenohOutput,
        on_actuators: ActuatorBytes | None = None,
        bodies: tuple[str, ...] = ("cabin", "stewart"),
        *,
        raw_inputs: dict[str, str] | None = None,
        on_raw: RawSink | None = None,
        on_liveliness: LivelinessSink | None = None,
        on_link_lost: Callable[[float], None] | None = None,
    ) -> None:
        super().__init__(out)
        self.bodies = bodies
        self.on_actuators = on_actuators
        self.paired = out.role != "single"
        # single: always; a pair's instance: while service.failover says it is the active one
        self.publishing = not self.paired
        # a pair's instance that did not run for longer than its lease (SIGSTOP, a hung host)
        # may have lost its session at the router, perhaps its seat: service.failover ticks
        # ``heartbeat``, and a pose put after such a gap (``frozen``) stops the publishing
        # (``frozen_at``): the failover holds the poses until the transport's end had time
        # to be heard (``_on_transport``), then publishes again if it was not
        self.heartbeat: tuple[float, float] | None = None  # (monotonic, process CPU) s
        self.freeze_s = out.lease_ms / 1000.0
        self.frozen_at: float | None = None
        self.raw_inputs = dict(raw_inputs or {})  # key -> stream
        self.reseq: Resequencer | None = None
        self._raw: RawBatcher | None = None
        self._expire_handle: asyncio.TimerHandle | None = None
        if on_raw is not None and self.raw_inputs:
            sink = on_raw

            def wanted(stream: str, chunk: RawChunk, t: float) -> None:
                if stream:
                    sink(stream, chunk, t)

            self.reseq = Resequencer(wanted)
            self._raw = RawBatcher(self._resequence)
        self.raw_bad = 0
        self.on_liveliness = on_liveliness
        # a pair's instance whose last router went (its transport closed: the router dropped
        # the session, or went itself): its tokens are gone there, the seat perhaps with them
        self.on_link_lost = on_link_lost
        self._routers: set[str] = set()  # the routers this session has a transport to
        self.link_losses = 0
        self.own_key = self.keys.liveliness(out.instance)
        self.gateways: set[str] = set()
        # a pair's view of the pose and health keys: the last payload another instance put
        self.seen: dict[str, bytes] = {}
        self.seen_t: dict[str, float] = {}
        self.seen_instance: dict[str, str] = {}
        self.foreign_while_publishing = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._publishers: dict[str, Any] = {}
        self._health_pub: Any = None
        self._instance_health_pub: Any = None
        self._queryables: list[Any] = []
        self._subscriber: Any = None
        self._subscribers: list[Any] = []
        self._last: dict[str, bytes] = {}
        self._lock = threading.Lock()
        self.published: dict[str, int] = {b: 0 for b in bodies}
        self.health_published = 0
        self.queries = 0
        self.actuator_msgs = 0

    async def open(self, stop: asyncio.Event | None = None) -> bool:
        """Open the session (retrying in client mode) and declare everything.

        Returns False when ``stop`` was set before a session could be opened. In peer mode
        a failure (e.g. the listen port is taken) is raised at once.
        """
        self._loop = asyncio.get_running_loop()
        if self._raw is not None:
            self._raw.loop = self._loop
        session = await self._open_session(stop)
        if session is None:
            return False
        self.session = session
        self.last_error = None
        await asyncio.to_thread(self._declare, session)
        return True

    def _declare(self, s: zenoh.Session) -> None:
        for body in self.bodies:
            key = self.keys.pose(body)
            self._publishers[body] = s.declare_publisher(
                key,
                encoding=zenoh.Encoding.APPLICATION_JSON,
                congestion_control=zenoh.CongestionControl.DROP,
                express=True,
            )
            self._queryables.append(
                s.declare_queryable(key, self._query_callback(body, key), complete=True)
            )
        self._health_pub = s.declare_publisher(
            self.keys.health,
            encoding=zenoh.Encoding.APPLICATION_JSON,
            congestion_control=zenoh.CongestionControl.DROP,
        )
        self._queryables.append(
            s.declare_queryable(self.keys.health, self._query_callback("health", self.keys.health))
        )
        self._subscriber = s.declare_subscriber(self.keys.actuators, self._on_sample)
        # the keys under <prefix>/raw/ through one subscriber to all of them, so that the
        # gateways' order counters have no gaps from sensors this instance does not read;
        # any other key alone, its chunks taken in arrival order
        head = self.keys.raw("")
        under = {k: v for k, v in self.raw_inputs.items() if k.startswith(head)}
        if under:
            self._subscribers.append(
                s.declare_subscriber(self.keys.raw_all, self._raw_callback(under, True))
            )
        for key, stream in self.raw_inputs.items():
            if key not in under:
                cb = self._raw_callback({key: stream}, False)
                self._subscribers.append(s.declare_subscriber(key, cb))
        live = s.liveliness()
        if self.raw_inputs:
            self._subscribers.append(
                live.declare_subscriber(self.keys.gateway_all, self._on_gateway, history=True)
            )
        if self.paired:
            for body in self.bodies:
                self._subscribers.append(
                    s.declare_subscriber(self.keys.pose(body), self._seen_callback(body))
                )
            self._subscribers.append(
                s.declare_subscriber(self.keys.health, self._seen_callback("health"))
            )
            self._instance_health_pub = s.declare_publisher(
                self.keys.instance_health(self.out.instance),
                encoding=zenoh.Encoding.APPLICATION_JSON,
                congestion_control=zenoh.CongestionControl.DROP,
            )
            for key in (self.own_key, self.keys.publisher_all):
                self._subscribers.append(live.declare_subscriber(key, self._on_token, history=True))
            self._subscribers.append(
                s.info.declare_transport_events_listener(self._on_transport, history=True)
            )

    # ---- callbacks (Zenoh threads): hand over to the loop, nothing else ----

    def _to_loop(self, fn: Callable[..., None], *args: Any) -> None:
        loop = self._loop
        if loop is None or self._closing:
            return
        with contextlib.suppress(RuntimeError):  # loop already closed
            loop.call_soon_threadsafe(fn, *args)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        self._to_loop(self._actuators_on_loop, sample.payload.to_bytes(), time.time())

    def _raw_callback(
        self, streams: dict[str, str], ordered: bool
    ) -> Callable[[zenoh.Sample], None]:
        """Chunks of ``streams`` (key -> stream); keys not in it ("") only keep the order."""
        batcher = self._raw
        assert batcher is not None

        def cb(sample: zenoh.Sample) -> None:
            if self._closing:
                return
            now = time.time()
            stream = streams.get(str(sample.key_expr), "")
            payload = sample.payload.to_bytes()
            chunk = decode_raw(payload)
            if chunk is None:
                if not stream:
                    return
                # not a gateway's chunk: any other publisher's payload is one chunk, now
                self.raw_bad += 1
                chunk = RawChunk(now, "rx", -1, bytes(payload))
            elif not ordered:
                chunk = chunk._replace(gateway=-1)
            batcher.push(stream, chunk, now)

        return cb

    def _resequence(self, stream: str, chunk: RawChunk, t_local: float) -> None:  # loop
        rs = self.reseq
        assert rs is not None
        rs.feed(stream, chunk, t_local)  # (stream "": another sensor's, for the order only)
        due = rs.deadline()
        if due is not None and self._expire_handle is None and self._loop is not None:
            self._expire_handle = self._loop.call_later(max(0.0, due - time.time()), self._expire)

    def _expire(self) -> None:  # loop
        self._expire_handle = None
        rs = self.reseq
        if rs is None:
            return
        rs.expire(time.time())
        due = rs.deadline()
        if due is not None and self._loop is not None:
            self._expire_handle = self._loop.call_later(max(0.001, due - time.time()), self._expire)

    def _on_gateway(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        if sample.kind == zenoh.SampleKind.PUT:
            self.gateways.add(name)
        else:
            self.gateways.discard(name)

    def _on_token(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        present = sample.kind == zenoh.SampleKind.PUT
        if key == self.own_key and not present:
            # our own token gone through the router: disconnected; stop at once, from this
            # thread (the loop may be busy); service.failover yields the seat properly
            self.publishing = False
        if self.on_liveliness is not None:
            self._to_loop(self.on_liveliness, key, present, time.monotonic())

    def _on_transport(self, ev: zenoh.TransportEvent) -> None:
        tr = ev.transport
        if tr.whatami != zenoh.WhatAmI.ROUTER:
            return
        zid = str(tr.zid)
        if ev.kind == zenoh.SampleKind.PUT:
            self._routers.add(zid)
            return
        self._routers.discard(zid)
        if self._routers or self._closing:
            return
        # the last router gone: so are our tokens at its side, and after a reconnection our
        # poses would reach subscribers before we hear whether the standby took the seat
        # (a host starved of CPU past the lease: the router drops the session while this
        # process, running slowly, never missed its own lease); stop at once, from this
        # thread, and let service.failover yield and rejoin
        self.publishing = False
        self.link_losses += 1
        if self.on_link_lost is not None:
            self._to_loop(self.on_link_lost, time.monotonic())

    def _seen_callback(self, name: str) -> Callable[[zenoh.Sample], None]:
        def cb(sample: zenoh.Sample) -> None:
            payload = sample.payload.to_bytes()
            try:
                d = json.loads(payload)
                inst = d.get("instance")
                t = float(d.get("t"))
            except (ValueError, TypeError, AttributeError):
                return
            if inst == self.out.instance:
                return
            self.seen[name] = payload
            self.seen_t[name] = t
            if isinstance(inst, str):
                self.seen_instance[name] = inst
            if self.publishing:
                self.foreign_while_publishing += 1

        return cb

    def _query_callback(self, name: str, key: str) -> Callable[[zenoh.Query], None]:
        def cb(query: zenoh.Query) -> None:
            self._to_loop(self._answer, name, key, query)

        return cb

    # ---- on the loop ----

    def _actuators_on_loop(self, data: bytes, t: float) -> None:
        self.actuator_msgs += 1
        if self.on_actuators is not None:
            self.on_actuators(data, t)

    def _answer(self, name: str, key: str, query: zenoh.Query) -> None:
        with query:
            self.queries += 1
            if self._closing:
                return
            payload = self._last.get(name)
            if not self.publishing and name in self.seen:
                payload = self.seen[name]  # the publishing instance's, as subscribers got it
            try:
                if payload is None:
                    query.reply_err(
                        json.dumps({"error": f"no {name} yet"}).encode(),
                        encoding=zenoh.Encoding.APPLICATION_JSON,
                    )
                else:
                    query.reply(key, payload, encoding=zenoh.Encoding.APPLICATION_JSON)
            except Exception as err:  # the querier may be gone
                self.last_error = f"reply: {err}"

    def remember_pose(self, body: str, payload: bytes) -> None:
        """The last pose of ``body`` for queries, not put."""
        self._last[body] = payload

    def publish_pose(self, body: str, payload: bytes) -> None:
        self._last[body] = payload
        pub = self._publishers.get(body)
        if pub is None or self._closing or not self.publishing:
            return
        now = time.monotonic()
        if self.frozen(now):
            self.publishing, self.frozen_at = False, now
            return
        try:
            pub.put(payload)
            self.published[body] = self.published.get(body, 0) + 1
        except Exception as err:
            self.put_errors += 1
            self.last_error = f"put: {err}"

    def publisher_tokens(self, timeout_s: float) -> list[str] | None:
        """The publisher tokens as the router holds them: a liveliness get (blocking: call it
        from a worker thread); None when it did not complete within ``timeout_s``."""
        s = self.session
        if s is None or self._closing:
            return None
        t0 = time.monotonic()
        try:
            replies = list(s.liveliness().get(self.keys.publisher_all, timeout=timeout_s))
        except Exception as err:
            self.last_error = f"liveliness get: {err}"
            return None
        if time.monotonic() - t0 >= timeout_s - 0.05:
            return None  # (ended by the timeout, not by the router's final reply)
        return [str(r.ok.key_expr) for r in replies if r.ok is not None]

    def linked(self) -> bool:
        """Whether the session has a router or a peer now (its transports, not its tokens)."""
        s = self.session
        if s is None or self._closing:
            return False
        try:
            return bool(s.info.routers_zid()) or bool(s.info.peers_zid())
        except Exception:
            return False

    def frozen(self, now: float) -> bool:
        """Whether the process did not run since the last heartbeat for longer than the
        lease: the wall time past ``freeze_s`` with under half of it in CPU (a loop held
        by a long computation keeps its Zenoh threads, and its session, alive)."""
        hb = self.heartbeat
        if hb is None or now - hb[0] <= self.freeze_s:
            return False
        return time.process_time() - hb[1] < 0.5 * (now - hb[0])

    def publish_health(self, payload: bytes) -> None:
        self._last["health"] = payload
        if self._health_pub is None or self._closing:
            return
        try:
            own = self._instance_health_pub
            if own is not None:
                own.put(payload)
            if not self.publishing:
                return
            self._health_pub.put(payload)
            self.health_published += 1
        except Exception as err:
            self.put_errors += 1
            self.last_error = f"put: {err}"

    async def set_ready(self, ready: bool, instance: str) -> None:
        """Hold the liveliness token while ready."""
        s = self.session
        if s is None or self._closing:
            return
        if ready and self._token is None:
            key = self.keys.liveliness(instance)
            self._token = await asyncio.to_thread(lambda: s.liveliness().declare_token(key))
        elif not ready and self._token is not None:
            tok, self._token = self._token, None
            await asyncio.to_thread(tok.undeclare)

    def info(self) -> dict[str, object]:
        s = self.session
        d = session_info(
            self.out,
            self.is_open,
            published=dict(self.published),
            health_published=self.health_published,
            queries=self.queries,
            actuator_messages=self.actuator_msgs,
            put_errors=self.put_errors,
            open_attempts=self.attempts,
            liveliness=self._token is not None,
            last_error=self.last_error,
            publishing=self.publishing,
        )
        if self.raw_inputs:
            d["raw_inputs"] = len(self.raw_inputs)
            d["raw_not_from_gateway"] = self.raw_bad
            if self.reseq is not None:
                d["raw_order"] = self.reseq.as_dict()
            d["gateways"] = sorted(self.gateways)
        if self.paired:
            d["seen_publishers"] = dict(self.seen_instance)
            d["foreign_poses_while_publishing"] = self.foreign_while_publishing
        add_session_ids(d, None if self._closing else s)
        return d

    def _declared(self) -> list[Any]:
        return [
            self._subscriber,
            *self._subscribers,
            *self._queryables,
            self._health_pub,
            self._instance_health_pub,
            *self._publishers.values(),
        ]

    def _forget(self) -> None:
        self._subscriber = None
        self._subscribers.clear()
        self._instance_health_pub = None
        self._queryables.clear()
        self._publishers.clear()
        self._health_pub = None
