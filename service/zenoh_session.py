"""A Zenoh session as the service and the gateway open it: the configuration from
``ZenohOutput`` (mode, endpoints, lease, queues, credentials), the open with retries (a
client whose router is not up yet keeps trying, with capped backoff, until it connects or
the service stops; once connected Zenoh itself reconnects after a lost router, every 0.25 s
at first), the liveliness token, the ids for ``/health``, and the close (the token, then
everything declared, undeclared before the session closes). zenoh-python has no asyncio
API: ``open`` and ``close`` run in a worker thread. ``service.bus`` builds on it.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import random
from collections.abc import Callable
from typing import Any

import zenoh

from api_schema.config import ZenohOutput
from api_schema.keys import Keys
from service.settings import read_secret

log = logging.getLogger("feednav.bus")

DROP_WAIT_US = 4000
RECONNECT_RETRY = "{period_init_ms: 250, period_max_ms: 2000, period_increase_factor: 2}"


def zenoh_password(out: ZenohOutput) -> str | None:
    """The Zenoh password from ``password_env``, else the first line of ``password_file``."""
    return read_secret(os.environ, out.password_env, out.password_file)


def zenoh_config(
    out: ZenohOutput, drop_wait_us: int = DROP_WAIT_US, queue_batches: int | None = None
) -> zenoh.Config:
    """The session configuration for ``out`` (multicast scouting off unless asked).

    ``drop_wait_us``: how long a put may wait for room in a full transmit queue before its
    message is dropped; ``queue_batches``: that queue's size per priority (Zenoh's 2 when None).
    """
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(out.mode))
    conf.insert_json5("listen/endpoints", json.dumps(list(out.listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(out.connect)))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(out.multicast_scouting))
    # a pose is dropped (never queued behind older ones) only after this wait, so that a
    # starved transmit thread on a loaded host does not lose poses at once
    conf.insert_json5(
        "transport/link/tx/queue/congestion_control/drop/wait_before_drop", str(drop_wait_us)
    )
    if queue_batches is not None:
        for prio in ("real_time", "interactive_high", "interactive_low", "data_high", "data"):
            conf.insert_json5(f"transport/link/tx/queue/size/{prio}", str(queue_batches))
    # silent this long, this session is gone for the others (its liveliness tokens with it)
    conf.insert_json5("transport/link/tx/lease", str(int(out.lease_ms)))
    if out.username:
        conf.insert_json5(
            "transport/auth/usrpwd",
            json.dumps({"user": out.username, "password": zenoh_password(out) or ""}),
        )
    # we retry open() ourselves; inside one attempt do not wait forever
    if out.mode == "client":
        conf.insert_json5("connect/timeout_ms", "2000")
        # a lost router is retried by Zenoh itself: soon, then every 2 s at most
        conf.insert_json5("connect/retry", RECONNECT_RETRY)
    return conf


async def open_session(
    out: ZenohOutput,
    stop: asyncio.Event | None,
    on_error: Callable[[str], None],
    make_config: Callable[[], zenoh.Config] | None = None,
    on_attempt: Callable[[], None] | None = None,
) -> zenoh.Session | None:
    """Open a session for ``out``, retrying a client's router with capped backoff; None when
    ``stop`` came first. A peer's failure (e.g. its listen port is taken) is raised."""
    delay = 0.25
    make = make_config if make_config is not None else lambda: zenoh_config(out)
    while True:
        if on_attempt is not None:
            on_attempt()
        try:
            return await asyncio.to_thread(zenoh.open, make())
        except Exception as err:
            on_error(str(err))
            if out.mode != "client":
                raise
            log.warning("zenoh: cannot connect yet (%s); retrying in %.1f s", err, delay)
            if stop is None:
                await asyncio.sleep(delay)
            else:
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(stop.wait(), delay)
                if stop.is_set():
                    return None
            delay = min(5.0, delay * 2) * (0.8 + 0.4 * random.random())


def session_info(out: ZenohOutput, is_open: bool, **fields: object) -> dict[str, object]:
    """A bus's ``info()`` for /health: ``out``'s endpoints, then ``fields``."""
    return {
        "mode": out.mode,
        "open": is_open,
        "listen": list(out.listen),
        "connect": list(out.connect),
        "key_prefix": out.key_prefix,
        **fields,
    }


def add_session_ids(d: dict[str, object], s: zenoh.Session | None) -> None:
    """Add an open session's own id and its routers' and peers' counts to ``d``."""
    if s is None:
        return
    try:
        d["zid"] = str(s.info.zid())
        d["routers"] = len(s.info.routers_zid())
        d["peers"] = len(s.info.peers_zid())
    except Exception as err:
        d["last_error"] = str(err)


async def close_session(s: zenoh.Session, declared: list[Any], forget: Callable[[], None]) -> None:
    """In a worker thread: undeclare ``declared`` (None entries skipped, errors ignored),
    ``forget`` them, close ``s``."""

    def _close() -> None:
        for obj in declared:
            if obj is not None:
                with contextlib.suppress(Exception):
                    obj.undeclare()
        forget()
        s.close()  # type: ignore[no-untyped-call]

    await asyncio.to_thread(_close)


class BusSession:
    """What ``ZenohBus`` and the gateway's ``RawBus`` share: the session with its liveliness
    token, the open attempts and the last error, and the close (the token, then what
    ``_declared`` names, undeclared)."""

    def __init__(self, out: ZenohOutput) -> None:
        self.out = out
        self.keys = Keys(out.key_prefix)
        self.session: zenoh.Session | None = None
        self._token: Any = None
        self._closing = False
        self.attempts = 0
        self.put_errors = 0
        self.last_error: str | None = None

    @property
    def is_open(self) -> bool:
        return self.session is not None and not self._closing

    async def _open_session(
        self, stop: asyncio.Event | None, make_config: Callable[[], zenoh.Config] | None = None
    ) -> zenoh.Session | None:
        """``open_session`` for ``out``, counting the attempts and keeping the last error."""

        def error(msg: str) -> None:
            self.last_error = msg

        def attempt() -> None:
            self.attempts += 1

        return await open_session(self.out, stop, error, make_config, attempt)

    def _declared(self) -> list[Any]:
        """What ``close`` undeclares after the liveliness token."""
        return []

    def _forget(self) -> None:
        """Drop the references to what ``_declared`` named (at close, once undeclared)."""

    async def close(self) -> None:
        """Undeclare everything, then close the session."""
        self._closing = True
        s, self.session = self.session, None
        if s is None:
            return

        def forget() -> None:
            self._token = None
            self._forget()

        await close_session(s, [self._token, *self._declared()], forget)
