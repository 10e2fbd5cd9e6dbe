"""The operator page and its live stream: GET /, GET /static/..., GET /stream (SSE).

Each tick the stream sends the service's newest snapshot to every client; nothing is queued.
A client that reads slowly simply skips ticks (its send waits on TCP flow control, and the
next send is whatever is newest then), so a forgotten tab costs one socket and a bounded
buffer. The snapshot is encoded at most once per tick however many clients there are, the
configuration is sent once per connection and again only when it changes, and the number of
concurrent streams is capped (503 with Retry-After beyond it; the page retries by itself).

The snapshot is ``{"t": UTC s, "poses": {"cabin": Pose json | None, "stewart": ...},
"health": Health json, "config": config json (redacted again here), "history": optional}``.
``history``, when given, is ``{"cabin": [Pose json, ...], "stewart": [...]}`` (oldest first,
a few minutes at most); the page uses it to fill its plots when it (re)connects.

Events: ``event: config`` (the configuration; again whenever it changes), ``event: history``
(once, when the stream starts), then unnamed events with ``id: <tick>`` whose data is the
snapshot without config and history, and ``event: bye`` when the server closes the stream.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import re
import time
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse, JSONResponse, Response, StreamingResponse
from starlette.types import Receive, Scope, Send

log = logging.getLogger(__name__)

STATIC_DIR = Path(__file__).with_name("static")
MIN_RATE_HZ = 0.2
MAX_RATE_HZ = 10.0
RETRY_MS = 1000
_SECRET_KEY = re.compile(r"(^|_)(api_key|secret|password|passwd|token|credentials?)$", re.I)
_MEDIA_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".svg": "image/svg+xml",
    ".png": "image/png",
    ".txt": "text/plain; charset=utf-8",
    ".json": "application/json",
}
_NO_CACHE = {"Cache-Control": "no-cache"}

Snapshot = Callable[[], dict[str, Any]]


def redact(value: Any) -> Any:
    """Return ``value`` with every secret-looking entry replaced by a mask (None stays None)."""
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for k, v in value.items():
            if isinstance(k, str) and _SECRET_KEY.search(k) and v not in (None, ""):
                out[k] = "********"
            else:
                out[k] = redact(v)
        return out
    if isinstance(value, list | tuple):
        return [redact(v) for v in value]
    return value


def _finite(value: Any) -> Any:
    """Replace NaN and infinities (which JSON.parse refuses) by None, recursively."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def _jsonable(obj: Any) -> Any:
    dump = getattr(obj, "model_dump", None)
    if callable(dump):
        return dump(mode="json")
    if isinstance(obj, set | frozenset):
        return sorted(obj, key=str)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def to_json(value: Any) -> str:
    """Compact JSON that browsers accept: NaN/inf become null, pydantic models are dumped."""
    try:
        return json.dumps(value, separators=(",", ":"), allow_nan=False, default=_jsonable)
    except ValueError:
        return json.dumps(
            _finite(json.loads(json.dumps(value, default=_jsonable))), separators=(",", ":")
        )


class _Encoder:
    """The newest snapshot, encoded once per tick and shared by all streams.

    The configuration and the history are split off: they are large and change rarely (or
    matter only to a page that just connected), so they are encoded only when asked for.
    """

    def __init__(self, snapshot: Snapshot, period_s: float) -> None:
        self._snapshot = snapshot
        self._period_s = period_s
        self._t0 = time.monotonic()
        self._tick = -1
        self._data: str | None = None
        self._config_raw: Any = None
        self._config: tuple[int, str | None] = (-1, None)
        self._history_raw: Any = None
        self._history: tuple[int, str | None] = (-1, None)
        self.failures = 0

    def current(self) -> tuple[int, str | None]:
        """Return (tick, snapshot JSON without config and history) for the current tick."""
        tick = int((time.monotonic() - self._t0) / self._period_s)
        if tick != self._tick:
            self._tick = tick
            try:
                snap = dict(self._snapshot())
                self._config_raw = snap.pop("config", None)
                self._history_raw = snap.pop("history", None)
                snap["seq"] = tick
                self._data = to_json(snap)
            except Exception:
                self.failures += 1
                if self.failures == 1 or self.failures % 100 == 0:
                    log.exception("snapshot for the stream failed (%d times)", self.failures)
                self._data = None
        return tick, self._data

    def config(self) -> str | None:
        """The redacted configuration of the current tick, as JSON (None: not given)."""
        if self._config[0] != self._tick:
            raw = self._config_raw
            self._config = (self._tick, None if raw is None else to_json(redact(raw)))
        return self._config[1]

    def history(self) -> str | None:
        """The history of the current tick, as JSON (None: not given)."""
        if self._history[0] != self._tick:
            raw = self._history_raw
            self._history = (self._tick, None if raw is None else to_json(raw))
        return self._history[1]

    def next_tick_at(self, tick: int) -> float:
        """Monotonic time just after tick ``tick + 1`` starts."""
        return self._t0 + (tick + 1) * self._period_s + 0.001


