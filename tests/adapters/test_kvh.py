"""The KVH decoder: resync, range checks, sequence gaps, the smoothed time, the rate limit."""

from __future__ import annotations

import itertools
import math
import random

import pytest

from adapters.kvh import HEADER, KvhDecoder, SeqClock, encode_frame


def _frames(n: int, rate: float, start_seq: int = 0) -> list[tuple[bytes, tuple[float, ...]]]:
    rng = random.Random(1)
    out = []
    for i in range(n):
        vals = tuple(rng.uniform(-1e-3, 1e-3) for _ in range(3)) + tuple(
            rng.uniform(-0.05, 0.05) for _ in range(3)
        )
        out.append((encode_frame(vals[:3], vals[3:], start_seq + i), vals))
    return out


def test_round_trip_in_random_chunks_with_garbage() -> None:
    rate = 200.0
    frames = _frames(300, rate)
    stream = b"\x00\xfe\x81junk"
    for f, _ in frames:
        stream += f
    rng = random.Random(2)
    dec = KvhDecoder(rate, "imu1")
    got = []
    pos = 0
    while pos < len(stream):
        n = rng.randint(1, 80)
        got += dec.feed(stream[pos : pos + n], 1000.0 + pos / (36 * rate))
        pos += n
    assert len(got) == 300
    for s, (_, vals) in zip(got, frames, strict=True):
        assert s.sensor == "imu1" and s.dt == pytest.approx(1 / rate)
        for a, b in zip(s.dtheta + s.dvel, vals, strict=True):
            assert a == pytest.approx(b, rel=1e-6, abs=1e-12)
    assert dec.stats.frames == 300 and dec.stats.dropped.get("garbage") == 1
    assert dec.stats.bytes == len(stream)
    assert all(s.gap == 0 for s in got)


def test_bad_crc_resyncs_on_next_header() -> None:
    frames = [f for f, _ in _frames(5, 100.0)]
    bad = bytearray(frames[1])
    bad[10] ^= 0x40
    stream = frames[0] + bytes(bad) + frames[2] + frames[3] + frames[4]
    dec = KvhDecoder(100.0, "imu")
    got = dec.feed(stream, 10.0)
    assert [s.seq for s in got] == [0, 2, 3, 4]
    assert dec.stats.dropped == {"crc": 1}
    assert got[1].gap == 1


