"""Live mode on loopback: UDP sensors, a GeoCOM instrument server, silencing a sensor."""

from __future__ import annotations

import asyncio
import random
import socket
import time
from pathlib import Path

import pytest

from adapters.geocom import GeoComDriver
from adapters.kvh import KvhDecoder
from adapters.nmea import NmeaDecoder
from api_schema.config import FeedNavConfig, TotalStationSensor
from api_schema.defaults import default_config
from simulator.emit import scenario_config
from simulator.live import LiveControl, run_live
from simulator.scenario import Scenario

FAST_TS = """
base = "paper"
name = "paper-fast-ts"
[ts]
mode = "fast"
"""


def _bind_all(cfg: FeedNavConfig) -> dict[str, socket.socket]:
    socks: dict[str, socket.socket] = {}
    for s in cfg.sensors:
        if s.transport.startswith("udp://"):
            host, port = s.transport[6:].split(":")
            so = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            so.bind((host, int(port)))
            so.setblocking(False)
            socks[s.name] = so
    return socks


def _free_layout(scn: Scenario) -> tuple[FeedNavConfig, dict[str, socket.socket]]:
    for _ in range(20):
        base = random.randrange(20000, 60000, 100)
        cfg = scenario_config(scn, default_config(base_port=base))
        try:
            socks = _bind_all(cfg)
            with socket.socket() as probe:
                probe.bind(("127.0.0.1", base + 21))
            return cfg, socks
        except OSError:
            continue
    pytest.skip("no free loopback ports")


async def test_live_streams_sensors_and_answers_geocom(tmp_path: Path) -> None:
    path = tmp_path / "fast.toml"
    path.write_text(FAST_TS)
    scn = Scenario.load(str(path))
    cfg, socks = _free_layout(scn)
    stop = asyncio.Event()
    ctl = LiveControl(tmp_path / "silenced.txt")
    task = asyncio.create_task(run_live(str(path), cfg, stop, seed=1, control=ctl, track_s=60.0))
    imu = KvhDecoder(200.0, "imu_cabin")
    gnss = NmeaDecoder("gnss1")
    counts: dict[str, int] = {n: 0 for n in socks}
    obs = []
    try:
        ts = next(s for s in cfg.sensors if isinstance(s, TotalStationSensor))
        host, port = ts.transport[6:].split(":")
        for _ in range(100):  # the server listens once the truth is built
            try:
                reader, writer = await asyncio.open_connection(host, int(port))
                break
            except OSError:
                await asyncio.sleep(0.1)
        else:
            pytest.fail("no GeoCOM server")
        drv = GeoComDriver(
            ts.name,
            instrument_delay_s=ts.instrument_delay_s,
            reply_timeout_s=ts.reply_timeout_s,
            on_samples=obs.extend,
        )
        dtask = asyncio.create_task(drv.run(reader, writer))
        fixes = []

        async def pump(seconds: float) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                for name, so in socks.items():
                    while True:
                        try:
                            data = so.recv(65536)
                        except BlockingIOError:
                            break
                        counts[name] += 1
                        if name == "imu_cabin":
                            imu.feed(data, time.time())
                        elif name == "gnss1":
                            fixes.extend(gnss.feed(data, time.time()))
                await asyncio.sleep(0.005)

        await pump(3.0)
        assert counts["imu_cabin"] > 200 and imu.stats.dropped == {}
        assert fixes and abs(fixes[-1].t - time.time()) < 1.0  # NMEA carries UTC of now
        assert counts["actuators"] > 50 and counts["weather"] >= 1
        assert len(obs) >= 5 and obs[-1].slope_m > 50.0
        # silence gnss1 through the control file, then resume it
        (tmp_path / "silenced.txt").write_text("gnss1\n")
        await pump(0.5)
        before = counts["gnss1"]
        await pump(1.0)
        assert counts["gnss1"] == before and counts["gnss2"] > 0
        (tmp_path / "silenced.txt").write_text("")
        await pump(1.0)
        assert counts["gnss1"] > before
        drv.stop()
        dtask.cancel()
        with pytest.raises(asyncio.CancelledError):
            await dtask
        writer.close()
        await writer.wait_closed()
    finally:
        stop.set()
        await asyncio.wait_for(task, 10.0)
        for so in socks.values():
            so.close()
