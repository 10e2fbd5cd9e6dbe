"""Cost of the operator page's live stream (figures for the README).

Per tick: bytes of one event and time to encode it for the reference layout (16 sensors,
two poses). Then ``--clients`` curl processes read ``/stream`` at 10 updates/s from a real
uvicorn for ``--seconds``; the server's CPU time per second of wall time is reported.

Run: .venv/bin/python bench/bench_stream.py [--clients 16] [--seconds 10]
"""

from __future__ import annotations

import argparse
import math
import shutil
import subprocess
import threading
import time
from typing import Any

import uvicorn
from fastapi import FastAPI

from api_schema.defaults import default_config
from api_schema.health import Health, NavigatorHealth, SensorHealth
from api_schema.pose import Attitude, Pose, Quaternion, Vector3
from service.stream import make_router, redact, to_json


def reference_snapshot() -> dict[str, Any]:
    cfg = default_config()
    t = time.time()
    poses = {
        b: Pose(
            body=b,
            seq=1234,
            t=t,
            position=Vector3(x=-7.55, y=-20.72, z=-156.45),
            velocity=Vector3(x=0.0097, y=0.0, z=0.0),
            attitude=Attitude(yaw=0.02, pitch=-3.76, roll=1.37),
            quaternion=Quaternion(w=1.0, x=0.0, y=0.0, z=0.0),
            sigma_position=Vector3(x=0.0018, y=0.0018, z=0.0025),
            sigma_attitude=Attitude(yaw=0.015, pitch=0.031, roll=0.031),
            mode="gnss_ins" if b == "cabin" else "ts_ins",
            sources=["gnss1", "gnss2", "gnss3", "gnss4", "gnss5", "gnss6"],
            aiding_age=0.03,
        ).model_dump(mode="json")
        for b in ("cabin", "stewart")
    }
    sensors = [
        SensorHealth(
            name=s.name,
            kind=s.kind,
            connected=True,
            state="connected",
            frames=123456,
            bad_frames={"crc": 3},
            last_sample_age=0.01,
            rate_hz=20.0,
            nominal_rate_hz=20.0,
        )
        for s in cfg.sensors
    ]
    health = Health(
        t=t,
        instance="feednav-1",
        ready=True,
        uptime_s=3600.0,
        navigators=[
            NavigatorHealth(body="cabin", mode="gnss_ins", mode_since=t - 100),
            NavigatorHealth(body="stewart", mode="ts_ins", mode_since=t - 100),
        ],
        sensors=sensors,
        zenoh={"mode": "peer", "open": True, "peers": 1, "routers": 0},
    )
    return {
        "t": t,
        "poses": poses,
        "health": health.model_dump(mode="json"),
        "config": cfg.model_dump(mode="json"),
    }


def encode_cost(n: int = 2000) -> tuple[int, int, float]:
    snap = reference_snapshot()
    config = snap.pop("config")
    data = to_json(snap)
    t0 = time.perf_counter()
    for _ in range(n):
        to_json(snap)
    per = (time.perf_counter() - t0) / n
    return len(data), len(to_json(redact(config))), per


def serve_clients(clients: int, seconds: float) -> tuple[float, int]:
    snap = reference_snapshot()
    router = make_router(lambda: snap, 10.0, max_streams=max(clients, 1))
    app = FastAPI()
    app.include_router(router)
    server = uvicorn.Server(
        uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning", lifespan="off")
    )
    th = threading.Thread(target=server.run, daemon=True)
    th.start()
    while not server.started:
        time.sleep(0.01)
    port = server.servers[0].sockets[0].getsockname()[1]
    curl = shutil.which("curl")
    if curl is None:
        raise SystemExit("curl is needed for the client part")
    procs = [
        subprocess.Popen(
            [curl, "-s", "-N", f"http://127.0.0.1:{port}/stream"],
            stdout=subprocess.DEVNULL,
        )
        for _ in range(clients)
    ]
    time.sleep(1.0)
    cpu0, wall0, sent0 = time.process_time(), time.monotonic(), router.events_sent
    time.sleep(seconds)
    cpu = time.process_time() - cpu0
    wall = time.monotonic() - wall0
    sent = router.events_sent - sent0
    for p in procs:
        p.terminate()
    for p in procs:
        p.wait(5)
    router.close_streams()
    server.should_exit = True
    th.join(10)
    return cpu / wall, sent


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clients", type=int, default=16)
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    size, config_size, per = encode_cost()
    print(f"event: {size} B per tick (config {config_size} B, sent once per connection)")
    print(f"encode: {per * 1e6:.0f} us per tick, shared by all clients")
    for n in sorted({1, args.clients}):
        load, sent = serve_clients(n, args.seconds)
        rate = sent / args.seconds / max(n, 1)
        print(
            f"{n:3d} clients at 10/s: server CPU {100 * load:.1f} % of one core, "
            f"{rate:.1f} events/s per client"
        )
    assert math.isfinite(per)


if __name__ == "__main__":
    main()
