"""The service's own figures: replay speed of a simulated capture, live pose latency.

Run: .venv/bin/python bench/bench_service.py [--sim-s 120] [--live-s 40]

1. ``feednav simulate`` of the paper scenario shortened to ``--sim-s`` seconds (alignment
   prelude included), then ``replay_capture`` over it in this process: capture seconds per
   CPU second of this process (time.process_time, so the figure holds on a busy machine).
2. ``feednav demo`` in a child process for ``--live-s`` seconds; a Zenoh subscriber in this
   process takes, for each pose it receives, its receive time less the pose's time ``t`` (the
   IMU sample's smoothed time): the age of a pose when a controller gets it, p50 / p99 / max
   per body, with the service's own loop lag and fusion step from ``/health``. Wall-clock
   figures: the load average is printed with them.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import httpx  # noqa: E402
import zenoh  # noqa: E402

from api_schema.keys import Keys  # noqa: E402
from service.replay import replay_capture  # noqa: E402
from tests.service.netutil import (  # noqa: E402
    free_port,
    free_port_block,
    start_demo,
    zenoh_client_config,
)


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def bench_replay(sim_s: float, work: Path) -> dict[str, Any]:
    scn = work / "short.toml"
    align = min(120.0, sim_s / 2)
    scn.write_text(
        f'base = "paper"\nname = "bench"\ndescription = "paper, shortened"\n'
        f"[source]\nduration_s = {sim_s - align}\n[phases]\nalign_s = {align}\n"
        f"changing_s = {min(180.0, (sim_s - align) / 2)}\n"
    )
    subprocess.run(
        [
            sys.executable,
            "-m",
            "service.cli",
            "simulate",
            "--scenario",
            str(scn),
            "--out",
            str(work / "sim"),
            "--quiet",
        ],
        cwd=ROOT,
        check=True,
        stdout=subprocess.DEVNULL,
    )
    c0 = time.process_time()
    res = replay_capture(work / "sim" / "capture.jsonl", work / "replay")
    cpu = time.process_time() - c0
    return {
        "capture_s": round(res.span_s, 1),
        "cpu_s": round(cpu, 2),
        "x_real_time_per_cpu": round(res.span_s / cpu, 1),
        "x_real_time_wall": round(res.speedup, 1),
        "records": res.records,
        "estimates": res.estimates,
    }


def bench_live(live_s: float, work: Path) -> dict[str, Any]:
    zport = free_port()
    proc = start_demo(work / "demo", free_port_block(40), zport, ROOT)
    ages: dict[str, list[float]] = {"cabin": [], "stewart": []}
    lock = threading.Lock()

    def on_pose(sample: zenoh.Sample) -> None:
        now = time.time()
        p = json.loads(sample.payload.to_bytes())
        if p["mode"] not in ("aligning", "invalid"):
            with lock:
                ages[p["body"]].append(now - p["t"])

    session = zenoh.open(zenoh_client_config(f"tcp/127.0.0.1:{zport}"))
    subs = [session.declare_subscriber(Keys().pose(b), on_pose) for b in ages]
    url = None
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            m = re.search(r"REST (http://127\.0\.0\.1:\d+)", line)
            if m:
                url = m.group(1)
                break
        time.sleep(live_s)
        health = httpx.get(f"{url}/health", timeout=5).json() if url else {}
    finally:
        for s in subs:
            s.undeclare()
        session.close()
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=20)
    out: dict[str, Any] = {"load_average": os.getloadavg()}
    for body, xs in ages.items():
        if xs:
            out[body] = {
                "poses": len(xs),
                "age_p50_ms": round(statistics.median(xs) * 1e3, 2),
                "age_p99_ms": round(pct(xs, 0.99) * 1e3, 2),
                "age_max_ms": round(max(xs) * 1e3, 2),
            }
    f = health.get("fusion", {})
    out["service"] = {
        "longest_fusion_step_ms": round(1e3 * f.get("longest_step_s", float("nan")), 2),
        "mean_fusion_step_ms": round(1e3 * (f.get("mean_step_s") or float("nan")), 3),
        "loop_lag": f.get("loop_lag"),
    }
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-s", type=float, default=120.0)
    ap.add_argument("--live-s", type=float, default=40.0)
    ap.add_argument("--skip-live", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        print(json.dumps({"replay": bench_replay(args.sim_s, work)}, indent=1), flush=True)
        if not args.skip_live:
            print(json.dumps({"live": bench_live(args.live_s, work)}, indent=1), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
