"""Test helpers for the operator view: a real uvicorn in a thread, a snapshot the test drives."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import uvicorn
from fastapi import FastAPI

from api_schema.defaults import default_config
from api_schema.health import Health, NavigatorHealth, SensorHealth
from api_schema.pose import Attitude, Pose, Quaternion, Vector3


class LiveServer:
    """``app`` served by uvicorn on 127.0.0.1 in a background thread."""

    def __init__(self, app: FastAPI, port: int = 0, graceful_s: float | None = 3.0) -> None:
        self.app = app
        self.port = port
        self.graceful_s = graceful_s
        self._server: uvicorn.Server | None = None
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> LiveServer:
        config = uvicorn.Config(
            self.app,
            host="127.0.0.1",
            port=self.port,
            log_level="warning",
            lifespan="off",
            timeout_graceful_shutdown=self.graceful_s,
        )
        server = uvicorn.Server(config)
        self._server = server
        self._thread = threading.Thread(target=server.run, name="uvicorn-test", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + 10.0
        while not server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.01)
        self.port = server.servers[0].sockets[0].getsockname()[1]
        return self

    def stop(self, before: Callable[[], None] | None = None) -> float:
        """Stop the server; return how long the shutdown took (s)."""
        assert self._server is not None and self._thread is not None
        t0 = time.monotonic()
        if before is not None:
            before()
        self._server.should_exit = True
        self._thread.join(timeout=30.0)
        assert not self._thread.is_alive(), "uvicorn did not stop"
        return time.monotonic() - t0

    def __enter__(self) -> LiveServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        if self._thread is not None and self._thread.is_alive():
            self.stop()


SENSOR_KINDS = {
    "imu": 200.0,
    "gnss": 20.0,
    "total_station": 6.0,
    "weather": 1.0,
    "actuators": 50.0,
}


class FakePlant:
    """A service-shaped snapshot whose numbers the test moves (the models are the real ones)."""

    def __init__(self) -> None:
        self.t0 = time.time()
        self.step = 0
        self.modes = {"cabin": "gnss_ins", "stewart": "ts_ins"}
        self.mode_since = {"cabin": self.t0 - 75.0, "stewart": self.t0 - 3700.0}
        self.down: set[str] = set()
        self.bad_frames: dict[str, dict[str, int]] = {}
        self.problems: list[str] = []
        self.ready = True
        self.config = default_config().model_dump(mode="json")
        self.config["rest"]["api_key"] = "s3cr3t-key-value"
        cfg = default_config()
        self.sensors = [(s.name, s.kind, getattr(s, "body", None)) for s in cfg.sensors]
        self.lock = threading.Lock()
        self.calls = 0
        self.extra: dict[str, Any] = {}

    def set_mode(self, body: str, mode: str) -> None:
        with self.lock:
            self.modes[body] = mode
            self.mode_since[body] = time.time()

    def pose(self, body: str, t: float) -> dict[str, Any]:
        k = self.step
        base = (-1.2, 10.5, -161.0) if body == "cabin" else (-1.1, 10.4, -163.6)
        pos = Vector3(x=base[0] + 0.01 * k, y=base[1] + 0.002 * math.sin(k), z=base[2])
        yaw = 12.0 + 0.001 * k
        half = math.radians(yaw) / 2
        sig = 0.004 if body == "cabin" else 0.0012
        return Pose(
            body=body,  # type: ignore[arg-type]
            seq=k,
            t=t,
            position=pos,
            velocity=Vector3(x=0.0097, y=0.0, z=0.0),
            attitude=Attitude(yaw=yaw, pitch=1.5, roll=-0.8),
            quaternion=Quaternion(w=math.cos(half), x=0.0, y=0.0, z=math.sin(half)),
            sigma_position=Vector3(x=sig, y=sig, z=1.5 * sig),
            sigma_attitude=Attitude(yaw=0.02, pitch=0.01, roll=0.01),
            mode=self.modes[body],  # type: ignore[arg-type]
            sources=["gnss1", "gnss2", "gnss3"] if body == "cabin" else ["ts1", "ts2", "ts5"],
            aiding_age=0.04,
        ).model_dump(mode="json")

    def snapshot(self) -> dict[str, Any]:
        with self.lock:
            self.calls += 1
            t = time.time()
            sensors = []
            for name, kind, body in self.sensors:
                nominal = SENSOR_KINDS[kind]
                down = name in self.down
                sensors.append(
                    SensorHealth(
                        name=name,
                        kind=kind,
                        body=body,
                        connected=not down,
                        state="backoff" if down else "connected",
                        frames=1000 + self.step,
                        bad_frames=self.bad_frames.get(name, {}),
                        last_sample_age=30.0 if down else 0.5 / nominal,
                        rate_hz=0.0 if down else nominal,
                        nominal_rate_hz=nominal,
                        ok=not down,
                        problem="no data for 30 s" if down else None,
                    )
                )
            navs = [
                NavigatorHealth(
                    body=b,  # type: ignore[arg-type]
                    mode=self.modes[b],  # type: ignore[arg-type]
                    mode_since=self.mode_since[b],
                    sources=[],
                )
                for b in ("cabin", "stewart")
            ]
            health = Health(
                t=t,
                instance="feednav-test",
                ready=self.ready,
                uptime_s=t - self.t0 + 4000.0,
                navigators=navs,
                sensors=sensors,
                zenoh={
                    "mode": "peer",
                    "open": True,
                    "listen": ["tcp/127.0.0.1:7447"],
                    "key_prefix": "fast/feed",
                    "published": {"cabin": 50 * self.step, "stewart": 50 * self.step},
                    "liveliness": True,
                    "last_error": None,
                    "zid": "a1b2c3d4e5f6",
                    "routers": 0,
                    "peers": 1,
                },
                problems=list(self.problems),
            )
            snap = {
                "t": t,
                "poses": {"cabin": self.pose("cabin", t), "stewart": self.pose("stewart", t)},
                "health": health.model_dump(mode="json"),
                "config": self.config,
            }
            snap.update(self.extra)
            return snap

    def advance(self) -> None:
        with self.lock:
            self.step += 1
