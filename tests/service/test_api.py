"""REST API on a real uvicorn and a real Zenoh session: endpoints, auth, validation, limits."""

from __future__ import annotations

import asyncio
import json
import tomllib
from collections.abc import AsyncIterator
from pathlib import Path

import httpx
import pytest

from fusion.types import Mode, NavEstimate
from service.app import Service
from service.settings import SECRET_MASK, load_config, save_config
from tests.service.netutil import service_config

KEY = "k3y-for-tests"


def estimate(body: str, t: float, mode: Mode = Mode.GNSS_INS) -> NavEstimate:
    return NavEstimate(
        t=t,
        body=body,
        pos_F=(1.0, 2.0, 160.0),
        vel_F=(0.01, 0.0, 0.0),
        quat_FB=(1.0, 0.0, 0.0, 0.0),
        ypr_deg=(0.0, 0.0, 0.0),
        sigma_pos_m=(0.01, 0.01, 0.01),
        sigma_att_deg=(0.05, 0.05, 0.05),
        mode=mode,
        sources=("gnss1",),
        aiding_age_s=0.02,
    )


@pytest.fixture
async def svc(tmp_path: Path) -> AsyncIterator[Service]:
    cfg = service_config(tmp_path, rest={"max_body_bytes": 20000})
    path = tmp_path / "feednav.toml"
    save_config(cfg, path)
    s = Service(cfg, config_path=path, api_key=KEY)
    stop = asyncio.Event()
    assert await s.start(stop)
    try:
        yield s
    finally:
        await s.shutdown()


def client(s: Service) -> httpx.AsyncClient:
    return httpx.AsyncClient(base_url=s.rest_url, timeout=5.0)


async def test_probes_health_metrics_docs(svc: Service) -> None:
    async with client(svc) as c:
        assert (await c.get("/livez")).json() == {"alive": True}
        r = await c.get("/readyz")
        assert r.status_code == 200 and r.json() == {"ready": True}
        h = (await c.get("/health")).json()
        assert h["ready"] is True and h["instance"] == svc.instance
        assert "longest_step_s" in h["fusion"] and h["zenoh"]["open"] is True
        m = await c.get("/metrics")
        assert m.status_code == 200 and m.headers["content-type"].startswith("text/plain")
        assert "feednav_ready 1.0" in m.text
        assert "feednav_fusion_step_seconds_bucket" in m.text
        assert "feednav_loop_lag_seconds_bucket" in m.text
        assert 'feednav_pose_age_seconds_count{body="cabin"}' in m.text
        assert h["fusion"]["loop_lag"]["n"] >= 0
        assert (await c.get("/docs")).status_code == 200
        paths = (await c.get("/openapi.json")).json()["paths"]
        assert {"/health", "/pose/{body}", "/config", "/metrics"} <= set(paths)
        assert (await c.get("/pose/nothing")).status_code == 422
        page = await c.get("/")  # the operator view's router, mounted on the same app
        assert page.status_code == 200 and "text/html" in page.headers["content-type"]


async def test_pose_503_until_valid(svc: Service) -> None:
    async with client(svc) as c:
        r = await c.get("/pose/cabin")
        assert r.status_code == 503 and r.json()["pose"] is None
        svc._on_estimate(estimate("cabin", 100.0, Mode.ALIGNING), 0)
        r = await c.get("/pose/cabin")
        assert r.status_code == 503 and r.json()["pose"]["mode"] == "aligning"
        svc._on_estimate(estimate("cabin", 100.02), 1)
        r = await c.get("/pose/cabin")
        assert r.status_code == 200
        p = r.json()
        assert p["seq"] == 1 and p["t"] == 100.02 and p["position"]["z"] == 160.0
        assert p["mode"] == "gnss_ins" and p["sources"] == ["gnss1"]
        assert (await c.get("/pose/stewart")).status_code == 503


