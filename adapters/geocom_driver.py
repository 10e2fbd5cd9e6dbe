"""The GeoCOM polling driver: what it asks a total station, when, and over which stream.

:class:`GeoComPolicy` is the dialogue without I/O, a generator of :class:`Call` and
:class:`Pause` steps that is sent each call's reply (None after a timeout): on connect
COM_NullProc (0), BAP_SetTargetType (17021: 0), AUT_LockIn (9013), TMC_SetAtmPpm (2148: ppm;
0 in ppm mode "service"), TMC_DoMeasure (2008: 8, 1); then the measurement call in a loop,
TMC_GetFullMeas (2167: wait_ms, 1) by default (it dates the distance: DistTime) or
TMC_GetSimpleMea (2108), with MOT_ReadLockStatus (6021) after every ``lock_status_every``-th.
An instrument that does not implement 2167 (RC 5, or an RC 0 reply without its eight values)
is asked 2108 from then on. Measurement calls are paced to ``poll_rate_hz`` starts a second
(a tracking instrument's EDM gives 5-7 distances a second; polling back to back only repeats
them, about 80 requests a second per station on a fast link), and ``poll_interval_s`` is
waited after each. RC 1285, 1292, 87xx (no distance, lost lock), or lock status 0, make it
lock in again (AUT_LockIn, TMC_DoMeasure) and carry on; 1293, 6, 13 (busy) make it pause
``busy_pause_s``. The same policy drives the simulator's instruments (``simulator.streams``).

:class:`GeoComDriver` runs the policy over a (reader, writer) stream pair: TrIds count 1, 2,
3... and wrap after 32767; a reply is accepted when its TrId is the outstanding request's and
it arrived within ``reply_timeout_s``; after ``max_silent`` unanswered requests in a row the
session ends with :class:`InstrumentSilentError` (the supervisor reconnects).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import AsyncIterator, Callable, Generator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, TypedDict

from adapters.framing import LineFramer
from adapters.geocom import (
    MEASURE_RPCS,
    RC_BUSY,
    RC_OK,
    RPC_DO_MEASURE,
    RPC_GET_FULL_MEAS,
    RPC_GET_SIMPLE_MEA,
    RPC_LOCK_IN,
    RPC_NULLPROC,
    RPC_READ_LOCK_STATUS,
    RPC_SET_ATM_PPM,
    RPC_SET_TARGET_TYPE,
    TRID_MAX,
    GeoComReply,
    encode_request,
    format_value,
    full_meas_unsupported,
    is_lost_lock,
    parse_reply_ex,
    trid_is_past,
)
from adapters.geocom_timing import ReplyDating
from adapters.stats import DecoderStats
from fusion.types import TsObservation

if TYPE_CHECKING:
    from typing_extensions import Unpack


@dataclass(frozen=True, slots=True)
class Call:
    """Send this request and hand its reply (or None) back to the policy."""

    rpc: int
    params: tuple[object, ...] = ()


@dataclass(frozen=True, slots=True)
class Pause:
    """Wait this long (s) before the next step."""

    seconds: float


Step = Call | Pause
Dialogue = Generator[Step, GeoComReply | None, None]


class PolicySettings(TypedDict, total=False):
    """The :class:`GeoComPolicy` settings a :class:`GeoComDriver` takes as keywords."""

    ppm_mode: str
    ppm_source: Callable[[], float | None] | None
    ppm_step: float
    wait_ms: int
    lock_status_every: int
    busy_pause_s: float
    relock_pause_s: float
    poll_rate_hz: float
    poll_interval_s: float
    measure_rpc: str


@dataclass(eq=False)
class GeoComPolicy:
    """The driver's dialogue as a generator (see the module docstring); ``clock`` paces it."""

    ppm_mode: str = "service"
    ppm_source: Callable[[], float | None] | None = None
    ppm_step: float = 0.1
    wait_ms: int = 100
    lock_status_every: int = 10
    busy_pause_s: float = 0.05
    relock_pause_s: float = 0.5
    poll_rate_hz: float = 10.0
    poll_interval_s: float = 0.0
    measure_rpc: str = "full"
    clock: Callable[[], float] = time.time

    def __post_init__(self) -> None:
        self.poll_period_s = 1.0 / self.poll_rate_hz if self.poll_rate_hz > 0 else 0.0
        self.rpc = RPC_GET_FULL_MEAS if self.measure_rpc == "full" else RPC_GET_SIMPLE_MEA
        self.ppm_set = 0.0
        self.lock_state: int | None = None
        self.relocks = 0
        self.measurements = 0
        self._t_last_call = -math.inf

    def _wanted_ppm(self) -> float:
        if self.ppm_mode != "instrument" or self.ppm_source is None:
            return 0.0
        p = self.ppm_source()
        return self.ppm_set if p is None or not math.isfinite(p) else float(p)

    def _set_ppm(self, ppm: float) -> Dialogue:
        ppm = float(format_value(float(ppm)))
        rep = yield Call(RPC_SET_ATM_PPM, (ppm,))
        if rep is not None and rep.rc == RC_OK:
            self.ppm_set = ppm

    def _lock(self) -> Dialogue:
        yield Call(RPC_LOCK_IN)
        yield Call(RPC_DO_MEASURE, (8, 1))

    def steps(self) -> Dialogue:
        """The dialogue of one connection, from its first call; it never ends by itself."""
        yield Call(RPC_NULLPROC)
        yield Call(RPC_SET_TARGET_TYPE, (0,))
        yield Call(RPC_LOCK_IN)
        yield from self._set_ppm(self._wanted_ppm())
        yield Call(RPC_DO_MEASURE, (8, 1))
        n = 0
        lost_in_row = 0
        while True:
            if self.ppm_mode == "instrument":
                want = self._wanted_ppm()
                if abs(want - self.ppm_set) >= self.ppm_step:
                    yield from self._set_ppm(want)
            wait = self._t_last_call + self.poll_period_s - self.clock()
            if wait > 0.0:
                yield Pause(wait)
            self._t_last_call = self.clock()
            rpc = self.rpc
            rep = yield Call(rpc, (self.wait_ms, 1))
            n += 1
            if rep is not None:
                if full_meas_unsupported(rpc, rep.rc, rep.values):
                    self.rpc = RPC_GET_SIMPLE_MEA  # an instrument without 2167
                    continue
                self.measurements += 1
                if is_lost_lock(rep.rc):
                    lost_in_row += 1
                    self.relocks += 1
                    if lost_in_row > 1:
                        yield Pause(self.relock_pause_s)
                    yield from self._lock()
                else:
                    lost_in_row = 0
                if rep.rc in RC_BUSY:
                    yield Pause(self.busy_pause_s)
            if self.lock_status_every and n % self.lock_status_every == 0:
                st = yield Call(RPC_READ_LOCK_STATUS)
                if st is not None and st.rc == RC_OK and st.values:
                    v = st.values[0]
                    self.lock_state = v if isinstance(v, int) else None
                    if v == 0:
                        self.relocks += 1
                        yield from self._lock()
            if self.poll_interval_s > 0:
                yield Pause(self.poll_interval_s)


