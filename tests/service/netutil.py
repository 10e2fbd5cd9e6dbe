"""Loopback helpers for the service tests: free ports, a config with nothing on the network,
the feednav command in a subprocess."""

from __future__ import annotations

import json
import os
import random
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

from api_schema.config import FeedNavConfig
from api_schema.defaults import default_config

REPO = Path(__file__).resolve().parents[2]


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_port_block(n: int, tries: int = 50) -> int:
    """A base port b with b+1 .. b+n free for both TCP and UDP on 127.0.0.1."""
    for _ in range(tries):
        base = random.randrange(20000, 60000 - n)
        socks: list[socket.socket] = []
        try:
            for p in range(base + 1, base + n + 1):
                for kind in (socket.SOCK_STREAM, socket.SOCK_DGRAM):
                    s = socket.socket(socket.AF_INET, kind)
                    socks.append(s)
                    s.bind(("127.0.0.1", p))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free port block")


def service_config(
    tmp: Path, *, sensors: bool = False, zenoh_port: int | None = None, **over: Any
) -> FeedNavConfig:
    """Loopback-only config: REST on a free port, a Zenoh peer on a free port, capture in tmp."""
    raw = default_config(base_port=free_port_block(40) if sensors else 9100).model_dump(
        mode="python"
    )
    if not sensors:
        raw["sensors"] = []
    raw["rest"]["port"] = 0
    raw["output"]["listen"] = [f"tcp/127.0.0.1:{zenoh_port or free_port()}"]
    raw["output"]["instance"] = f"test-{random.randrange(1 << 30)}"
    raw["capture"]["directory"] = str(tmp / "captures")
    for section, values in over.items():
        raw[section].update(values)
    return FeedNavConfig.model_validate(raw)


def zenoh_router_config(endpoint: str) -> Any:
    """A Zenoh router listening on ``endpoint`` (multicast scouting off)."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("router"))
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


def zenoh_client_config(endpoint: str) -> Any:
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("listen/endpoints", json.dumps([]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


def run_feednav(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    """``python -m service.cli ARGS`` in the repository, to its end: its output and errors
    captured as text."""
    return subprocess.run(
        [sys.executable, "-m", "service.cli", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def demo_env() -> dict[str, str]:
    """The environment without FEEDNAV_ overrides, with a 5 s fine alignment (the default
    60 s is too long for a test)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("FEEDNAV_")}
    env["FEEDNAV_FILTER__FINE_ALIGN_S"] = "5"
    return env


def start_demo(workdir: Path, base_port: int, zport: int, cwd: Path) -> subprocess.Popen[str]:
    """``feednav demo`` in ``workdir`` on loopback (the plant's ports after ``base_port``,
    Zenoh listening on ``zport``, HTTP on any free port), output and errors in one pipe."""
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "service.cli",
            "demo",
            "--workdir",
            str(workdir),
            "--base-port",
            str(base_port),
            "--http-port",
            "0",
            "--zenoh-listen",
            f"tcp/127.0.0.1:{zport}",
            "--status-interval",
            "0",
        ],
        cwd=cwd,
        env=demo_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