async def test_config_auth_and_validation(svc: Service) -> None:
    assert svc.config_path is not None
    before_file = svc.config_path.read_bytes()
    async with client(svc) as c:
        cur = (await c.get("/config")).json()
        assert cur["output"]["instance"] == svc.instance
        bad = json.loads(json.dumps(cur))
        bad["filter"]["gate_probability"] = 7.0
        good = json.loads(json.dumps(cur))
        good["filter"]["gate_probability"] = 0.999
        assert (await c.put("/config", json=good)).status_code == 401
        r = await c.put("/config", json=good, headers={"X-API-Key": "wrong"})
        assert r.status_code == 403
        r = await c.put("/config", json=good, headers={"Authorization": "Bearer nope"})
        assert r.status_code == 403
        auth = {"Authorization": f"Bearer {KEY}"}
        r = await c.put("/config", json=bad, headers=auth)
        assert r.status_code == 422
        assert any(p.startswith("filter.gate_probability") for p in r.json()["detail"])
        r = await c.put("/config", content=b"{not json", headers=auth)
        assert r.status_code == 422
        # nothing changed by the refused requests
        assert (await c.get("/config")).json() == cur
        assert svc.config_path.read_bytes() == before_file
        old_pipeline = svc.pipeline
        r = await c.put("/config", json=good, headers={"X-API-Key": KEY})
        assert r.status_code == 200, r.text
        assert svc.pipeline is not old_pipeline and svc.fusion.pipeline is svc.pipeline
        assert svc.running.filter.gate_probability == 0.999
        res = r.json()
        assert res["changed"] == ["filter"] and res["applied"] == ["filter"]
        assert res["restart_required"] == []
        assert (await c.get("/config")).json()["filter"]["gate_probability"] == 0.999
        on_disk = tomllib.loads(svc.config_path.read_text())
        assert on_disk["filter"]["gate_probability"] == 0.999
        assert load_config(svc.config_path, environ={}) == svc.config
        slower = json.loads(json.dumps(good))
        slower["output"]["pose_rate_hz"] = 20.0
        r = await c.put("/config", json=slower, headers=auth)
        assert r.status_code == 200 and r.json()["restart_required"] == ["output"]
        assert svc.running.output.pose_rate_hz == 50.0 and svc.config.output.pose_rate_hz == 20.0
    assert [p.name for p in svc.config_path.parent.glob(".feednav.toml.*")] == []


async def test_body_size_limit(svc: Service) -> None:
    auth = {"X-API-Key": KEY}
    async with client(svc) as c:
        big = b"{" + b" " * 30000 + b"}"
        r = await c.put("/config", content=big, headers=auth)
        assert r.status_code == 413

        async def chunks() -> AsyncIterator[bytes]:
            for _ in range(30):
                yield b" " * 1000

        r = await c.put("/config", content=chunks(), headers=auth)
        assert r.status_code == 413
        assert (await c.get("/livez")).status_code == 200


async def test_writes_refused_without_configured_key(tmp_path: Path) -> None:
    raw = service_config(tmp_path).model_dump(mode="python")
    raw["rest"]["api_key"] = "inline-but-not-resolved"
    from api_schema.config import FeedNavConfig

    s = Service(FeedNavConfig.model_validate(raw), api_key=None)
    assert await s.start(asyncio.Event())
    try:
        async with client(s) as c:
            cur = (await c.get("/config")).json()
            assert cur["rest"]["api_key"] == SECRET_MASK
            assert "inline-but-not-resolved" not in json.dumps(cur)
            r = await c.put("/config", json=cur, headers={"X-API-Key": "anything"})
            assert r.status_code == 403
            assert "no API key" in r.json()["detail"]
    finally:
        await s.shutdown()


async def test_taken_port_is_a_clear_error(tmp_path: Path) -> None:
    import socket

    blocker = socket.socket()
    blocker.bind(("127.0.0.1", 0))
    blocker.listen(1)
    port = blocker.getsockname()[1]
    s = Service(service_config(tmp_path, rest={"port": port}), api_key=None)
    try:
        with pytest.raises(RuntimeError, match=f"REST cannot listen on 127.0.0.1:{port}"):
            await s.start(asyncio.Event())
    finally:
        await s.shutdown()
        blocker.close()
    assert s.capture is not None and s.capture.closed
