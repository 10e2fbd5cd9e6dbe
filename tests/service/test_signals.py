"""`feednav run` in a subprocess: SIGTERM/SIGINT shut it down in order, capture complete."""

from __future__ import annotations

import json
import os
import queue
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
import zenoh

from adapters.kvh import encode_frame
from api_schema.config import FeedNavConfig
from service.capture import CaptureReader
from service.settings import save_config
from tests.service.netutil import REPO, free_port, run_feednav, service_config, zenoh_client_config


def start_run(cfg_path: Path) -> tuple[subprocess.Popen[str], str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("FEEDNAV_")}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "service.cli",
            "run",
            "--config",
            str(cfg_path),
            "--log-level",
            "WARNING",
        ],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    assert proc.stdout is not None
    t_end = time.monotonic() + 30
    lines = []
    while time.monotonic() < t_end:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        m = re.search(r"REST (http://127\.0\.0\.1:\d+)", line)
        if m:
            return proc, m.group(1)
    proc.kill()
    raise AssertionError("service did not start: " + "".join(lines))


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_stops_run_cleanly(tmp_path: Path, sig: signal.Signals) -> None:
    zport = free_port()
    cfg = service_config(tmp_path, sensors=True, zenoh_port=zport)
    raw = cfg.model_dump(mode="python")
    for s in raw["sensors"]:
        s["enabled"] = s["name"] == "imu_cabin"
    cfg = FeedNavConfig.model_validate(raw)
    path = tmp_path / "feednav.toml"
    save_config(cfg, path)
    imu_port = int(cfg.sensors[0].transport.rsplit(":", 1)[1])
    peer = zenoh.open(zenoh_client_config(f"tcp/127.0.0.1:{zport}"))
    alive: queue.Queue[str] = queue.Queue()
    tok = peer.liveliness().declare_subscriber(
        f"{cfg.output.key_prefix}/service/*", lambda s: alive.put(str(s.kind)), history=True
    )
    proc, url = start_run(path)
    try:
        assert httpx.get(f"{url}/readyz", timeout=5).status_code == 200
        assert alive.get(timeout=10) == "SampleKind.PUT"
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for i in range(100):
            tx.sendto(encode_frame((0.0, 0.0, 0.0), (0.0, 0.0, 0.049), i), ("127.0.0.1", imu_port))
            time.sleep(0.002)
        tx.close()
        time.sleep(0.3)
        t0 = time.monotonic()
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=15)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, out
    assert took < 8.0
    assert "Traceback" not in out, out
    assert alive.get(timeout=10) == "SampleKind.DELETE"
    tok.undeclare()
    peer.close()
    caps = list((tmp_path / "captures").glob("*.jsonl"))
    assert len(caps) == 1
    assert caps[0].read_bytes().endswith(b"\n")
    r = CaptureReader.open(caps[0])
    recs = list(r.records())
    assert r.skipped == {} and len(recs) == 100
    assert json.loads(caps[0].read_text().splitlines()[0])["config"]["rest"]["api_key"] is None
    with pytest.raises(httpx.ConnectError):
        httpx.get(f"{url}/livez", timeout=2)


def test_bad_config_is_refused_with_field_names(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text('[rest]\nport = "eighty"\n\n[output]\nmode = "broker"\n')
    r = run_feednav("run", "--config", str(p))
    assert r.returncode == 2
    assert "rest.port" in r.stderr and "output.mode" in r.stderr


def test_kill_9_leaves_a_replayable_capture(tmp_path: Path) -> None:
    from service.replay import replay_capture

    cfg = service_config(tmp_path, sensors=True)
    raw = cfg.model_dump(mode="python")
    for s in raw["sensors"]:
        s["enabled"] = s["name"] in ("imu_cabin", "gnss1")
    raw["capture"]["flush_interval_s"] = 10.0  # nothing fsync'ed by the timer: page cache only
    cfg = FeedNavConfig.model_validate(raw)
    path = tmp_path / "feednav.toml"
    save_config(cfg, path)
    ports = {s.name: int(s.transport.rsplit(":", 1)[1]) for s in cfg.sensors if s.enabled}
    proc, url = start_run(path)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for i in range(200):
            tx.sendto(
                encode_frame((0.0, 0.0, 0.0), (0.0, 0.0, 0.049), i),
                ("127.0.0.1", ports["imu_cabin"]),
            )
            time.sleep(0.005)
        time.sleep(0.3)
        h = httpx.get(f"{url}/health", timeout=5).json()
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=10)
    finally:
        tx.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    frames = {s["name"]: s["frames"] for s in h["sensors"]}
    caps = list((tmp_path / "captures").glob("*.jsonl"))
    assert len(caps) == 1
    r = CaptureReader.open(caps[0])
    recs = [x for x in r.records() if x.stream == "imu_cabin"]
    assert len(recs) >= frames["imu_cabin"] == 200
    res = replay_capture(caps[0], tmp_path / "replay")
    assert res.records == len(recs) and res.samples == 200
