"""The service under attack: ``feednav run`` in a child process on free loopback ports.

``ServiceProcess`` writes the configuration, starts the CLI exactly as an operator would,
waits for ``/readyz`` and offers the REST views (``health``, ``metrics``, ``pose``) and a
Zenoh subscriber in the test process (``PoseListener``) to watch what it publishes. Every
wait is bounded; the child is stopped (SIGTERM, then SIGKILL) on exit.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx

from api_schema.config import FeedNavConfig
from api_schema.defaults import default_config
from service.settings import save_config
from tests.service.netutil import free_port, free_port_block, zenoh_client_config

ROOT = Path(__file__).resolve().parents[2]
API_KEY = "fault-suite-key-0123456789"


def fault_config(tmp: Path, **over: Any) -> FeedNavConfig:
    """The reference layout on a free port block, short alignment, capture into ``tmp``."""
    raw = default_config(base_port=free_port_block(40)).model_dump(mode="python")
    raw["rest"]["port"] = free_port()
    raw["output"]["listen"] = [f"tcp/127.0.0.1:{free_port()}"]
    raw["output"]["instance"] = f"faults-{random.randrange(1 << 30)}"
    raw["capture"]["directory"] = str(tmp / "captures")
    raw["filter"]["fine_align_s"] = 5.0
    for section, values in over.items():
        if section == "sensors":
            raw["sensors"] = values(raw["sensors"]) if callable(values) else values
        else:
            raw[section].update(values)
    return FeedNavConfig.model_validate(raw)


def cli_replay(capture: Path, out: Path, env: dict[str, str] | None = None) -> dict[str, Any]:
    """``feednav replay capture --out out --quiet`` in a fresh process (the code on disk, not
    what this process imported long ago); its summary. The replay must succeed."""
    r = subprocess.run(
        [sys.executable, "-m", "service.cli", "replay", str(capture), "--out", str(out), "--quiet"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    summary: dict[str, Any] = json.loads(r.stdout)
    return summary


def wait_for(pred: Callable[[], Any], timeout: float, step: float = 0.1, what: str = "") -> Any:
    """Poll ``pred`` until it returns a truthy value; fail after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    last: Any = None
    while time.monotonic() < deadline:
        try:
            last = pred()
        except (httpx.HTTPError, KeyError, StopIteration, OSError):
            last = None
        if last:
            return last
        time.sleep(step)
    raise AssertionError(f"timed out after {timeout} s waiting for {what or pred}")