ChunkCallback = Callable[[float, str, bytes], None]
SamplesCallback = Callable[[list[TsObservation]], None]
_EOF = object()


class GeoComDriver:
    """Run the GeoCOM dialogue over a (reader, writer) stream pair and time each reply.

    ``await driver.run(reader, writer)`` runs until the stream ends (returns) or fails
    (raises; :class:`InstrumentSilentError` after ``max_silent`` unanswered requests in a
    row, so that a supervisor reopens a serial line that gives no EOF); call it again with a
    new stream pair after a reconnect (TrIds continue).
    Observations go to ``on_samples`` (a list per reply) or, without it, to
    :meth:`observations`. Every chunk read and every request written goes to
    ``on_chunk(t, "rx"|"tx", data)``. The other keywords (:class:`PolicySettings`) set its
    :class:`GeoComPolicy`, which keeps their defaults.
    """

    def __init__(
        self,
        station: str,
        *,
        instrument_delay_s: float = 0.010,
        time_sigma_s: float = 0.002,
        timing: str = "tracking",
        crc: bool = False,
        reply_timeout_s: float = 2.0,
        on_samples: SamplesCallback | None = None,
        on_chunk: ChunkCallback | None = None,
        clock: Callable[[], float] = time.time,
        queue_size: int = 1000,
        max_silent: int = 5,
        **policy: Unpack[PolicySettings],
    ) -> None:
        self.station = station
        self.max_silent = max_silent
        self._silent = 0
        self.policy = GeoComPolicy(clock=clock, **policy)
        self.dating = ReplyDating(
            station, timing=timing, instrument_delay_s=instrument_delay_s, time_sigma_s=time_sigma_s
        )
        self.crc = crc
        self.reply_timeout_s = reply_timeout_s
        self.on_samples = on_samples
        self.on_chunk = on_chunk
        self.clock = clock
        self.stats = DecoderStats()
        self.requests = 0
        self.last_latency_s: float | None = None
        self.mean_latency_s: float | None = None
        self._trid = 0
        self._last_tx = 0.0
        self._last_rx = 0.0
        self._replies: asyncio.Queue[object] = asyncio.Queue()
        self._obs: asyncio.Queue[TsObservation] = asyncio.Queue(maxsize=queue_size)
        self._stopping = False
        self._writer: asyncio.StreamWriter | None = None

    @property
    def ppm_set(self) -> float:
        return self.policy.ppm_set

    @property
    def lock_state(self) -> int | None:
        return self.policy.lock_state

    @property
    def relocks(self) -> int:
        return self.policy.relocks

    def stop(self) -> None:
        """Ask :meth:`run` to return after the current request."""
        self._stopping = True

    async def observations(self) -> AsyncIterator[TsObservation]:
        """Yield observations as they arrive (oldest dropped when nobody reads); only
        without ``on_samples``, which otherwise receives them instead."""
        while True:
            yield await self._obs.get()

    def next_trid(self) -> int:
        """Return the next transaction id (1..32767, then 1 again)."""
        self._trid = self._trid % TRID_MAX + 1
        return self._trid

    async def run(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        """Run the dialogue on one connection until it ends or :meth:`stop` is called."""
        self._stopping = False
        self._silent = 0
        self._writer = writer
        self._replies = asyncio.Queue()
        self.dating.reset()  # the policy's steps() start each connection's dialogue afresh
        task = asyncio.create_task(self._read_loop(reader))
        try:
            await self._dialogue()
        except _StreamEndedError:
            return
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
            self._writer = None

    async def _dialogue(self) -> None:
        steps = self.policy.steps()
        step = next(steps)
        while not self._stopping:
            if isinstance(step, Pause):
                await asyncio.sleep(step.seconds)
                step = steps.send(None)
                continue
            rep = await self._call(step.rpc, step.params)
            if rep is not None and step.rpc in MEASURE_RPCS:
                self._on_measurement(step.rpc, rep, self._last_tx)
            step = steps.send(rep)

    async def _read_loop(self, reader: asyncio.StreamReader) -> None:
        framer = LineFramer(max_len=1024, start=b"%", stats=self.stats)
        try:
            while True:
                data = await reader.read(4096)
                if not data:
                    break
                t = self.clock()
                self.stats.bytes += len(data)
                if self.on_chunk is not None:
                    self.on_chunk(t, "rx", data)
                for line in framer.feed(data):
                    self._replies.put_nowait((t, line))
        except (OSError, asyncio.IncompleteReadError):
            pass
        self._replies.put_nowait(_EOF)

    async def _call(self, rpc: int, params: Sequence[object] = ()) -> GeoComReply | None:
        """Send one request; return its reply, or None after a timeout or link error."""
        writer = self._writer
        assert writer is not None
        trid = self.next_trid()
        data = encode_request(rpc, params, trid, self.crc)
        t_tx = self._last_tx = self.clock()
        if self.on_chunk is not None:
            self.on_chunk(t_tx, "tx", data)
        writer.write(data)
        await writer.drain()
        self.requests += 1
        deadline = t_tx + self.reply_timeout_s
        while True:
            remaining = deadline - self.clock()
            try:
                if remaining <= 0:
                    raise TimeoutError
                item = await asyncio.wait_for(self._replies.get(), remaining)
            except TimeoutError:
                self.stats.drop("timeout")
                self._silent += 1
                if self.max_silent and self._silent >= self.max_silent:
                    raise InstrumentSilentError(
                        f"{self.station}: {self._silent} requests without a reply"
                    ) from None
                return None
            if item is _EOF:
                raise _StreamEndedError
            assert isinstance(item, tuple)
            t_rx, line = item
            rep = parse_reply_ex(line)
            if isinstance(rep, str):
                self.stats.drop(rep)
                continue
            if rep.trid != trid:
                self.stats.drop("late" if trid_is_past(rep.trid, trid) else "mismatched")
                continue
            if t_rx > deadline:
                self.stats.drop("late")
                return None
            if rep.com_rc != 0:
                self.stats.drop(f"com_rc_{rep.com_rc}")
                return None
            self.stats.frames += 1
            self._silent = 0
            lat = t_rx - t_tx
            self.last_latency_s = lat
            self.mean_latency_s = (
                lat if self.mean_latency_s is None else (0.9 * self.mean_latency_s + 0.1 * lat)
            )
            if rep.rc != RC_OK:
                self.stats.flag(f"rc_{rep.rc}")
            self._last_rx = t_rx
            return rep

    def _on_measurement(self, rpc: int, rep: GeoComReply, t_tx: float) -> None:
        """Hand out the observation of a measurement reply."""
        obs = self.dating.observe(rpc, rep.rc, rep.values, t_tx, self._last_rx, self.ppm_set)
        if isinstance(obs, str):
            if obs == "values" and not full_meas_unsupported(rpc, rep.rc, rep.values):
                self.stats.drop("values")
            return
        self.stats.last_t = obs.t
        if self.on_samples is not None:
            # the callback is the consumer: queueing as well kept the last ``queue_size``
            # observations of every station that nobody read (1.4 MB/h in the hour soak)
            self.on_samples([obs])
            return
        if self._obs.full():
            self._obs.get_nowait()
        self._obs.put_nowait(obs)


class _StreamEndedError(Exception):
    pass


class InstrumentSilentError(ConnectionError):
    """Raised by :meth:`GeoComDriver.run` after ``max_silent`` unanswered requests in a row."""
