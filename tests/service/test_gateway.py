"""A gateway and a fusion instance in one process, over a real Zenoh link on loopback.

The gateway reads the static plant's sensors (UDP, and the GeoCOM dialogue over TCP) and
puts their chunks on ``<prefix>/raw/<sensor>``; the instance (``--via-gateway``: every sensor
``zenoh:<key>``) decodes them. Its capture holds the gateway's records, in the gateway's
order, with the gateway's times: so a replay of either capture gives the same poses.
"""

from __future__ import annotations

import asyncio
import time
from pathlib import Path
from typing import Any

import httpx

from api_schema.config import FeedNavConfig
from service.app import Service
from service.capture import CaptureReader
from service.commands.run import via_gateway
from service.gateway import Gateway
from tests.faults.harness import fault_config
from tests.faults.plant import Plant
from tests.service.netutil import free_port


def configs(tmp: Path) -> tuple[FeedNavConfig, FeedNavConfig]:
    base = fault_config(tmp)
    port = free_port()
    raw: dict[str, Any] = base.model_dump(mode="python")
    raw["output"].update({"listen": [f"tcp/127.0.0.1:{port}"], "instance": "gw-test"})
    raw["rest"]["port"] = 0
    raw["capture"]["directory"] = str(tmp / "gw")
    gw = FeedNavConfig.model_validate(raw)
    raw = base.model_dump(mode="python")
    raw["output"].update(
        {"listen": [], "connect": [f"tcp/127.0.0.1:{port}"], "instance": "fusion-test"}
    )
    raw["rest"]["port"] = 0
    raw["capture"]["directory"] = str(tmp / "fusion")
    return gw, via_gateway(FeedNavConfig.model_validate(raw))


async def test_instance_decodes_the_gateways_chunks(tmp_path: Path) -> None:
    gw_cfg, fn_cfg = configs(tmp_path)
    assert all(s.transport == f"zenoh:fast/feed/raw/{s.name}" for s in fn_cfg.sensors)
    fusion = Service(fn_cfg)
    gateway = Gateway(gw_cfg)
    plant = Plant(gw_cfg, seed=5)
    stop = asyncio.Event()
    stopped = False
    try:
        assert await gateway.start(stop)
        assert await fusion.start(stop)
        plant.start()
        t_end = time.monotonic() + 20.0
        while time.monotonic() < t_end:
            await asyncio.sleep(0.2)
            h = fusion.health()
            ts = next(s for s in h.sensors if s.name == "ts1")
            if ts.frames >= 5 and all(s.frames > 0 for s in h.sensors):
                break
        await asyncio.sleep(1.0)
        h = fusion.health()
        assert h.role == "single" and h.publishing
        for s in h.sensors:
            assert s.connected and s.state == "subscribed" and s.frames > 0, s
            assert "zenoh_lost" not in s.bad_frames, s
        assert h.zenoh["gateways"] == ["gw-test"]
        async with httpx.AsyncClient(base_url=gateway.rest_url) as c:
            gh = (await c.get("/health")).json()
            assert gh["role"] == "gateway" and gh["publishing"] is False and gh["ready"]
            assert (await c.get("/pose/cabin")).status_code == 503
            assert {s["name"] for s in gh["sensors"]} == {s.name for s in gw_cfg.sensors}
        await asyncio.to_thread(plant.stop)
        stopped = True
        await asyncio.sleep(0.5)  # the last chunks on their way
    finally:
        if not stopped:
            plant.stop()
        await fusion.shutdown()
        await gateway.shutdown()
    assert gateway.capture is not None and fusion.capture is not None
    g = list(CaptureReader.open(gateway.capture.path).records())
    f = list(CaptureReader.open(fusion.capture.path).records())
    assert len(f) > 1000
    # the instance subscribed before the gateway put its first chunk: the same records
    assert f == g[: len(f)] and len(g) - len(f) < 20
    assert {r.dir for r in f if r.stream == "ts1"} == {"rx", "tx"}  # the dialogue, both ways
    assert (
        CaptureReader.open(fusion.capture.path)
        .config["sensors"][0]["transport"]
        .startswith("zenoh:")
    )
