"""Per-frame decoding cost of the adapters' codecs (figures for the README).

Run: .venv/bin/python bench/bench_adapters.py
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path

from adapters.actuators import ActuatorDecoder, encode_actuators
from adapters.geocom import GeoComCaptureDecoder, encode_reply, encode_request
from adapters.kvh import KvhDecoder, encode_frame
from adapters.nmea import (
    NmeaDecoder,
    NmeaSentenceDecoder,
    encode_gga,
    encode_gst,
    encode_rmc,
    encode_vtg,
)

T0 = 1582616330.0


def _nmea_stream(epochs: int) -> list[bytes]:
    out = []
    for k in range(epochs):
        t = T0 + 0.05 * k
        lat, lon = 25.6529389 + 1e-8 * k, 106.8565944
        out.append(
            encode_gga(t, lat, lon, 1138.7, -30.2, 4)
            + encode_gst(t, 0.006, 0.006, 0.0085)
            + encode_rmc(t, lat, lon, 0.0097, 45.0)
            + encode_vtg(45.0, 0.0097)
        )
    return out


def bench_nmea(epochs: int = 5000) -> None:
    chunks = _nmea_stream(epochs)
    n = 4 * epochs
    for label, fast in (("fast path", True), ("pynmeagps", False)):
        dec = NmeaSentenceDecoder(fast=fast)
        t = time.perf_counter()
        for c in chunks:
            dec.feed(c, 0.0)
        dt = time.perf_counter() - t
        print(f"NMEA sentence decode, {label}: {dt / n * 1e6:.1f} us/sentence")
        ep = NmeaDecoder("a", fast=fast)
        t = time.perf_counter()
        for i, c in enumerate(chunks):
            ep.feed(c, T0 + 0.05 * i)
        dt = time.perf_counter() - t
        print(
            f"NMEA epoch decode (GnssFix), {label}: {dt / n * 1e6:.1f} us/sentence, "
            f"370k sentences in {dt / n * 370e3:.1f} s"
        )


def bench_kvh(frames: int = 20000) -> None:
    data = b"".join(
        encode_frame((1e-5 * math.sin(i), 2e-5, 3e-5), (0.0, 0.0, 0.049), i) for i in range(frames)
    )
    dec = KvhDecoder(200.0, "imu")
    t = time.perf_counter()
    for i in range(0, len(data), 36 * 4):
        dec.feed(data[i : i + 36 * 4], T0 + i / 36 / 200.0)
    dt = time.perf_counter() - t
    print(f"KVH decode: {dt / frames * 1e6:.1f} us/frame ({frames / dt:.0f} frames/s)")
    # one frame per datagram, with the service's rate limit (DecoderBank's IMU decoders)
    frame_list = [data[i : i + 36] for i in range(0, len(data), 36)]
    dec = KvhDecoder(200.0, "imu", max_rate_factor=1.1)
    t = time.perf_counter()
    for i, f in enumerate(frame_list):
        dec.feed(f, T0 + i / 200.0)
    dt = time.perf_counter() - t
    print(f"KVH decode, one frame per datagram: {dt / frames * 1e6:.1f} us/frame")


def bench_actuators(n: int = 20000) -> None:
    msgs = [
        encode_actuators(T0 + 0.02 * i, (0.01 * math.sin(i), -0.02), [2.6 + 1e-4 * i] * 6)
        for i in range(n)
    ]
    dec = ActuatorDecoder()
    t = time.perf_counter()
    for i, m in enumerate(msgs):
        dec.feed(m, T0 + 0.02 * i)
    dt = time.perf_counter() - t
    print(f"actuator JSON decode: {dt / n * 1e6:.1f} us/message")


def bench_capture(n: int = 50000) -> None:
    from service.capture import CaptureReader, CaptureWriter

    frame = encode_frame((1e-5, 2e-5, 3e-5), (0.0, 0.0, 0.049), 0)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "c.jsonl"
        w = CaptureWriter(path, {}, fsync=False)
        for i in range(n):
            w.write(T0 + i / 200.0, "imu_cabin", "rx", frame)
        w.close()
        t = time.perf_counter()
        got = sum(1 for _ in CaptureReader.open(path).records())
        dt = time.perf_counter() - t
    print(f"capture read (36-byte records): {dt / got * 1e6:.1f} us/record")


def bench_geocom(n: int = 5000) -> None:
    dec = GeoComCaptureDecoder("ts1", 0.01)
    t = time.perf_counter()
    for i in range(n):
        tr = i % 32767 + 1
        dec.feed(encode_request(2108, [100, 1], tr), T0 + i, "tx")
        dec.feed(encode_reply(0, [1.234, 1.4, 150.123456], tr), T0 + i + 0.2, "rx")
    dt = time.perf_counter() - t
    print(f"GeoCOM capture decode (request + reply, with encoding): {dt / n * 1e6:.1f} us/pair")


if __name__ == "__main__":
    bench_nmea()
    bench_kvh()
    bench_actuators()
    bench_geocom()
    bench_capture()
