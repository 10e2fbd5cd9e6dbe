"""Zenoh side of the service against a second, real session on loopback (multicast off)."""

from __future__ import annotations

import asyncio
import json
import queue
import threading
import time
from pathlib import Path

import zenoh

from adapters.actuators import encode_actuators
from fusion.types import Mode, NavEstimate
from service.app import Service
from service.capture import CaptureReader
from service.decoders import ZENOH_ACTUATORS_STREAM
from tests.service.netutil import (
    free_port,
    service_config,
    zenoh_client_config,
    zenoh_router_config,
)


def estimate(body: str, t: float) -> NavEstimate:
    return NavEstimate(
        t=t,
        body=body,
        pos_F=(0.5, -0.25, 160.5),
        vel_F=(0.0, 0.0, 0.0),
        quat_FB=(1.0, 0.0, 0.0, 0.0),
        ypr_deg=(0.0, 0.0, 0.0),
        sigma_pos_m=(0.01, 0.01, 0.01),
        sigma_att_deg=(0.05, 0.05, 0.05),
        mode=Mode.TS_INS,
    )


async def wait_for(cond: object, timeout: float = 10.0) -> None:
    t_end = time.monotonic() + timeout
    while not cond():  # type: ignore[operator]
        if time.monotonic() > t_end:
            raise AssertionError("condition not reached")
        await asyncio.sleep(0.05)


async def test_health_get_liveliness_actuators(tmp_path: Path) -> None:
    port = free_port()
    cfg = service_config(tmp_path, zenoh_port=port)
    svc = Service(cfg, api_key=None)
    peer = await asyncio.to_thread(zenoh.open, zenoh_client_config(f"tcp/127.0.0.1:{port}"))
    alive: queue.Queue[tuple[str, str]] = queue.Queue()
    health: queue.Queue[dict[str, object]] = queue.Queue()
    keys = svc.keys
    tok_sub = peer.liveliness().declare_subscriber(
        keys.liveliness_all, lambda s: alive.put((str(s.kind), str(s.key_expr))), history=True
    )
    h_sub = peer.declare_subscriber(
        keys.health, lambda s: health.put(json.loads(s.payload.to_bytes()))
    )
    try:
        assert await svc.start(asyncio.Event())
        kind, key = await asyncio.to_thread(alive.get, True, 10)
        assert kind == "SampleKind.PUT" and key == keys.liveliness(svc.instance)
        # health at 1 Hz
        first = await asyncio.to_thread(health.get, True, 5)
        t0 = time.monotonic()
        second = await asyncio.to_thread(health.get, True, 5)
        assert 0.5 < time.monotonic() - t0 < 2.0
        assert first["instance"] == svc.instance and second["ready"] is True
        # get before any pose: an error reply; after: the last pose
        replies = await asyncio.to_thread(lambda: list(peer.get(keys.cabin_pose, timeout=5.0)))
        assert len(replies) == 1 and replies[0].err is not None
        svc._on_estimate(estimate("cabin", 1000.0), 0)
        svc._on_estimate(estimate("cabin", 1000.02), 1)
        replies = await asyncio.to_thread(lambda: list(peer.get(keys.cabin_pose, timeout=5.0)))
        assert len(replies) == 1 and replies[0].ok is not None
        got = json.loads(replies[0].ok.payload.to_bytes())
        assert got["seq"] == 1 and got["t"] == 1000.02 and got["body"] == "cabin"
        # actuator messages from a controller reach the capture as their own stream
        msg = encode_actuators(1000.0, (0.01, -0.02), (2.6, 2.61, 2.59, 2.6, 2.6, 2.6))
        pub = peer.declare_publisher(keys.actuators)
        await wait_for(lambda: svc.bus.info().get("peers", 0) >= 1)
        for _ in range(3):
            pub.put(msg)
        await wait_for(lambda: svc.bus.actuator_msgs >= 3)
        pub.undeclare()
    finally:
        await svc.shutdown()
    kind, key = await asyncio.to_thread(alive.get, True, 10)
    assert kind == "SampleKind.DELETE" and key == keys.liveliness(svc.instance)
    tok_sub.undeclare()
    h_sub.undeclare()
    await asyncio.to_thread(peer.close)
    assert svc.capture is not None
    recs = [
        r
        for r in CaptureReader.open(svc.capture.path).records()
        if r.stream == ZENOH_ACTUATORS_STREAM
    ]
    assert [r.data for r in recs] == [msg] * 3
    st = svc.bank.stats(ZENOH_ACTUATORS_STREAM)
    assert st is not None and st.frames == 3


