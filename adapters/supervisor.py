"""Keep one sensor connected: connect, read, decode, reconnect with capped backoff and jitter.

API (used by the service)::

    sup = SensorSupervisor(name, transport_url, decoder, on_samples, on_chunk, nominal_rate_hz)
    await sup.start()          # returns at once; the supervisor runs in its own task
    state = sup.snapshot()     # SupervisorState (a dataclass; .as_dict() for JSON)
    await sup.close()          # stops reading, closes the link; state becomes "stopped"

- ``decoder``: any adapters decoder (``feed(data, t_rx) -> list[sample]`` and ``stats``),
  or a :class:`adapters.geocom_driver.GeoComDriver` for total stations: the supervisor then runs
  ``driver.run(link.reader, link.writer)`` on each connection instead of feeding bytes (its
  ``on_samples``/``on_chunk`` are routed through the supervisor).
- ``on_samples(samples: list)``: called in the event loop with each non-empty batch.
- ``on_chunk(t, direction, data)``: every raw chunk read (``"rx"``) or written (``"tx"``),
  with the host time ``t`` (the same ``t`` the decoder dated it with): for the capture file.
- ``nominal_rate_hz``: for the snapshot only (measured vs nominal rate).

Backoff after a failed or lost connection: ``min(backoff_max_s, backoff_initial_s * 2**k)``
times a random factor in ``[1 - jitter, 1 + jitter]``, ``k`` the failures in a row (reset by
a connection that delivered data). Exceptions from callbacks or decoders are counted, never
propagated. ``decoder.reset()`` (when it exists) runs on every new connection.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import random
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from adapters.geocom_driver import GeoComDriver
from adapters.stats import DecoderStats, WindowCount
from adapters.transports import Link, UdpLink, open_link

log = logging.getLogger(__name__)

ChunkCallback = Callable[[float, str, bytes], None]
SamplesCallback = Callable[[list[Any]], None]

CONNECTING = "connecting"
CONNECTED = "connected"
BACKOFF = "backoff"
STOPPED = "stopped"


@dataclass(slots=True)
class SupervisorState:
    """A sensor's state as the service shows it (/health)."""

    name: str
    url: str
    state: str = STOPPED
    connected: bool = False
    state_since: float | None = None
    bytes_rx: int = 0
    bytes_tx: int = 0
    chunks: int = 0
    frames: int = 0
    samples: int = 0
    bad_frames: dict[str, int] = field(default_factory=dict)
    flagged: dict[str, int] = field(default_factory=dict)
    last_sample_t: float | None = None
    last_sample_age_s: float | None = None
    rate_hz: float | None = None
    nominal_rate_hz: float | None = None
    connections: int = 0
    reconnects: int = 0
    connect_failures: int = 0
    backoff_s: float = 0.0
    last_error: str | None = None
    callback_errors: int = 0
    detail: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """Return a JSON-ready copy (its dicts copied; a snapshot's values are its own)."""
        return {k: _copy(getattr(self, k)) for k in self.__slots__}