class _EventStream(StreamingResponse):
    """An SSE response that reports its end however it ends (even before it started)."""

    def __init__(self, events: AsyncIterator[str], ended: Callable[[], None]) -> None:
        super().__init__(
            events,
            media_type="text/event-stream",
            headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"},
        )
        self._ended: Callable[[], None] | None = ended

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            await super().__call__(scope, receive, send)
        finally:
            ended, self._ended = self._ended, None
            if ended is not None:
                ended()


class StreamRouter(APIRouter):
    """The router of the page; ``close_streams()`` ends every open stream (call on shutdown)."""

    def __init__(self, snapshot: Snapshot, rate_hz: float, max_streams: int) -> None:
        super().__init__()
        self.rate_hz = min(max(rate_hz, MIN_RATE_HZ), MAX_RATE_HZ)
        self.period_s = 1.0 / self.rate_hz
        self.max_streams = max_streams
        self.active_streams = 0
        self.events_sent = 0
        self.refused = 0
        self._encoder = _Encoder(snapshot, self.period_s)
        self._closed = False
        # the event that wakes sleeping streams, made on the loop that serves them
        self._wake: tuple[asyncio.AbstractEventLoop, asyncio.Event] | None = None
        self.add_api_route("/", self._page, methods=["GET"], include_in_schema=False)
        self.add_api_route(
            "/static/{name:path}", self._static, methods=["GET"], include_in_schema=False
        )
        self.add_api_route(
            "/stream",
            self._stream,
            methods=["GET"],
            summary="Live snapshots for the operator page (Server-Sent Events)",
            response_class=StreamingResponse,
        )

    def close_streams(self) -> None:
        """End all open streams now and refuse new ones (the server is going down).

        Safe to call from any thread.
        """
        self._closed = True
        if self._wake is None:
            return
        loop, event = self._wake
        try:
            running: asyncio.AbstractEventLoop | None = asyncio.get_running_loop()
        except RuntimeError:
            running = None
        if loop is running:
            event.set()
        elif not loop.is_closed():
            loop.call_soon_threadsafe(event.set)

    def _event(self) -> asyncio.Event:
        loop = asyncio.get_running_loop()
        if self._wake is None or self._wake[0] is not loop:
            self._wake = (loop, asyncio.Event())
        return self._wake[1]

    async def _page(self) -> Response:
        return FileResponse(STATIC_DIR / "index.html", headers=_NO_CACHE)

    async def _static(self, name: str) -> Response:
        root = STATIC_DIR.resolve()
        path = (root / name).resolve()
        if not path.is_relative_to(root) or not path.is_file():
            return JSONResponse({"detail": "Not Found"}, status_code=404)
        media = _MEDIA_TYPES.get(path.suffix.lower(), "application/octet-stream")
        return FileResponse(path, media_type=media, headers=_NO_CACHE)

    async def _stream(self, request: Request) -> Response:
        if self._closed or self.active_streams >= self.max_streams:
            self.refused += 1
            return JSONResponse(
                {"detail": f"too many live streams (at most {self.max_streams})"},
                status_code=503,
                headers={"Retry-After": "5"},
            )
        self.active_streams += 1
        return _EventStream(self._events(), self._stream_ended)

    def _stream_ended(self) -> None:
        self.active_streams -= 1

    async def _events(self) -> AsyncIterator[str]:
        yield f"retry: {RETRY_MS}\n: feednav stream, {self.rate_hz:g} updates/s\n\n"
        sent_config: str | None = None
        last_tick = -1
        wake = self._event()
        while not self._closed:
            tick, data = self._encoder.current()
            config = self._encoder.config()
            if config is not None and config != sent_config:
                sent_config = config
                yield f"event: config\ndata: {config}\n\n"
            if last_tick < 0 and data is not None:
                history = self._encoder.history()
                if history is not None:
                    yield f"event: history\ndata: {history}\n\n"
            if data is not None and tick != last_tick:
                last_tick = tick
                self.events_sent += 1
                yield f"id: {tick}\ndata: {data}\n\n"
            # Wake at the next tick; never catch up: a client that was slow skips ticks.
            delay = self._encoder.next_tick_at(tick) - time.monotonic()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(wake.wait(), max(delay, 0.0))
        yield "event: bye\ndata: {}\n\n"


def make_router(snapshot: Snapshot, rate_hz: float, max_streams: int = 16) -> StreamRouter:
    """Serve the operator page, its static files and the SSE stream of ``snapshot()``.

    ``rate_hz`` is clamped to 0.2-10 updates a second. ``snapshot()`` is called at most once
    per tick, on the event loop, so it must be quick and must not block.
    """
    return StreamRouter(snapshot, rate_hz, max_streams)
