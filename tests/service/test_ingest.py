"""Live ingest over real UDP sockets: capture, decode, health counters; replay sees the same."""

from __future__ import annotations

import asyncio
import itertools
import socket
import time
from pathlib import Path

import httpx

from adapters.kvh import encode_frame
from adapters.nmea import encode_gga, encode_gst, encode_rmc
from api_schema.config import FeedNavConfig
from service.app import Service
from service.capture import CaptureReader
from service.decoders import DecoderBank
from tests.service.netutil import service_config


def port_of(cfg: FeedNavConfig, name: str) -> int:
    s = next(x for x in cfg.sensors if x.name == name)
    return int(s.transport.rsplit(":", 1)[1])


async def test_udp_sensors_are_captured_decoded_and_counted(tmp_path: Path) -> None:
    cfg = service_config(tmp_path, sensors=True)
    # only the two UDP streams this test plays; the others stay disabled
    raw = cfg.model_dump(mode="python")
    for s in raw["sensors"]:
        s["enabled"] = s["name"] in ("imu_cabin", "gnss1")
    cfg = FeedNavConfig.model_validate(raw)
    svc = Service(cfg, api_key=None)
    assert await svc.start(asyncio.Event())
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        imu = ("127.0.0.1", port_of(cfg, "imu_cabin"))
        gnss = ("127.0.0.1", port_of(cfg, "gnss1"))
        await asyncio.sleep(0.2)
        t0 = time.time()
        n_imu = 300
        for i in range(n_imu):
            tx.sendto(encode_frame((1e-6, 0.0, 0.0), (0.0, 0.0, 0.049), i), imu)
            if i == 100:
                tx.sendto(b"\xfe\x81\xff\x55garbage-that-fails-the-crc-check-xxxxxxxx", imu)
            if i % 10 == 0:
                t = t0 + i / 200
                tx.sendto(
                    encode_gga(t, 25.65, 106.85, 1300.0, -30.0, 4)
                    + encode_gst(t, 0.006, 0.006, 0.009)
                    + encode_rmc(t, 25.65, 106.85, 0.01, 45.0),
                    gnss,
                )
            await asyncio.sleep(0.005)
        await asyncio.sleep(0.3)
        async with httpx.AsyncClient(base_url=svc.rest_url) as c:
            h = (await c.get("/health")).json()
        by = {s["name"]: s for s in h["sensors"]}
        assert by["imu_cabin"]["connected"] and by["imu_cabin"]["frames"] == n_imu
        assert sum(by["imu_cabin"]["bad_frames"].values()) >= 1
        assert by["imu_cabin"]["rate_hz"] > 20
        assert by["gnss1"]["frames"] >= 29
        assert h["fusion"]["processed"] >= n_imu + 29
    finally:
        tx.close()
        await svc.shutdown()
    assert svc.capture is not None
    r = CaptureReader.open(svc.capture.path)
    recs = list(r.records())
    assert sum(1 for x in recs if x.stream == "imu_cabin") == n_imu + 1
    assert all(a.t <= b.t for a, b in itertools.pairwise(recs))
    bank = DecoderBank(FeedNavConfig.model_validate(r.config))
    live_samples = svc.fusion.stats.processed
    replayed = sum(len(bank.feed(x.stream, x.dir, x.data, x.t)) for x in recs)
    # the GNSS decoder holds the last epoch until the next one starts
    assert replayed == live_samples