class ServiceProcess:
    """``feednav run --config FILE`` as a child process."""

    def __init__(
        self,
        cfg: FeedNavConfig,
        workdir: Path,
        api_key: str | None = API_KEY,
        command: str = "run",
        extra_args: tuple[str, ...] = (),
    ) -> None:
        self.cfg = cfg
        self.workdir = workdir
        self.config_path = workdir / "feednav.toml"
        workdir.mkdir(parents=True, exist_ok=True)
        save_config(cfg, self.config_path)
        self.api_key = api_key
        self.command = command
        self.extra_args = extra_args
        self.proc: subprocess.Popen[bytes] | None = None
        self.url = f"http://{cfg.rest.host}:{cfg.rest.port}"
        self.http = httpx.Client(base_url=self.url, timeout=5.0)
        self.log_path = workdir / "service.log"

    def start(self, ready_timeout: float = 30.0) -> ServiceProcess:
        env = {k: v for k, v in os.environ.items() if not k.startswith("FEEDNAV_")}
        env["PYTHONUNBUFFERED"] = "1"
        if self.api_key is not None:
            env["FEEDNAV_API_KEY"] = self.api_key
        cmd = [
            sys.executable,
            "-m",
            "service.cli",
            self.command,
            "--config",
            str(self.config_path),
            "--log-level",
            "WARNING",
            *self.extra_args,
        ]
        if getattr(self, "_log", None) is not None:
            self._log.close()  # a restart (after kill9)
        self._log = self.log_path.open("wb")
        self.proc = subprocess.Popen(
            cmd,
            cwd=ROOT,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )

        def ready() -> bool:
            assert self.proc is not None
            if self.proc.poll() is not None:
                raise AssertionError(f"service exited {self.proc.returncode}: {self.log()}")
            return self.http.get("/readyz").status_code == 200

        wait_for(ready, ready_timeout, 0.2, "service ready")
        return self

    def log(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-4000:]
        except OSError:
            return ""

    # ---- REST views
    def health(self) -> dict[str, Any]:
        r = self.http.get("/health")
        r.raise_for_status()
        return dict(r.json())

    def sensor(self, name: str) -> dict[str, Any]:
        return next(s for s in self.health()["sensors"] if s["name"] == name)

    def navigator(self, body: str) -> dict[str, Any] | None:
        return next((n for n in self.health()["navigators"] if n["body"] == body), None)

    def mode(self, body: str) -> str | None:
        n = self.navigator(body)
        return None if n is None else str(n["mode"])

    def pose(self, body: str) -> tuple[int, dict[str, Any] | None]:
        r = self.http.get(f"/pose/{body}")
        d = r.json()
        return r.status_code, (d.get("pose") if "pose" in d else d)

    def metrics(self) -> dict[tuple[str, tuple[tuple[str, str], ...]], float]:
        return parse_metrics(self.http.get("/metrics").text)

    # ---- lifecycle
    def stop(self) -> int | None:
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(15.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        self.http.close()
        self._log.close()
        return self.proc.returncode

    def kill9(self) -> None:
        assert self.proc is not None
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(10.0)

    def __enter__(self) -> ServiceProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def parse_metrics(text: str) -> dict[tuple[str, tuple[tuple[str, str], ...]], float]:
    """Prometheus text -> {(name, ((label, value), ...)): value}."""
    out: dict[tuple[str, tuple[tuple[str, str], ...]], float] = {}
    for line in text.splitlines():
        if not line or line.startswith("#"):
            continue
        head, _, val = line.rpartition(" ")
        labels: tuple[tuple[str, str], ...] = ()
        name = head
        if "{" in head:
            name, _, rest = head.partition("{")
            pairs = []
            for item in rest.rstrip("}").split('",'):
                if not item:
                    continue
                k, _, v = item.partition("=")
                pairs.append((k.strip(","), v.strip('"')))
            labels = tuple(sorted(pairs))
        out[(name, labels)] = float(val)
    return out


def metric(
    m: dict[tuple[str, tuple[tuple[str, str], ...]], float], name: str, **labels: str
) -> float:
    return m.get((name, tuple(sorted(labels.items()))), 0.0)


class PoseListener:
    """A Zenoh peer in the test process that keeps every pose the service publishes."""

    def __init__(self, endpoint: str, prefix: str = "fast/feed") -> None:
        import zenoh

        self.poses: dict[str, list[dict[str, Any]]] = {"cabin": [], "stewart": []}
        self.lock = threading.Lock()
        self.session = zenoh.open(zenoh_client_config(endpoint))
        self.subs = [
            self.session.declare_subscriber(f"{prefix}/{body}/pose", self._cb(body))
            for body in ("cabin", "stewart")
        ]

    def _cb(self, body: str) -> Callable[[Any], None]:
        def cb(sample: Any) -> None:
            d = json.loads(bytes(sample.payload.to_bytes()))
            d["_rx"] = time.time()
            with self.lock:
                self.poses[body].append(d)

        return cb

    def since(self, body: str, t_wall: float) -> list[dict[str, Any]]:
        with self.lock:
            return [p for p in self.poses[body] if p["_rx"] >= t_wall]

    def last(self, body: str) -> dict[str, Any] | None:
        with self.lock:
            return self.poses[body][-1] if self.poses[body] else None

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()
        self.session.close()
