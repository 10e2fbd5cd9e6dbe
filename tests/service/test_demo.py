"""`feednav demo` end to end, as a controller sees it, then its capture replayed.

The demo runs in its own process (simulator child included); this test is the controller:
a Zenoh session on loopback (multicast off) that subscribes to both pose streams, queries
the last pose, watches the liveliness token, reads the REST API, then stops the demo with
SIGTERM and replays the capture it wrote, which must give the published poses back.
"""

from __future__ import annotations

import itertools
import json
import math
import queue
import re
import signal
import statistics
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import pytest
import zenoh

from api_schema.keys import Keys
from service.replay import read_published
from tests.faults.harness import cli_replay
from tests.service.netutil import (
    demo_env,
    free_port,
    free_port_block,
    start_demo,
    zenoh_client_config,
)

REPO = Path(__file__).resolve().parents[2]
KEYS = Keys()
VALID = {"gnss_ins", "ts_ins", "kinematic", "ins_only"}


class Collector:
    def __init__(self) -> None:
        self.poses: dict[str, list[dict[str, Any]]] = {"cabin": [], "stewart": []}
        self.lock = threading.Lock()

    def __call__(self, sample: zenoh.Sample) -> None:
        p = json.loads(sample.payload.to_bytes())
        with self.lock:
            self.poses[p["body"]].append(p)

    def valid_count(self, body: str) -> int:
        with self.lock:
            return sum(1 for p in self.poses[body] if p["mode"] in VALID)


def same(a: Any, b: Any) -> bool:
    """Equal, floats to 1e-9 relative (the same computation, bit for bit in practice)."""
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


def read_until(proc: subprocess.Popen[str], pattern: str, timeout: float) -> re.Match[str]:
    assert proc.stdout is not None
    lines: list[str] = []
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        m = re.search(pattern, line)
        if m:
            return m
    raise AssertionError("demo did not print its endpoints:\n" + "".join(lines))


@pytest.mark.slow
def test_demo_streams_poses_and_replay_reproduces_them(tmp_path: Path) -> None:
    zport = free_port()
    base = free_port_block(40)
    env = demo_env()
    proc = start_demo(tmp_path / "demo", base, zport, REPO)
    session = zenoh.open(zenoh_client_config(f"tcp/127.0.0.1:{zport}"))
    col = Collector()
    alive: queue.Queue[str] = queue.Queue()
    subs = [session.declare_subscriber(KEYS.pose(b), col) for b in ("cabin", "stewart")]
    subs.append(
        session.liveliness().declare_subscriber(
            KEYS.liveliness_all, lambda s: alive.put(str(s.kind)), history=True
        )
    )
    out = ""
    try:
        url = read_until(proc, r"REST (http://127\.0\.0\.1:\d+)", 60).group(1)
        assert alive.get(timeout=30) == "SampleKind.PUT"
        t_end = time.monotonic() + 90
        while time.monotonic() < t_end:
            if col.valid_count("cabin") >= 150 and col.valid_count("stewart") >= 150:
                break
            time.sleep(0.25)
        assert col.valid_count("cabin") >= 150 and col.valid_count("stewart") >= 150, {
            b: [p["mode"] for p in v[-3:]] for b, v in col.poses.items()
        }
        # get answers the last pose
        for body in ("cabin", "stewart"):
            replies = list(session.get(KEYS.pose(body), timeout=5.0))
            assert len(replies) == 1 and replies[0].ok is not None
            got = json.loads(replies[0].ok.payload.to_bytes())
            with col.lock:
                last_seq = col.poses[body][-1]["seq"]
            assert got["body"] == body and abs(got["seq"] - last_seq) <= 25
        r = httpx.get(f"{url}/pose/cabin", timeout=5)
        assert r.status_code == 200 and r.json()["mode"] in VALID
        h = httpx.get(f"{url}/health", timeout=5).json()
        assert h["ready"] and all(s["connected"] for s in h["sensors"])
        by = {s["name"]: s for s in h["sensors"]}
        assert by["imu_cabin"]["frames"] > 1000 and by["gnss3"]["used"] > 0
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=20)
        took = time.monotonic() - t0
        assert alive.get(timeout=10) == "SampleKind.DELETE"
    finally:
        for s in subs:
            s.undeclare()
        session.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, out
    assert took < 10.0 and "Traceback" not in out, out

    # the configured rate, on the poses' own times: one every 20 ms, none missing
    for body, poses in col.poses.items():
        ts = [p["t"] for p in poses]
        gaps = [b - a for a, b in itertools.pairwise(ts)]
        assert abs(statistics.median(gaps) - 0.02) < 1e-3, body
        seqs = sorted({p["seq"] for p in poses})
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), f"{body}: lost poses"

    # the capture replayed through the same decoders and navigators gives them back
    caps = list((tmp_path / "demo" / "captures").glob("*.jsonl"))
    assert len(caps) == 1
    # in a fresh process: the code the demo ran, not what this process imported long ago
    res = cli_replay(caps[0], tmp_path / "replay", env)
    assert res["skipped"] in ({}, {"torn_last_line": 1})
    replayed = {(p["body"], p["seq"]): p for p in read_published(res["files"]["published"])}
    for body, poses in col.poses.items():
        for p in poses:
            if (
                p["mode"] == "invalid"
                and replayed.get((body, p["seq"]), {}).get("mode") != p["mode"]
            ):
                continue  # the live watchdog's repeat of a stale pose: not an estimate
            q = replayed.get((body, p["seq"]))
            assert q is not None, (body, p["seq"])
            # the live pose names its publisher; a replay has none (the pose is the same)
            assert p.pop("instance") == "feednav-1"
            assert same(q, p), (p, q)
    for body in ("cabin", "stewart"):
        est = (tmp_path / "replay" / f"est_{body}.csv").read_text().splitlines()
        # the navigators build the published estimates only (the pose rate)
        live = sum(1 for p in col.poses[body] if p["mode"] != "invalid")
        assert est[0].startswith("t,x,y,z,yaw,pitch,roll,") and len(est) - 1 >= live