def test_header_inside_payload_does_not_lose_frames() -> None:
    # A delta angle whose float32 bytes contain the header must not confuse the resync.
    f0 = encode_frame((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0)
    tricky = HEADER + b"\x00" * 5
    stream = tricky + f0 + encode_frame((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1)
    dec = KvhDecoder(100.0, "imu")
    assert [s.seq for s in dec.feed(stream, 1.0)] == [0, 1]


@pytest.mark.parametrize(
    ("dtheta", "dvel", "reason"),
    [
        ((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0), "nan"),
        ((0.0, 0.0, 0.0), (0.0, math.inf, 0.0), "nan"),
        ((math.radians(401.0) / 200.0, 0.0, 0.0), (0.0, 0.0, 0.0), "gyro_range"),
        ((0.0, 0.0, 0.0), (0.0, 0.0, -51.0 * 9.80665 / 200.0), "accel_range"),
    ],
)
def test_bad_values_dropped_by_reason(
    dtheta: tuple[float, float, float], dvel: tuple[float, float, float], reason: str
) -> None:
    dec = KvhDecoder(200.0, "imu")
    ok = encode_frame((0.0, 0.0, 0.0), (0.0, 0.0, 0.049), 0)
    got = dec.feed(ok + encode_frame(dtheta, dvel, 1) + encode_frame((0, 0, 0), (0, 0, 0), 2), 5.0)
    assert [s.seq for s in got] == [0, 2]
    assert dec.stats.dropped == {reason: 1}


def test_in_range_extremes_pass() -> None:
    dec = KvhDecoder(200.0, "imu")
    f = encode_frame((math.radians(399.0) / 200.0, 0, 0), (0, 0, 49.0 * 9.80665 / 200.0), 0)
    assert len(dec.feed(f, 1.0)) == 1


def test_status_bits() -> None:
    dec = KvhDecoder(100.0, "imu")
    stream = encode_frame((0, 0, 0), (0, 0, 0), 0) + encode_frame((0, 0, 0), (0, 0, 0), 1, 0x73)
    assert len(dec.feed(stream, 1.0)) == 1 and dec.stats.dropped == {"status": 1}
    keep = KvhDecoder(100.0, "imu", keep_invalid=True)
    got = keep.feed(stream, 1.0)
    assert [s.valid for s in got] == [True, False]


def test_sequence_gaps_and_wrap() -> None:
    rate = 100.0
    dec = KvhDecoder(rate, "imu")
    seqs = [125, 126, 127, 0, 1, 4, 5]
    got = []
    for i, q in enumerate(seqs):
        got += dec.feed(encode_frame((0, 0, 0), (0, 0, 0), q), 100.0 + i / rate)
    assert [s.gap for s in got] == [0, 0, 0, 0, 0, 2, 0]
    assert dec.stats.flagged["gap"] == 1 and dec.stats.flagged["missing_frames"] == 2


def test_long_outage_unwrapped_by_receive_time() -> None:
    rate = 100.0
    dec = KvhDecoder(rate, "imu")
    for i in range(50):
        dec.feed(encode_frame((0, 0, 0), (0, 0, 0), i), 10.0 + i / rate)
    # 300 frames are lost: the next one is number 350 (seq 350 % 128 = 94), 3.0 s later.
    got = dec.feed(encode_frame((0, 0, 0), (0, 0, 0), 350), 10.0 + 350 / rate)
    assert got[0].gap == 300
    assert got[0].t == pytest.approx(10.0 + 350 / rate, abs=2e-3)


def test_duplicate_and_reordered_frames_dropped() -> None:
    dec = KvhDecoder(100.0, "imu")
    f = [encode_frame((0, 0, 0), (0, 0, 0), i) for i in range(4)]
    got = dec.feed(f[0] + f[1] + f[1] + f[3] + f[2], 1.0)
    assert [s.seq for s in got] == [0, 1, 3]
    assert dec.stats.dropped == {"duplicate": 1, "out_of_order": 1}


def test_jitter_is_smoothed() -> None:
    rate = 200.0
    rng = random.Random(3)
    dec = KvhDecoder(rate, "imu")
    errs = []
    raw = []
    t0 = 1.7e9
    for i in range(4000):
        t_true = t0 + i / rate
        lat = 0.002 + rng.expovariate(1 / 0.003)
        got = dec.feed(encode_frame((0, 0, 0), (0, 0, 0), i), t_true + lat)
        errs.append(got[0].t - t_true)
        raw.append(lat)
    tail = errs[1000:]
    mean = sum(tail) / len(tail)
    spread = max(tail) - min(tail)
    raw_spread = max(raw[1000:]) - min(raw[1000:])
    # The smoothed time carries the mean latency but hardly any of the jitter.
    assert mean == pytest.approx(0.005, abs=0.001)
    assert spread < raw_spread / 5
    steps = [b - a for a, b in itertools.pairwise(tail)]
    # Each frame moves the offset by at most gain * clip = 0.01 * 10 ms.
    assert max(abs(s) for s in steps) <= 0.01 * 0.010 + 1e-6


def test_decoder_counts_clock_resets() -> None:
    dec = KvhDecoder(100.0, "imu")
    for n in range(200):
        step = 3.0 if n >= 100 else 0.0
        dec.feed(encode_frame((0, 0, 0), (0, 0, 0), n), 50.0 + n / 100.0 + step)
    # the 3 s jump is not taken for 300 lost frames: no gap, one reset
    assert dec.stats.flagged == {"clock_reset": 1, "unexplained_time_jump": 1}
    assert dec.stats.dropped == {}


def test_stall_and_burst_does_not_reset() -> None:
    rate = 200.0
    clk = SeqClock(rate)
    for n in range(400):
        clk.date(n, n / rate)
    # 0.4 s stall, then the backlog arrives quickly.
    t = 400 / rate + 0.4
    for n in range(400, 600):
        t = max(t + 1 / 1000.0, n / rate)
        clk.date(n, t)
    assert clk.resets == 0


def test_never_raises_on_random_bytes() -> None:
    rng = random.Random(4)
    dec = KvhDecoder(200.0, "imu")
    good = encode_frame((0, 0, 0), (0, 0, 0), 0)
    for i in range(200):
        junk = bytes(rng.randrange(256) for _ in range(rng.randint(0, 100)))
        if i % 3 == 0:
            junk += HEADER + junk[:10]
        dec.feed(junk, float(i))
    assert len(dec.feed(good + encode_frame((0, 0, 0), (0, 0, 0), 1), 300.0)) >= 1


@pytest.mark.parametrize("rate", [200.0, 1000.0])
def test_oscillator_drift_is_followed(rate: float) -> None:
    # The IMU's clock runs 100 ppm fast: true frame times are n / (rate (1 + 1e-4)).
    rng = random.Random(7)
    dec = KvhDecoder(rate, "imu")
    worst = 0.0
    n_frames = int(20 * rate)
    for i in range(n_frames):
        t_true = 1.7e9 + i / (rate * (1 + 1e-4))
        got = dec.feed(encode_frame((0, 0, 0), (0, 0, 0), i), t_true + rng.uniform(0, 0.002))
        if i > n_frames // 2:
            worst = max(worst, abs(got[0].t - 0.001 - t_true))
    # steady lag of a first-order loop: drift per frame / gain = 1e-4 / rate / 0.01
    assert worst < 1e-4 / rate / 0.01 + 5e-4
    assert dec.clock.resets == 0


def _feed_at(dec: KvhDecoder, seqs: range, t0: float, spacing_s: float) -> int:
    """Feed one frame per seq, ``spacing_s`` apart from ``t0``; return the samples out."""
    n = 0
    for i, seq in enumerate(seqs):
        n += len(
            dec.feed(
                encode_frame((0.0, 0.0, 0.0), (0.0, 0.0, 0.049), seq % 128), t0 + i * spacing_s
            )
        )
    return n


def test_frames_held_by_a_stall_arrive_at_once_and_are_kept() -> None:
    """A host stall of 1.5 s: the 300 frames buffered meanwhile come in one burst."""
    dec = KvhDecoder(200.0, "imu", max_rate_factor=1.1)
    assert _feed_at(dec, range(0, 400), 0.0, 0.005) == 400
    # nothing read for 1.5 s, then the buffered frames (consecutive counters) all at once
    assert _feed_at(dec, range(400, 700), 2.0 + 1.5, 1e-6) == 300
    assert dec.stats.dropped.get("over_rate", 0) == 0


def test_a_flood_is_still_cut_to_the_rate() -> None:
    dec = KvhDecoder(200.0, "imu", max_rate_factor=1.1)
    assert _feed_at(dec, range(0, 400), 0.0, 0.005) == 400
    # ten times the rate for 2 s: the bucket's half second, then 1.1 x the rate
    out = _feed_at(dec, range(400, 4400), 2.0, 0.0005)
    assert 100 + 1.1 * 200 * 2.0 * 0.9 <= out <= 100 + 1.1 * 200 * 2.0 * 1.1 + 2
    assert dec.stats.dropped["over_rate"] == 4000 - out


def test_the_credit_of_a_silence_does_not_outlive_it() -> None:
    """Silent 10 s, then back at its rate: a later flood gets the usual half second only."""
    dec = KvhDecoder(200.0, "imu", max_rate_factor=1.1)
    assert _feed_at(dec, range(0, 400), 0.0, 0.005) == 400
    assert _feed_at(dec, range(2400, 2800), 12.0, 0.005) == 400
    out = _feed_at(dec, range(2800, 6800), 14.0, 0.0005)
    assert out <= 100 + 1.1 * 200 * 2.0 * 1.1 + 2


def test_a_burst_at_first_contact_is_kept() -> None:
    """The frames a socket buffered before the service first read it come at once."""
    dec = KvhDecoder(200.0, "imu", max_rate_factor=1.1)
    assert _feed_at(dec, range(0, 300), 5.0, 1e-6) == 300
    assert _feed_at(dec, range(300, 500), 5.01, 0.005) == 200
    assert dec.stats.dropped.get("over_rate", 0) == 0
