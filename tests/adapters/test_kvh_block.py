"""KvhDecoder.feed_block gives what one feed per chunk gives: samples, counters and state."""

from __future__ import annotations

import math
import random
import struct

import pytest

from adapters.columns import ColumnBuilder
from adapters.kvh import KvhDecoder
from adapters.kvh_block import MIN_BLOCK
from adapters.kvh_frame import FRAME_LEN, encode_frame
from fusion.types import ImuSample
from tests.adapters.blocks import fed_in_blocks

RATE = 200.0


def _state(d: KvhDecoder) -> dict[str, object]:
    c = d.clock
    return {
        "stats": d.stats.as_dict(),
        "seq": (d._last_seq, d._last_rx, d._n, d._n_out, d._hold_t0),
        "bucket": (d._bucket.tokens, d._bucket.t) if d._bucket is not None else None,
        "clock": (c._t0, c._k, list(c._run), c.resets),
        "counts": (d.gaps, d.missing, d.bridged, d.reordered, d._pend_gap),
        "held": dict(d._held),
        "q": list(d._q),
        "prev": d._prev,
        "buf": bytes(d._buf),
        "junk": d._in_junk,
        "lost": list(d._lost),
    }


def _chunks(rng: random.Random, n: int) -> list[tuple[bytes, float]]:
    """Datagrams of a 200 Hz IMU with every kind of trouble now and then."""
    out: list[tuple[bytes, float]] = []
    seq = 0
    t = 1000.0
    pending: list[tuple[bytes, float]] = []
    for _ in range(n):
        t += 1.0 / RATE + rng.gauss(0.0, 2e-4)
        r = rng.random()
        g = (rng.uniform(-1e-3, 1e-3), rng.uniform(-1e-3, 1e-3), rng.uniform(-1e-3, 1e-3))
        a = (rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05))
        status = 0x77
        if r < 0.01:
            g = (math.nan, 0.0, 0.0)
        elif r < 0.02:
            g = (1.0, 0.0, 0.0)  # out of range
        elif r < 0.03:
            a = (0.0, 0.0, 1e3)
        elif r < 0.04:
            status = 0x70
        frame = encode_frame(g, a, seq, status=status)
        seq += 1
        r = rng.random()
        if r < 0.02:
            continue  # lost on the wire
        if r < 0.04:
            seq += rng.randrange(1, 15)  # a run lost
        elif r < 0.06:
            pending.append((frame, t))  # comes after its successor
            continue
        elif r < 0.07:
            out.append((frame, t))  # a duplicate
        elif r < 0.08:
            frame = frame[:10] + bytes([frame[10] ^ 0xFF]) + frame[11:]  # bad CRC
        elif r < 0.09:
            out.append((frame[:13], t))  # split in two chunks
            frame = frame[13:]
        elif r < 0.10:
            frame = b"junk" + frame
        elif r < 0.11:
            t += rng.choice((0.3, 2.0, 40.0))  # a silence (the counter may wrap)
        elif r < 0.12:
            for _ in range(rng.randrange(5, 40)):  # a burst: over rate
                out.append((encode_frame(g, a, seq), t))
                seq += 1
        elif r < 0.125:
            t -= 5.0  # the host clock steps back
        out.append((frame, t))
        if pending and rng.random() < 0.5:
            out.append(pending.pop(0))
    return out


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("reorder", [0, 2])
@pytest.mark.parametrize("rate_factor", [None, 1.1])
def test_block_equals_record_by_record(seed: int, reorder: int, rate_factor: float | None) -> None:
    rng = random.Random(seed)
    chunks = _chunks(rng, 3000)
    one = KvhDecoder(RATE, "imu", max_rate_factor=rate_factor, reorder_frames=reorder)
    blk = KvhDecoder(RATE, "imu", max_rate_factor=rate_factor, reorder_frames=reorder)
    want = [one.feed(d, t) for d, t in chunks]
    got = fed_in_blocks(blk.feed_block, chunks, rng, (1, MIN_BLOCK - 1, MIN_BLOCK, 50, 300))
    assert got == want
    assert sum(map(len, got)) > 500
    assert _state(blk) == _state(one)
    assert blk.flush() == one.flush()
    # the same types and values: tuples of floats, equal, same repr
    s = next(s for ss in got for s in ss)
    w = next(s for ss in want for s in ss)
    assert type(s) is ImuSample and type(s.dtheta) is tuple and repr(s) == repr(w)


def test_clean_block_is_read_in_one_go() -> None:
    n = 256
    frames = [encode_frame((1e-5 * i, 0.0, -1e-5), (0.0, 1e-3, 0.049), i) for i in range(n)]
    ts = [i / RATE for i in range(n)]
    dec = KvhDecoder(RATE, "imu", max_rate_factor=1.1, reorder_frames=2)
    calls: list[float] = []
    feed = dec.feed

    def counted(data: bytes, t_rx: float) -> list[ImuSample]:
        calls.append(t_rx)
        return feed(data, t_rx)

    dec.feed = counted  # type: ignore[method-assign]
    out = dec.feed_block(frames, ts)
    assert calls == [0.0]  # only the first frame (no predecessor) goes through feed
    assert [len(o) for o in out] == [1] * n
    assert [o[0].seq for o in out] == [i % 128 for i in range(n)]
    assert out[5][0].dtheta[0] == struct.unpack(">f", struct.pack(">f", 5e-5))[0]
    assert dec.stats.frames == n and dec.stats.bytes == FRAME_LEN * n
    assert dec._prev is out[-1][0]


def test_column_builder_matches_constructor() -> None:
    b = ColumnBuilder(ImuSample)
    objs = b.build(2, t=[1.0, 2.0], dt=0.005, dtheta=[(1.0, 2.0, 3.0)] * 2, dvel=[(0.0,) * 3] * 2)
    assert objs == [
        ImuSample(1.0, 0.005, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0)),
        ImuSample(2.0, 0.005, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0)),
    ]
    assert all(type(o) is ImuSample for o in objs)
    with pytest.raises(TypeError):
        b.build(1, t=[1.0], dt=0.005, dtheta=[(0.0,) * 3])  # no dvel
    with pytest.raises(TypeError):
        b.build(1, bogus=1)
    with pytest.raises(ValueError):
        b.build(2, t=[1.0], dt=0.005, dtheta=[(0.0,) * 3] * 2, dvel=[(0.0,) * 3] * 2)
