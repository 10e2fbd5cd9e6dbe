"""Zenoh: pose publishers and queryables, health, liveliness, the actuator subscription.

zenoh-python has no asyncio API: ``open`` and ``close`` run in a worker thread; callbacks
run on Zenoh's threads and only hand their data to the event loop
(``call_soon_threadsafe``); queries are answered on the loop and finalised with
``with query:``; everything is undeclared before the session closes. A client whose router
is not up yet keeps retrying (capped backoff) until it connects or the service stops.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import random
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from api_schema.config import ZenohOutput
from api_schema.keys import Keys

log = logging.getLogger("feednav.bus")

ActuatorBytes = Callable[[bytes, float], None]
DROP_WAIT_US = 4000


def zenoh_password(out: ZenohOutput) -> str | None:
    """The Zenoh password from ``password_env``, else the first line of ``password_file``."""
    v = os.environ.get(out.password_env, "").strip()
    if v:
        return v
    if out.password_file:
        try:
            lines = Path(out.password_file).read_text(encoding="utf-8").splitlines()
        except OSError:
            return None
        return lines[0].strip() if lines else None
    return None


def zenoh_config(out: ZenohOutput) -> zenoh.Config:
    """The session configuration for ``out`` (multicast scouting off unless asked)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(out.mode))
    conf.insert_json5("listen/endpoints", json.dumps(list(out.listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(out.connect)))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(out.multicast_scouting))
    # a pose is dropped (never queued behind older ones) only after this wait, so that a
    # starved transmit thread on a loaded host does not lose poses at once
    conf.insert_json5(
        "transport/link/tx/queue/congestion_control/drop/wait_before_drop", str(DROP_WAIT_US)
    )
    if out.username:
        conf.insert_json5(
            "transport/auth/usrpwd",
            json.dumps({"user": out.username, "password": zenoh_password(out) or ""}),
        )
    # we retry open() ourselves; inside one attempt do not wait forever
    if out.mode == "client":
        conf.insert_json5("connect/timeout_ms", "2000")
    return conf


class ZenohBus:
    """One Zenoh session with FeedNav's declarations."""

    def __init__(
        self,
        out: ZenohOutput,
        on_actuators: ActuatorBytes | None = None,
        bodies: tuple[str, ...] = ("cabin", "stewart"),
    ) -> None:
        self.out = out
        self.keys = Keys(out.key_prefix)
        self.bodies = bodies
        self.on_actuators = on_actuators
        self.session: zenoh.Session | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._publishers: dict[str, Any] = {}
        self._health_pub: Any = None
        self._queryables: list[Any] = []
        self._subscriber: Any = None
        self._token: Any = None
        self._last: dict[str, bytes] = {}
        self._closing = False
        self._lock = threading.Lock()
        self.attempts = 0
        self.last_error: str | None = None
        self.published: dict[str, int] = {b: 0 for b in bodies}
        self.health_published = 0
        self.queries = 0
        self.actuator_msgs = 0
        self.put_errors = 0
        self.opened_at: float | None = None

    @property
    def is_open(self) -> bool:
        return self.session is not None and not self._closing

    async def open(self, stop: asyncio.Event | None = None) -> bool:
        """Open the session (retrying in client mode) and declare everything.

        Returns False when ``stop`` was set before a session could be opened. In peer mode
        a failure (e.g. the listen port is taken) is raised at once.
        """
        self._loop = asyncio.get_running_loop()
        delay = 0.25
        while True:
            self.attempts += 1
            try:
                session = await asyncio.to_thread(zenoh.open, zenoh_config(self.out))
                break
            except Exception as err:
                self.last_error = str(err)
                if self.out.mode != "client":
                    raise
                log.warning("zenoh: cannot connect yet (%s); retrying in %.1f s", err, delay)
                if stop is None:
                    await asyncio.sleep(delay)
                else:
                    with contextlib.suppress(TimeoutError):
                        await asyncio.wait_for(stop.wait(), delay)
                    if stop.is_set():
                        return False
                delay = min(5.0, delay * 2) * (0.8 + 0.4 * random.random())
        self.session = session
        self.last_error = None
        await asyncio.to_thread(self._declare, session)
        self.opened_at = time.time()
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

    # ---- callbacks (Zenoh threads): hand over to the loop, nothing else ----

    def _to_loop(self, fn: Callable[..., None], *args: Any) -> None:
        loop = self._loop
        if loop is None or self._closing:
            return
        with contextlib.suppress(RuntimeError):  # loop already closed
            loop.call_soon_threadsafe(fn, *args)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        self._to_loop(self._actuators_on_loop, sample.payload.to_bytes(), time.time())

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

    def publish_pose(self, body: str, payload: bytes) -> None:
        self._last[body] = payload
        pub = self._publishers.get(body)
        if pub is None or self._closing:
            return
        try:
            pub.put(payload)
            self.published[body] = self.published.get(body, 0) + 1
        except Exception as err:
            self.put_errors += 1
            self.last_error = f"put: {err}"

    def publish_health(self, payload: bytes) -> None:
        self._last["health"] = payload
        if self._health_pub is None or self._closing:
            return
        try:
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
        d: dict[str, object] = {
            "mode": self.out.mode,
            "open": self.is_open,
            "listen": list(self.out.listen),
            "connect": list(self.out.connect),
            "key_prefix": self.out.key_prefix,
            "published": dict(self.published),
            "health_published": self.health_published,
            "queries": self.queries,
            "actuator_messages": self.actuator_msgs,
            "put_errors": self.put_errors,
            "open_attempts": self.attempts,
            "liveliness": self._token is not None,
            "last_error": self.last_error,
        }
        if s is not None and not self._closing:
            try:
                d["zid"] = str(s.info.zid())
                d["routers"] = len(s.info.routers_zid())
                d["peers"] = len(s.info.peers_zid())
            except Exception as err:
                d["last_error"] = str(err)
        return d

    async def close(self) -> None:
        """Undeclare everything, then close the session."""
        self._closing = True
        s, self.session = self.session, None
        if s is None:
            return

        def _close() -> None:
            for obj in [
                self._token,
                self._subscriber,
                *self._queryables,
                self._health_pub,
                *self._publishers.values(),
            ]:
                if obj is not None:
                    with contextlib.suppress(Exception):
                        obj.undeclare()
            self._token = None
            self._subscriber = None
            self._queryables.clear()
            self._publishers.clear()
            self._health_pub = None
            s.close()  # type: ignore[no-untyped-call]

        await asyncio.to_thread(_close)