class SensorSupervisor:
    """Run one sensor's link and decoder; see the module docstring."""

    def __init__(
        self,
        name: str,
        transport_url: str,
        decoder: Any,
        on_samples: SamplesCallback | None = None,
        on_chunk: ChunkCallback | None = None,
        nominal_rate_hz: float | None = None,
        *,
        backoff_initial_s: float = 0.2,
        backoff_max_s: float = 10.0,
        jitter: float = 0.25,
        connect_timeout_s: float = 5.0,
        rate_window_s: float = 5.0,
        clock: Callable[[], float] = time.time,
        rng: random.Random | None = None,
    ) -> None:
        self.name = name
        self.url = transport_url
        self.decoder = decoder
        self.on_samples = on_samples
        self.on_chunk = on_chunk
        self.backoff_initial_s = backoff_initial_s
        self.backoff_max_s = backoff_max_s
        self.jitter = jitter
        self.connect_timeout_s = connect_timeout_s
        self.rate_window_s = rate_window_s
        self.clock = clock
        self._rng = rng or random.Random()
        self._state = SupervisorState(name, transport_url, nominal_rate_hz=nominal_rate_hz)
        self._task: asyncio.Task[None] | None = None
        self._link: Link | None = None
        self._closing = False
        self._failures = 0
        self._got_data = False
        self._connected_at: float | None = None
        self._recent = WindowCount(rate_window_s, maxlen=100000)
        self.connected_event = asyncio.Event()
        if isinstance(decoder, GeoComDriver):
            decoder.on_samples = self._handle_samples
            decoder.on_chunk = self._handle_chunk

    @property
    def stats(self) -> DecoderStats:
        """Return the decoder's (or driver's) counters."""
        st = getattr(self.decoder, "stats", None)
        return st if isinstance(st, DecoderStats) else DecoderStats()

    async def start(self) -> None:
        """Start the supervisor task (returns at once)."""
        if self._task is None:
            self._closing = False
            self._task = asyncio.create_task(self._run(), name=f"sensor-{self.name}")

    async def close(self) -> None:
        """Stop reading and close the link; safe to call twice."""
        self._closing = True
        if isinstance(self.decoder, GeoComDriver):
            self.decoder.stop()
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        await self._drop_link()
        self._set_state(STOPPED)

    def snapshot(self) -> SupervisorState:
        """Return a copy of the current state."""
        now = self.clock()
        s = self._state
        st = self.stats
        s.frames = st.frames
        s.bad_frames = dict(st.dropped)
        s.flagged = dict(st.flagged)
        s.last_sample_age_s = None if s.last_sample_t is None else max(0.0, now - s.last_sample_t)
        s.rate_hz = self._rate(now)
        d = self.decoder
        if isinstance(d, GeoComDriver):
            s.detail = {
                "requests": d.requests,
                "relocks": d.relocks,
                "lock_state": d.lock_state,
                "ppm_set": d.ppm_set,
                "last_latency_s": d.last_latency_s,
                "mean_latency_s": d.mean_latency_s,
            }
        elif hasattr(d, "clock") and hasattr(d.clock, "resets"):
            s.detail = {
                "clock_resets": d.clock.resets,
                "gaps": getattr(d, "gaps", 0),
                "missing_frames": getattr(d, "missing", 0),
            }
        if isinstance(self._link, UdpLink):
            s.detail["udp_overflow"] = self._link.overflow
            s.detail["local_address"] = list(self._link.local_address)
        return SupervisorState(**{k: _copy(getattr(s, k)) for k in s.__slots__})

    # --------------------------------------------------------------------------- internals

    def _set_state(self, state: str) -> None:
        if self._state.state != state:
            self._state.state = state
            self._state.state_since = self.clock()
        self._state.connected = state == CONNECTED
        if state == CONNECTED:
            self.connected_event.set()
        else:
            self.connected_event.clear()

    def _rate(self, now: float) -> float | None:
        if self._connected_at is None:
            return None
        self._recent.expire(now)
        span = min(self.rate_window_s, now - self._connected_at)
        if span <= 0.2:
            return None
        return self._recent.n / span

    def _handle_chunk(self, t: float, direction: str, data: bytes) -> None:
        if direction == "rx":
            self._state.bytes_rx += len(data)
            self._state.chunks += 1
            self._got_data = True
        else:
            self._state.bytes_tx += len(data)
        if self.on_chunk is not None:
            try:
                self.on_chunk(t, direction, data)
            except Exception:
                self._state.callback_errors += 1
                log.exception("%s: on_chunk failed", self.name)

    def _handle_samples(self, samples: list[Any]) -> None:
        if not samples:
            return
        now = self.clock()
        self._state.samples += len(samples)
        self._state.last_sample_t = now
        self._recent.add(now, len(samples))
        if self.on_samples is not None:
            try:
                self.on_samples(samples)
            except Exception:
                self._state.callback_errors += 1
                log.exception("%s: on_samples failed", self.name)

    def _feed(self, data: bytes) -> None:
        t = self.clock()
        self._handle_chunk(t, "rx", data)
        try:
            samples = self.decoder.feed(data, t)
        except Exception:
            self.stats.drop("decoder_error")
            log.exception("%s: decoder failed", self.name)
            return
        self._handle_samples(samples)

    async def _drop_link(self) -> None:
        link, self._link = self._link, None
        if link is not None:
            link.close()
            with contextlib.suppress(Exception):
                await link.wait_closed()

    async def _backoff(self) -> None:
        k = self._failures
        self._failures += 1
        base = min(self.backoff_max_s, self.backoff_initial_s * (2.0**k))
        delay = base * (1.0 + self.jitter * self._rng.uniform(-1.0, 1.0))
        self._state.backoff_s = delay
        self._set_state(BACKOFF)
        await asyncio.sleep(delay)

    async def _run(self) -> None:
        try:
            while not self._closing:
                self._set_state(CONNECTING)
                try:
                    self._link = await asyncio.wait_for(open_link(self.url), self.connect_timeout_s)
                except (OSError, TimeoutError, ValueError) as err:
                    self._state.connect_failures += 1
                    self._state.last_error = f"connect: {type(err).__name__}: {err}"
                    await self._backoff()
                    continue
                self._on_connected()
                try:
                    await self._session(self._link)
                except (OSError, ConnectionError, EOFError) as err:
                    self._state.last_error = f"link: {type(err).__name__}: {err}"
                await self._drop_link()
                self._connected_at = None
                if self._got_data:
                    self._failures = 0
                if self._closing:
                    break
                await self._backoff()
        finally:
            await self._drop_link()
            self._set_state(STOPPED)

    def _on_connected(self) -> None:
        st = self._state
        st.connections += 1
        st.reconnects = st.connections - 1
        st.backoff_s = 0.0
        self._got_data = False
        self._connected_at = self.clock()
        self._recent.clear()
        reset = getattr(self.decoder, "reset", None)
        if callable(reset) and not isinstance(self.decoder, GeoComDriver):
            reset()
        self._set_state(CONNECTED)

    async def _session(self, link: Link) -> None:
        if isinstance(self.decoder, GeoComDriver):
            if link.reader is None or link.writer is None:
                raise OSError(f"{link.kind} link cannot carry a GeoCOM dialogue")
            await self.decoder.run(link.reader, link.writer)
            return
        if isinstance(link, UdpLink):
            link.on_datagram = self._feed  # straight from the protocol: no wake-up per datagram
        while not self._closing:
            data = await link.read()
            if not data:
                return
            self._feed(data)


def _copy(v: Any) -> Any:
    return dict(v) if isinstance(v, dict) else v