async def test_client_waits_for_its_router(tmp_path: Path) -> None:
    port = free_port()
    cfg = service_config(
        tmp_path, output={"mode": "client", "listen": [], "connect": [f"tcp/127.0.0.1:{port}"]}
    )
    svc = Service(cfg, api_key=None)
    stop = asyncio.Event()
    started = asyncio.create_task(svc.start(stop))
    await asyncio.sleep(1.5)
    assert not started.done() and svc.bus.attempts >= 1 and not svc.ready
    router = await asyncio.to_thread(_router, port)
    got: queue.Queue[bytes] = queue.Queue()
    sub = router.declare_subscriber(svc.keys.stewart_pose, lambda s: got.put(s.payload.to_bytes()))
    try:
        assert await asyncio.wait_for(started, 20.0)
        assert svc.bus.info()["routers"] == 1
        await asyncio.sleep(0.3)
        svc._on_estimate(estimate("stewart", 5.0), 0)
        p = json.loads(await asyncio.to_thread(got.get, True, 5))
        assert p["body"] == "stewart" and p["mode"] == "ts_ins"
    finally:
        await svc.shutdown()
        sub.undeclare()
        await asyncio.to_thread(router.close)


async def test_stop_while_client_waits(tmp_path: Path) -> None:
    cfg = service_config(
        tmp_path,
        output={"mode": "client", "listen": [], "connect": [f"tcp/127.0.0.1:{free_port()}"]},
    )
    svc = Service(cfg, api_key=None)
    stop = asyncio.Event()
    task = asyncio.create_task(svc.run(stop))
    await asyncio.sleep(0.8)
    t0 = time.monotonic()
    stop.set()
    await asyncio.wait_for(task, 10.0)
    assert time.monotonic() - t0 < 5.0
    assert not svc.ready and threading.active_count() >= 1


async def test_readme_controller_example_receives_poses(tmp_path: Path) -> None:
    import re
    import subprocess
    import sys

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    code = re.search(r"A controller in ten lines.*?```python\n(.*?)```", readme, re.S)
    assert code is not None
    port = free_port()
    src = code.group(1).replace("tcp/127.0.0.1:7447", f"tcp/127.0.0.1:{port}")
    src = src.replace("time.sleep(10)", "time.sleep(4)")
    svc = Service(service_config(tmp_path, zenoh_port=port), api_key=None)
    assert await svc.start(asyncio.Event())
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-c", src, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    )
    try:
        for i in range(150):
            svc._on_estimate(estimate("cabin", 2000.0 + 0.02 * i), i)
            await asyncio.sleep(0.02)
        out, _ = await asyncio.wait_for(proc.communicate(), 20)
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
        await svc.shutdown()
    lines = [ln for ln in out.decode().splitlines() if ln.startswith("cabin ")]
    assert len(lines) > 20, out.decode()
    assert "ts_ins" in lines[-1] and "'z': 160.5" in lines[-1]


def _router(port: int) -> zenoh.Session:
    return zenoh.open(zenoh_router_config(f"tcp/127.0.0.1:{port}"))


async def test_client_comes_back_after_its_router_restarts(tmp_path: Path) -> None:
    port = free_port()
    router = await asyncio.to_thread(_router, port)
    cfg = service_config(
        tmp_path, output={"mode": "client", "listen": [], "connect": [f"tcp/127.0.0.1:{port}"]}
    )
    svc = Service(cfg, api_key=None)
    assert await svc.start(asyncio.Event())
    try:
        await asyncio.to_thread(router.close)
        await wait_for(lambda: svc.bus.info().get("routers") == 0)
        router = await asyncio.to_thread(_router, port)
        got: queue.Queue[bytes] = queue.Queue()
        sub = router.declare_subscriber(
            svc.keys.cabin_pose, lambda s: got.put(s.payload.to_bytes())
        )
        await wait_for(lambda: svc.bus.info().get("routers") == 1, timeout=20)
        i = 0
        while got.qsize() < 3 and i < 500:
            svc._on_estimate(estimate("cabin", 10.0 + 0.02 * i), i)
            i += 1
            await asyncio.sleep(0.02)
        assert got.qsize() >= 3
        sub.undeclare()
    finally:
        await svc.shutdown()
        await asyncio.to_thread(router.close)
