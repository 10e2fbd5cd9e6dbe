"""KVH 1750-style IMU frames decoded from a stream, and dated against the sequence counter.

The frame's layout, CRC and encoder are in :mod:`adapters.kvh_frame`, the counter clock in
:mod:`adapters.seq_clock`, the column-wise reading of a block of frames in
:mod:`adapters.kvh_block`; their public names are importable from here too.

The decoder resynchronises on header + CRC, refuses NaN/inf and out-of-range increments
(``±gyro_range_deg_s`` and ``±accel_range_g`` over the nominal interval), counts sequence gaps,
and replaces the jittery receive time with a smoothed time ``t0 + n / rate`` (``n`` the
unwrapped frame count) whose offset follows the receive times slowly (:class:`SeqClock`).

With ``reorder_frames`` > 0 it also puts frames back in sequence order (UDP may deliver a
datagram after its successor): in-order frames leave at once; only when a frame arrives with
its predecessor missing is it held (with any later ones) until the predecessor arrives, or
until a frame ``reorder_frames`` beyond the hole has arrived (or the hole is older than
``reorder_s``). A frame still missing then is lost: short runs are bridged by samples
interpolated between the neighbours' increments (``ImuSample.bridged``), longer ones are
passed on as a ``gap`` as before.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

from adapters.columns import ColumnBuilder
from adapters.kvh_block import MIN_BLOCK, read_block
from adapters.kvh_frame import (
    FRAME_LEN,
    HEADER,
    SEQ_MOD,
    STATUS_ALL_VALID,
    UNPACK,
    crc32_mpeg2,
    crc32_mpeg2_reference,
    crc_ok,
    encode_frame,
)
from adapters.seq_clock import SeqClock
from adapters.stats import DecoderStats
from adapters.token_bucket import TokenBucket
from fusion.types import ImuSample

__all__ = [
    "FRAME_LEN",
    "HEADER",
    "MIN_BLOCK",
    "SEQ_MOD",
    "STATUS_ALL_VALID",
    "KvhDecoder",
    "SeqClock",
    "crc32_mpeg2",
    "crc32_mpeg2_reference",
    "encode_frame",
]

_LONG_SILENCE = SEQ_MOD * 0.75  # frames of silence after which the counter may have wrapped
# the longest run of lost frames bridged by interpolation (longer runs stay a gap)
MAX_BRIDGE_FRAMES = 10
G0 = 9.80665

_IMU_SAMPLES = ColumnBuilder(ImuSample)
_isfinite = math.isfinite


# a frame's values as read: gyro x, y, z, accel x, y, z, status, sequence number
_Frame = tuple[float, float, float, float, float, float, int, int]


def _bridge(prev: ImuSample, nxt: ImuSample, k: int) -> list[ImuSample]:
    """``k`` samples for the frames lost between ``prev`` and ``nxt``: increments and times
    linear between theirs (one lost frame: the mean), marked ``bridged``."""
    out = []
    a0, v0, a1, v1 = prev.dtheta, prev.dvel, nxt.dtheta, nxt.dvel
    valid = prev.valid and nxt.valid
    for j in range(1, k + 1):
        w = j / (k + 1)
        u = 1.0 - w
        out.append(
            ImuSample(
                u * prev.t + w * nxt.t,
                nxt.dt,
                (u * a0[0] + w * a1[0], u * a0[1] + w * a1[1], u * a0[2] + w * a1[2]),
                (u * v0[0] + w * v1[0], u * v0[1] + w * v1[1], u * v0[2] + w * v1[2]),
                (prev.seq + j) % SEQ_MOD,
                valid,
                0,
                nxt.sensor,
                True,
            )
        )
    return out


class KvhDecoder:
    """Decode KVH frames from arbitrary chunks into :class:`ImuSample` s.

    Frames whose status is not all-valid are dropped (reason ``status``) unless
    ``keep_invalid`` is set, in which case they are passed on with ``valid=False``.

    ``max_rate_factor`` (live use): a source sending faster than ``max_rate_factor * rate_hz``
    on average (a flood, a misconfigured rate) would date its frames ahead of the host clock
    by the counter; frames beyond a token bucket (:class:`adapters.token_bucket.TokenBucket`,
    refilled at that rate, ``burst_s`` deep, on receive time, with the credit of a silence up
    to ``stall_s``) are dropped as ``over_rate`` and do not advance the counter.

    ``reorder_frames`` (0: no re-sequencing, a frame arriving after its successor is dropped
    as ``out_of_order``): how many frames a late frame may come after its successor and still
    take its place (counted ``reordered``). Frames are held only around a hole, so in-order
    frames leave with no delay; a truly lost frame delays the ``reorder_frames`` frames after
    it by at most ``reorder_frames`` frame periods (or ``reorder_s``). Runs of up to
    ``max_bridge_frames`` lost frames whose ``(run + 1) / rate_hz`` is within ``max_bridge_s``
    (the navigators' ``max_gap_s``) are bridged (flag ``bridged``, one per sample made);
    ``gap`` and ``missing_frames`` count the frames lost on the wire either way. A frame that
    comes after its slot was bridged or passed over is dropped as ``late``. The hold is
    decided on the frames' arrival order and receive times alone, so a replay of a capture
    reproduces it; :meth:`flush` hands out what is held (end of a file).
    """

    def __init__(
        self,
        rate_hz: float,
        sensor: str,
        gyro_range_deg_s: float = 400.0,
        accel_range_g: float = 50.0,
        keep_invalid: bool = False,
        smoothing_gain: float = 0.01,
        max_rate_factor: float | None = None,
        burst_s: float = 0.5,
        stall_s: float = 3.0,
        reorder_frames: int = 0,
        reorder_s: float | None = None,
        max_bridge_frames: int = MAX_BRIDGE_FRAMES,
        max_bridge_s: float = 0.05,
    ) -> None:
        self.rate_hz = float(rate_hz)
        self.reorder_frames = max(0, int(reorder_frames))
        # a hole is given up when it is this old (a silence after it), whatever came since
        self.reorder_s = (
            reorder_s if reorder_s is not None else (self.reorder_frames + 1) / self.rate_hz + 0.005
        )
        # bridged when run <= max_bridge and (run + 1) frames fit in max_bridge_s
        self.max_bridge = max(
            0, min(int(max_bridge_frames), int(max_bridge_s * self.rate_hz + 1e-9) - 1)
        )
        self._bucket = (
            TokenBucket(self.rate_hz, max_rate_factor, burst_s, stall_s)
            if max_rate_factor is not None
            else None
        )
        self.dt = 1.0 / self.rate_hz
        self.sensor = sensor
        self.max_dtheta = math.radians(gyro_range_deg_s) * self.dt
        self.max_dvel = accel_range_g * G0 * self.dt
        self.keep_invalid = keep_invalid
        self.stats = DecoderStats()
        self.clock = SeqClock(rate_hz, gain=smoothing_gain)
        self.gaps = 0
        self.missing = 0
        self._buf = bytearray()
        self._in_junk = False
        self._last_seq: int | None = None
        self._last_rx: float | None = None
        self._n = 0
        self.bridged = 0
        self.reordered = 0
        # re-sequencing: frames held behind a hole, by unwrapped count -> (t_rx, data or None
        # for a frame dropped on its values); _n_out the last count handed out (while held)
        self._held: dict[int, tuple[float, _Frame | None]] = {}
        self._n_out = 0
        self._hold_t0 = 0.0
        self._q: list[ImuSample] = []  # samples released by the re-sequencing
        self._prev: ImuSample | None = None  # the last sample handed out, if the slot before
        self._pend_gap = 0  # lost frames not bridged, to be reported on the next sample
        self._lost: deque[tuple[int, int]] = deque(maxlen=32)  # recent runs given up

    def reset(self) -> None:
        """Forget partial frames and the sequence/clock state (after a reconnect)."""
        self._buf.clear()
        self._in_junk = False
        self._last_seq = None
        self._last_rx = None
        if self._bucket is not None:
            self._bucket.reset()
        self.clock.reset()
        if self._held:
            self.stats.drop("held_at_reset", sum(1 for _, d in self._held.values() if d))
            self._held.clear()
        self._q = []
        self._prev = None
        self._pend_gap = 0

    def flush(self) -> list[ImuSample]:
        """Hand out the frames held behind a hole (the hole is given up): end of a stream."""
        if self._held:
            self._release(math.inf, True)
        q, self._q = self._q, []
        return q

    def feed(self, data: bytes, t_rx: float) -> list[ImuSample]:
        """Add ``data`` received at ``t_rx``; return the samples it completed."""
        self.stats.bytes += len(data)
        buf = self._buf
        if not buf and len(data) == FRAME_LEN and data.startswith(HEADER) and crc_ok(data):
            # one whole, good frame (a datagram): what the loop below would do, less copying
            # (_decode only reads the frame)
            self._in_junk = False
            s = self._decode(data, t_rx)
            if s is not None:
                return [s]
            q = self._q
            if q:
                self._q = []
            return q if q else []
        buf += data
        out: list[ImuSample] = []
        pos = 0
        n = len(buf)
        while n - pos >= FRAME_LEN:
            if buf[pos : pos + 4] != HEADER:
                if not self._in_junk:
                    self.stats.drop("garbage")
                    self._in_junk = True
                nxt = buf.find(HEADER, pos + 1)
                if nxt < 0:
                    pos = max(pos, n - 3)
                    break
                pos = nxt
                continue
            frame = bytes(buf[pos : pos + FRAME_LEN])
            if not crc_ok(frame):
                self.stats.drop("crc")
                self._in_junk = True  # the rest of the broken frame is not garbage again
                nxt = buf.find(HEADER, pos + 1)
                pos = nxt if nxt >= 0 else max(pos + 1, n - 3)
                continue
            self._in_junk = False
            pos += FRAME_LEN
            s = self._decode(frame, t_rx)
            if s is not None:
                out.append(s)
            elif self._q:
                out += self._q
                self._q = []
        del buf[:pos]
        return out

    def feed_block(self, datas: Sequence[bytes], t_rxs: Sequence[float]) -> list[list[ImuSample]]:
        """``[self.feed(d, t) for d, t in zip(datas, t_rxs)]``, a block's frames read at once.

        When every chunk is one 36-byte frame (a capture of datagrams), the block is read
        column-wise (:func:`adapters.kvh_block.read_block`: headers, values, checks and CRCs
        as arrays); the samples of the frames that follow their predecessor (the usual case)
        are built together (:class:`adapters.columns.ColumnBuilder`). What only the sequence,
        the token bucket and the clock decide stays frame by frame, and any other frame (a
        gap, a hold, a value refused, a broken frame, a partial one in the buffer) goes
        through :meth:`feed` in its turn, so the result, the counters and the state after it
        are what one call per chunk gives.
        """
        n = len(datas)
        joined = b"".join(datas)
        if n < MIN_BLOCK or len(joined) != FRAME_LEN * n:
            return [self.feed(d, t) for d, t in zip(datas, t_rxs, strict=True)]
        if len(t_rxs) != n:
            raise ValueError("feed_block: one receive time per chunk")
        good, clean, seqs, dth, dvel = read_block(joined, self.max_dtheta, self.max_dvel)

        out: list[list[ImuSample]] = [[] for _ in range(n)]
        stats = self.stats
        clock = self.clock
        date = clock.date
        rate = self.rate_hz
        take = self._bucket.take if self._bucket is not None else None
        # the state the usual case reads and writes, kept in locals between the frames that
        # go through feed (written back before, read again after)
        last_seq, last_rx, count = self._last_seq, self._last_rx, self._n
        pend_i: list[int] = []  # frames of the usual case, their samples not built yet
        pend_t: list[float] = []
        pend_seq: list[int] = []
        fast_since = 0  # frames of the usual case since the state was last written back

        def build() -> None:
            k = len(pend_i)
            objs = _IMU_SAMPLES.build(
                k,
                t=pend_t,
                dt=self.dt,
                dtheta=[dth[i] for i in pend_i],
                dvel=[dvel[i] for i in pend_i],
                seq=pend_seq,
                valid=True,
                gap=0,
                sensor=self.sensor,
                bridged=False,
            )
            for i, s in zip(pend_i, objs, strict=True):
                out[i] = [s]
            self._prev = objs[-1]
            stats.frames += k
            stats.last_t = pend_t[-1]
            pend_i.clear()
            pend_t.clear()
            pend_seq.clear()

        for i in range(n):
            t_rx = t_rxs[i]
            if (
                good[i]
                and clean[i]
                and last_seq is not None
                and last_rx is not None
                and not self._buf
                and not self._held
                and (seqs[i] - last_seq) % SEQ_MOD == 1
                and (t_rx - last_rx) * rate <= _LONG_SILENCE
                # (over the rate: feed counts it, the bucket refilled already)
                and (take is None or take(t_rx))
            ):
                # the usual case: the next frame, its values good, within the rate (feed's
                # whole-frame path, _decode with steps == 1, no hold)
                seq = seqs[i]
                last_seq = seq
                last_rx = t_rx
                count += 1
                resets = clock.resets
                t = date(count, t_rx)
                if clock.resets != resets:
                    stats.flag("clock_reset")
                pend_i.append(i)
                pend_t.append(t)
                pend_seq.append(seq)
                fast_since += 1
                continue
            # any other frame: through feed, with the state written back first
            if fast_since:
                stats.bytes += FRAME_LEN * fast_since
                self._in_junk = False
                fast_since = 0
            self._last_seq, self._last_rx, self._n = last_seq, last_rx, count
            if pend_i:
                build()
            out[i] = self.feed(datas[i], t_rx)
            last_seq, last_rx, count = self._last_seq, self._last_rx, self._n
        if fast_since:
            stats.bytes += FRAME_LEN * fast_since
            self._in_junk = False
        self._last_seq, self._last_rx, self._n = last_seq, last_rx, count
        if pend_i:
            build()
        return out

    def _decode(self, frame: bytes, t_rx: float) -> ImuSample | None:
        _, gx, gy, gz, ax, ay, az, status, seq, _temp = UNPACK(frame)
        last_seq = self._last_seq
        if last_seq is None or self._last_rx is None:
            steps = 1
        else:
            # the usual case of _steps (a step forward within half the counter, no long
            # silence) here, everything else there
            steps = (seq - last_seq) % SEQ_MOD
            if not (
                0 < steps <= SEQ_MOD // 2 and (t_rx - self._last_rx) * self.rate_hz <= _LONG_SILENCE
            ):
                steps = self._steps(seq, t_rx)
                if steps <= 0:
                    if steps < 0 and self.reorder_frames:
                        self._late((gx, gy, gz, ax, ay, az, status, seq), t_rx)
                    else:
                        self.stats.drop("duplicate" if steps == 0 else "out_of_order")
                    return None
        bucket = self._bucket
        if bucket is not None and not bucket.take(t_rx):
            self.stats.drop("over_rate")
            self._last_seq = seq
            self._last_rx = t_rx
            return None
        self._last_seq = seq
        self._last_rx = t_rx
        n = self._n = self._n + steps
        if (steps != 1 or self._held) and self.reorder_frames:
            # a hole, or frames already held behind one: put them in order
            self._sequence(n, steps, (gx, gy, gz, ax, ay, az, status, seq), t_rx)
            return None
        gap = steps - 1
        if gap > 0:
            self.gaps += 1
            self.missing += gap
            self.stats.flag("gap")
            self.stats.flag("missing_frames", gap)
        why = self._refusal(gx, gy, gz, ax, ay, az, status)
        if why is not None:
            self.stats.drop(why)
            self._prev = None
            return None
        valid = (status & STATUS_ALL_VALID) == STATUS_ALL_VALID
        clock = self.clock
        resets = clock.resets
        t = clock.date(self._n, t_rx)
        stats = self.stats
        if clock.resets != resets:
            stats.flag("clock_reset")
        stats.frames += 1
        stats.last_t = t
        s = self._prev = ImuSample(
            t, self.dt, (gx, gy, gz), (ax, ay, az), seq, valid, gap, self.sensor
        )
        return s

    def _refusal(
        self, gx: float, gy: float, gz: float, ax: float, ay: float, az: float, status: int
    ) -> str | None:
        """Why a frame of these values is dropped ("nan", "gyro_range", "accel_range",
        "status"), None when it passes."""
        if not _isfinite(gx + gy + gz + ax + ay + az):  # float32s: no overflow
            return "nan"
        # abs(v) > m for finite v
        m = self.max_dtheta
        nm = -m
        if gx > m or gx < nm or gy > m or gy < nm or gz > m or gz < nm:
            return "gyro_range"
        m = self.max_dvel
        nm = -m
        if ax > m or ax < nm or ay > m or ay < nm or az > m or az < nm:
            return "accel_range"
        if (status & STATUS_ALL_VALID) != STATUS_ALL_VALID and not self.keep_invalid:
            return "status"
        return None

    # -------------------------------------------------------------------- re-sequencing
    def _checked(self, f: _Frame) -> _Frame | None:
        """``f`` if its values pass (as in :meth:`_decode`), else None (the drop counted)."""
        gx, gy, gz, ax, ay, az, status, _seq = f
        why = self._refusal(gx, gy, gz, ax, ay, az, status)
        if why is not None:
            self.stats.drop(why)
            return None
        return f

    def _sequence(self, n: int, steps: int, f: _Frame, t_rx: float) -> None:
        """Frame ``n`` came ``steps`` after the newest one, behind a hole or a hold."""
        held = self._held
        if not held:
            self._n_out = n - steps
            self._hold_t0 = t_rx
        held[n] = (t_rx, self._checked(f))
        self._release(t_rx)

    def _late(self, f: _Frame, t_rx: float) -> None:
        """A frame older than the newest one: it takes its slot if that is still open."""
        assert self._last_seq is not None
        n = self._n - (self._last_seq - f[7]) % SEQ_MOD
        held = self._held
        if held and n > self._n_out:
            if n in held:
                self.stats.drop("duplicate")
                return
            held[n] = (t_rx, self._checked(f))
            self.reordered += 1
            self.stats.flag("reordered")
            self._release(t_rx)
            return
        for lo, hi in self._lost:
            if lo <= n <= hi:
                self.stats.drop("late")  # its slot was bridged or passed over already
                return
        self.stats.drop("duplicate")

    def _emit(self, n: int, t_rx: float, f: _Frame) -> ImuSample:
        gx, gy, gz, ax, ay, az, status, seq = f
        valid = (status & STATUS_ALL_VALID) == STATUS_ALL_VALID
        clock = self.clock
        resets = clock.resets
        t = clock.date(n, t_rx)
        stats = self.stats
        if clock.resets != resets:
            stats.flag("clock_reset")
        stats.frames += 1
        stats.last_t = t
        gap, self._pend_gap = self._pend_gap, 0
        s = self._prev = ImuSample(
            t, self.dt, (gx, gy, gz), (ax, ay, az), seq, valid, gap, self.sensor
        )
        return s

    def _release(self, t_now: float, force: bool = False) -> None:
        """Hand out held frames in order up to the first hole still worth waiting for."""
        held = self._held
        q = self._q
        while held:
            m = self._n_out + 1
            got = held.pop(m, None)
            if got is not None:
                self._n_out = m
                if got[1] is None:
                    self._prev = None  # dropped on its values: nothing to bridge from
                else:
                    q.append(self._emit(m, got[0], got[1]))
                continue
            if (
                not force
                and self._n - m <= self.reorder_frames
                and t_now - self._hold_t0 <= self.reorder_s
            ):
                break  # frame m may still come
            # frames m .. nxt - 1 are lost
            nxt = min(held)
            k = nxt - m
            self.gaps += 1
            self.missing += k
            stats = self.stats
            stats.flag("gap")
            stats.flag("missing_frames", k)
            self._lost.append((m, nxt - 1))
            t_rx, f = held.pop(nxt)
            self._n_out = nxt
            prev = self._prev
            if f is None:
                self._pend_gap += k
                self._prev = None
                continue
            if prev is None or k > self.max_bridge:
                self._pend_gap += k
                q.append(self._emit(nxt, t_rx, f))
                continue
            s = self._emit(nxt, t_rx, f)
            q.extend(_bridge(prev, s, k))
            q.append(s)
            self.bridged += k
            stats.flag("bridged", k)
        if held:
            self._hold_t0 = min(v[0] for v in held.values())

    def _steps(self, seq: int, t_rx: float) -> int:
        """Return frames elapsed since the last one: the sequence step, unwrapped by time.

        0 means a repeated frame, -1 one that arrived after its successor.
        """
        if self._last_seq is None or self._last_rx is None:
            return 1
        d = (seq - self._last_seq) % SEQ_MOD
        elapsed = (t_rx - self._last_rx) * self.rate_hz
        if d == 0:
            if elapsed < SEQ_MOD / 2:
                return 0
            d = SEQ_MOD
        elif d > SEQ_MOD // 2 and elapsed < d / 4:
            return -1
        if elapsed > _LONG_SILENCE:
            # A long silence: the counter may have wrapped k times. Believe it only when the
            # receive times agree to a few frames; otherwise the host clock stepped.
            k = max(0, round((elapsed - d) / SEQ_MOD))
            if abs(elapsed - (d + k * SEQ_MOD)) <= max(3.0, 0.02 * self.rate_hz):
                d += k * SEQ_MOD
            else:
                self.stats.flag("unexplained_time_jump")
        return d
