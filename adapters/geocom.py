"""Leica GeoCOM: codec (requests, replies, optional CRC-16/ARC), the polling driver, and the
capture decoder that rebuilds the driver's observations from recorded bytes.

Wire format (PROTOCOLS.md): request ``%R1Q,<RPC>[,<TrId>[,<CRC>]]:<p0>,<p1>,...\\r\\n``,
reply ``%R1P,<COM_RC>,<TrId>[,<CRC>]:<RC>[,<v0>,...]\\r\\n``. The CRC is CRC-16/ARC of the
message without its CRC field and without the CR LF, written as a decimal number.

The driver's dialogue (the simulator's instrument server answers the same): on connect
COM_NullProc (0), BAP_SetTargetType (17021: 0), AUT_LockIn (9013), TMC_SetAtmPpm (2148: ppm;
0 in ppm mode "service"), TMC_DoMeasure (2008: 8, 1); then TMC_GetSimpleMea (2108: wait_ms, 1)
in a loop, with MOT_ReadLockStatus (6021) after every 10th measurement. TrIds count 1, 2, 3...
and wrap after 32767. A reply is accepted when its TrId is the outstanding request's and it
arrived (receive time of the chunk that completed its line) within ``reply_timeout_s`` of
the request (the simulator's scripted driver applies the same rule); anything else is
dropped as ``late`` or ``mismatched``. A 2108 reply with RC 0, 1283 or 1284 gives a
TsObservation at ``t_rx - instrument_delay_s`` with ``ppm_set`` the last ppm acknowledged
(RC 0) by the instrument. RC 1285, 1292, 87xx (no distance, lost lock), or lock status 0,
make the driver re-send AUT_LockIn and TMC_DoMeasure and carry on; 1293, 6, 13 (busy) make
it pause briefly and poll again. After ``max_silent`` unanswered requests in a row the
session ends with :class:`InstrumentSilentError` (the supervisor reconnects).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import AsyncIterator, Callable, Sequence
from dataclasses import dataclass

from adapters.framing import LineFramer
from adapters.stats import DecoderStats
from fusion.types import TsObservation

RPC_NULLPROC = 0
RPC_SET_TARGET_TYPE = 17021
RPC_LOCK_IN = 9013
RPC_SET_ATM_PPM = 2148
RPC_DO_MEASURE = 2008
RPC_GET_SIMPLE_MEA = 2108
RPC_READ_LOCK_STATUS = 6021
TRID_MAX = 32767

RC_OK = 0
RC_GOOD = frozenset({0, 1283, 1284})
RC_LOST = frozenset({1285, 1292})
RC_BUSY = frozenset({1293, 6, 13})

Value = int | float | str


def crc16_arc(data: bytes) -> int:
    """Return CRC-16/ARC of ``data`` (poly 0xA001 reflected, init 0; "123456789" -> 0xBB3D)."""
    crc = 0
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def format_value(v: object) -> str:
    """Return one parameter as GeoCOM writes it (strings quoted, floats in full)."""
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    return '"' + str(v).replace('"', "") + '"'


def parse_value(tok: str) -> Value:
    """Return one parameter as int, float, or (unquoted) string."""
    tok = tok.strip()
    if len(tok) >= 2 and tok[0] == '"' and tok[-1] == '"':
        return tok[1:-1]
    try:
        return int(tok)
    except ValueError:
        pass
    try:
        return float(tok)
    except ValueError:
        return tok


def _with_crc(head: str, body: str, crc: bool) -> bytes:
    if crc:
        head = f"{head},{crc16_arc((head + body).encode('ascii'))}"
    return (head + body + "\r\n").encode("ascii")


def encode_request(
    rpc: int, params: Sequence[object] = (), trid: int | None = None, crc: bool = False
) -> bytes:
    """Return ``%R1Q,<rpc>[,<trid>[,<crc>]]:<params>\\r\\n`` (a CRC implies a TrId, 0 if none)."""
    head = f"%R1Q,{int(rpc)}"
    if trid is not None or crc:
        head += f",{int(trid or 0)}"
    return _with_crc(head, ":" + ",".join(format_value(p) for p in params), crc)


def encode_reply(
    rc: int,
    values: Sequence[object] = (),
    trid: int | None = None,
    com_rc: int = 0,
    crc: bool = False,
) -> bytes:
    """Return ``%R1P,<com_rc>,<trid>[,<crc>]:<rc>[,<values>]\\r\\n``."""
    head = f"%R1P,{int(com_rc)},{int(trid or 0)}"
    body = ":" + ",".join([str(int(rc)), *(format_value(v) for v in values)])
    return _with_crc(head, body, crc)


@dataclass(frozen=True, slots=True)
class GeoComRequest:
    """A parsed request; ``crc_ok`` is None when it carried no CRC."""

    rpc: int
    trid: int | None
    params: tuple[Value, ...]
    crc_ok: bool | None = None


@dataclass(frozen=True, slots=True)
class GeoComReply:
    """A parsed reply; ``crc_ok`` is None when it carried no CRC."""

    com_rc: int
    trid: int
    rc: int
    values: tuple[Value, ...]
    crc_ok: bool | None = None


def _split(line: bytes, prefix: str) -> tuple[list[str], str, bool | None] | str:
    """Return (header fields, body, crc_ok) or a reason string."""
    try:
        text = line.decode("ascii").strip()
    except UnicodeDecodeError:
        return "malformed"
    if not text.startswith(prefix):
        return "malformed"
    head, colon, body = text.partition(":")
    if not colon:
        return "malformed"
    fields = head.split(",")
    return fields, ":" + body, None


def _check_crc(fields: list[str], n_plain: int, body: str) -> bool | str | None:
    if len(fields) == n_plain:
        return None
    if len(fields) != n_plain + 1:
        return "malformed"
    try:
        given = int(fields[-1])
    except ValueError:
        return "malformed"
    return given == crc16_arc((",".join(fields[:-1]) + body).encode("ascii"))


def parse_request_ex(line: bytes) -> GeoComRequest | str:
    """Parse a request line; return it, or the reason it was refused."""
    sp = _split(line, "%R1Q,")
    if isinstance(sp, str):
        return sp
    fields, body, _ = sp
    try:
        rpc = int(fields[1])
        trid = int(fields[2]) if len(fields) > 2 else None
    except (ValueError, IndexError):
        return "malformed"
    crc_ok = _check_crc(fields, 3, body) if len(fields) > 3 else None
    if isinstance(crc_ok, str):
        return crc_ok
    if crc_ok is False:
        return "crc"
    raw = body[1:]
    params = tuple(parse_value(p) for p in raw.split(",")) if raw else ()
    return GeoComRequest(rpc, trid, params, crc_ok)


def parse_reply_ex(line: bytes) -> GeoComReply | str:
    """Parse a reply line; return it, or the reason it was refused."""
    sp = _split(line, "%R1P,")
    if isinstance(sp, str):
        return sp
    fields, body, _ = sp
    if len(fields) < 3:
        return "malformed"
    try:
        com_rc = int(fields[1])
        trid = int(fields[2])
    except ValueError:
        return "malformed"
    crc_ok = _check_crc(fields, 3, body)
    if isinstance(crc_ok, str):
        return crc_ok
    if crc_ok is False:
        return "crc"
    toks = body[1:].split(",")
    try:
        rc = int(toks[0]) if toks[0] else 0
    except ValueError:
        return "malformed"
    return GeoComReply(com_rc, trid, rc, tuple(parse_value(v) for v in toks[1:]), crc_ok)


def parse_request(line: bytes) -> GeoComRequest | None:
    """Parse a request line (with or without CR LF); None when it is not a valid one."""
    r = parse_request_ex(line)
    return None if isinstance(r, str) else r


def parse_reply(line: bytes) -> GeoComReply | None:
    """Parse a reply line (with or without CR LF); None when it is not a valid one."""
    r = parse_reply_ex(line)
    return None if isinstance(r, str) else r


def trid_is_past(trid: int, current: int) -> bool:
    """Return True when ``trid`` was issued before ``current`` (within half the TrId space)."""
    d = (current - trid) % TRID_MAX
    return 0 < d < TRID_MAX // 2


def is_lost_lock(rc: int) -> bool:
    """Return True for the codes after which the driver locks in again."""
    return rc in RC_LOST or 8700 <= rc < 8800


def simple_mea_observation(
    station: str, reply: GeoComReply, t_rx: float, instrument_delay_s: float, ppm_set: float
) -> TsObservation | str:
    """Return the observation of a TMC_GetSimpleMea reply, or the reason there is none."""
    if reply.rc not in RC_GOOD:
        return f"rc_{reply.rc}"
    if len(reply.values) < 3:
        return "values"
    try:
        hz, v, d = (float(x) for x in reply.values[:3])
    except (TypeError, ValueError):
        return "values"
    if not all(math.isfinite(x) for x in (hz, v, d)) or not 0.0 < d < 1e5:
        return "values"
    if abs(hz) > 4 * math.pi or abs(v) > 4 * math.pi:
        return "values"
    return TsObservation(
        t=t_rx - instrument_delay_s,
        station=station,
        hz_rad=hz,
        v_rad=v,
        slope_m=d,
        ppm_set=ppm_set,
        rc=reply.rc,
        t_rx=t_rx,
    )


ChunkCallback = Callable[[float, str, bytes], None]
SamplesCallback = Callable[[list[TsObservation]], None]
_EOF = object()


class GeoComDriver:
    """Run the GeoCOM dialogue over a (reader, writer) stream pair and time each reply.

    ``await driver.run(reader, writer)`` runs until the stream ends (returns) or fails
    (raises; :class:`InstrumentSilentError` after ``max_silent`` unanswered requests in a
    row, so that a supervisor reopens a serial line that gives no EOF); call it again with a
    new stream pair after a reconnect (TrIds continue).
    Observations go to ``on_samples`` (a list per reply) and to :meth:`observations`.
    Every chunk read and every request written goes to ``on_chunk(t, "rx"|"tx", data)``.
    """

    def __init__(
        self,
        station: str,
        *,
        instrument_delay_s: float = 0.010,
        ppm_mode: str = "service",
        ppm_source: Callable[[], float | None] | None = None,
        ppm_step: float = 0.1,
        crc: bool = False,
        reply_timeout_s: float = 2.0,
        poll_interval_s: float = 0.0,
        wait_ms: int = 100,
        lock_status_every: int = 10,
        busy_pause_s: float = 0.05,
        relock_pause_s: float = 0.5,
        on_samples: SamplesCallback | None = None,
        on_chunk: ChunkCallback | None = None,
        clock: Callable[[], float] = time.time,
        queue_size: int = 1000,
        max_silent: int = 5,
    ) -> None:
        self.station = station
        self.max_silent = max_silent
        self._silent = 0
        self.instrument_delay_s = instrument_delay_s
        self.ppm_mode = ppm_mode
        self.ppm_source = ppm_source
        self.ppm_step = ppm_step
        self.crc = crc
        self.reply_timeout_s = reply_timeout_s
        self.poll_interval_s = poll_interval_s
        self.wait_ms = wait_ms
        self.lock_status_every = lock_status_every
        self.busy_pause_s = busy_pause_s
        self.relock_pause_s = relock_pause_s
        self.on_samples = on_samples
        self.on_chunk = on_chunk
        self.clock = clock
        self.stats = DecoderStats()
        self.ppm_set = 0.0
        self.lock_state: int | None = None
        self.requests = 0
        self.relocks = 0
        self.last_latency_s: float | None = None
        self.mean_latency_s: float | None = None
        self._trid = 0
        self._last_rx = 0.0
        self._replies: asyncio.Queue[object] = asyncio.Queue()
        self._obs: asyncio.Queue[TsObservation] = asyncio.Queue(maxsize=queue_size)
        self._stopping = False
        self._writer: asyncio.StreamWriter | None = None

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
        t_tx = self.clock()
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

    async def _set_ppm(self, ppm: float) -> None:
        ppm = float(format_value(float(ppm)))
        rep = await self._call(RPC_SET_ATM_PPM, [ppm])
        if rep is not None and rep.rc == RC_OK:
            self.ppm_set = ppm

    async def _lock(self) -> None:
        await self._call(RPC_LOCK_IN)
        await self._call(RPC_DO_MEASURE, [8, 1])

    def _wanted_ppm(self) -> float:
        if self.ppm_mode != "instrument" or self.ppm_source is None:
            return 0.0
        p = self.ppm_source()
        return self.ppm_set if p is None or not math.isfinite(p) else float(p)

    async def _dialogue(self) -> None:
        await self._call(RPC_NULLPROC)
        await self._call(RPC_SET_TARGET_TYPE, [0])
        await self._call(RPC_LOCK_IN)
        await self._set_ppm(self._wanted_ppm())
        await self._call(RPC_DO_MEASURE, [8, 1])
        n = 0
        lost_in_row = 0
        while not self._stopping:
            if self.ppm_mode == "instrument":
                want = self._wanted_ppm()
                if abs(want - self.ppm_set) >= self.ppm_step:
                    await self._set_ppm(want)
            rep = await self._call(RPC_GET_SIMPLE_MEA, [self.wait_ms, 1])
            n += 1
            if rep is not None:
                lost = self._on_measurement(rep)
                if lost:
                    lost_in_row += 1
                    self.relocks += 1
                    if lost_in_row > 1:
                        await asyncio.sleep(self.relock_pause_s)
                    await self._lock()
                else:
                    lost_in_row = 0
                if rep.rc in RC_BUSY:
                    await asyncio.sleep(self.busy_pause_s)
            if self.lock_status_every and n % self.lock_status_every == 0:
                st = await self._call(RPC_READ_LOCK_STATUS)
                if st is not None and st.rc == RC_OK and st.values:
                    v = st.values[0]
                    self.lock_state = v if isinstance(v, int) else None
                    if v == 0:
                        self.relocks += 1
                        await self._lock()
            if self.poll_interval_s > 0:
                await asyncio.sleep(self.poll_interval_s)

    def _on_measurement(self, rep: GeoComReply) -> bool:
        """Hand out the observation of a 2108 reply; return True when the lock was lost."""
        obs = simple_mea_observation(
            self.station, rep, self._last_rx, self.instrument_delay_s, self.ppm_set
        )
        if isinstance(obs, str):
            if obs == "values":
                self.stats.drop("values")
            return is_lost_lock(rep.rc)
        self.stats.last_t = obs.t
        if self.on_samples is not None:
            # the callback is the consumer: queueing as well kept the last ``queue_size``
            # observations of every station that nobody read (1000 each, about 1.4 MB/h of
            # growth over the first 40 minutes of the service's hour soak)
            self.on_samples([obs])
            return False
        if self._obs.full():
            self._obs.get_nowait()
        self._obs.put_nowait(obs)
        return False


class _StreamEndedError(Exception):
    pass


class InstrumentSilentError(ConnectionError):
    """Raised by :meth:`GeoComDriver.run` after ``max_silent`` unanswered requests in a row."""


class GeoComCaptureDecoder:
    """Rebuild a driver's observations from a capture's tx (requests) and rx (replies) chunks.

    The same acceptance rules as :class:`GeoComDriver`: a reply counts when its TrId is the
    last request's and it arrived within ``reply_timeout_s``; ``ppm_set`` follows the
    TMC_SetAtmPpm requests the instrument acknowledged with RC 0.
    """

    def __init__(
        self, station: str, instrument_delay_s: float, reply_timeout_s: float = 2.0
    ) -> None:
        self.station = station
        self.instrument_delay_s = instrument_delay_s
        self.reply_timeout_s = reply_timeout_s
        self.stats = DecoderStats()
        self.ppm_set = 0.0
        self._tx = LineFramer(max_len=1024, start=b"%", stats=DecoderStats())
        self._rx = LineFramer(max_len=1024, start=b"%", stats=self.stats)
        self._out: tuple[GeoComRequest, float] | None = None
        self._last_trid: int | None = None

    def feed(self, data: bytes, t: float, direction: str = "rx") -> list[TsObservation]:
        """Add one capture chunk; return the observations it completed."""
        self.stats.bytes += len(data)
        out: list[TsObservation] = []
        if direction == "tx":
            for line in self._tx.feed(data):
                req = parse_request(line)
                if req is not None and req.trid is not None:
                    self._out = (req, t)
                    self._last_trid = req.trid
            return out
        for line in self._rx.feed(data):
            rep = parse_reply_ex(line)
            if isinstance(rep, str):
                self.stats.drop(rep)
                continue
            if self._out is None or rep.trid != self._out[0].trid:
                past = self._last_trid is not None and (
                    rep.trid == self._last_trid or trid_is_past(rep.trid, self._last_trid)
                )
                self.stats.drop("late" if past else "mismatched")
                continue
            req, t_tx = self._out
            self._out = None
            if t > t_tx + self.reply_timeout_s:
                self.stats.drop("late")
                continue
            if rep.com_rc != 0:
                self.stats.drop(f"com_rc_{rep.com_rc}")
                continue
            self.stats.frames += 1
            if rep.rc != RC_OK:
                self.stats.flag(f"rc_{rep.rc}")
            if req.rpc == RPC_SET_ATM_PPM and rep.rc == RC_OK and req.params:
                with contextlib.suppress(TypeError, ValueError):
                    self.ppm_set = float(req.params[0])
            elif req.rpc == RPC_GET_SIMPLE_MEA:
                obs = simple_mea_observation(
                    self.station, rep, t, self.instrument_delay_s, self.ppm_set
                )
                if isinstance(obs, str):
                    if obs == "values":
                        self.stats.drop("values")
                    continue
                self.stats.last_t = obs.t
                out.append(obs)
        return out
