"""Where a live pose's latency goes: the CPU of each step of the live path, per sample kind.

Run: .venv/bin/python bench/bench_steps.py [--scenario paper] [--work DIR] [--records N]

The live path is, for every chunk a transport moves: ``DecoderBank.feed`` (one record of
the capture, as live), then ``Pipeline.feed`` of each sample (the navigators), then for each
estimate the ``PoseDecimator`` and, for the published ones, ``pose_bytes`` (the Zenoh
payload). This script runs the first ``--records`` records of a simulated capture (the
paper scenario's unless ``--work`` holds one) through them on one pinned CPU, the compiled
kernels loaded first, and times each call with ``time.thread_time`` (CPU of this thread: a
busy machine's other work is not in it). The figures per step and kind: mean, p50, p99,
p99.9, max and the count over 2 ms; the timer's own cost (an empty pair of calls) is printed
first and is in every figure. No network, no event loop: what is left of a pose's latency
beyond these is queueing behind them, the transports and the machine.

The last line is a JSON object with every figure.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from itertools import islice
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def stats(v: list[float]) -> dict[str, float]:
    a = np.asarray(v) * 1e3
    return {
        "n": len(v),
        "mean_ms": float(a.mean()),
        "p50_ms": float(np.percentile(a, 50)),
        "p99_ms": float(np.percentile(a, 99)),
        "p999_ms": float(np.percentile(a, 99.9)),
        "max_ms": float(a.max()),
        "over_2ms": int((a > 2.0).sum()),
    }


def measure(capture: Path, records: int) -> dict[str, Any]:
    from fusion.warmup import warm_up
    from service.capture import CaptureReader
    from service.decoders import DecoderBank
    from service.messages import pose_bytes
    from service.pipeline import Pipeline, PoseDecimator
    from service.settings import validate_config

    warm_up()
    reader = CaptureReader.open(capture)
    cfg = validate_config(reader.config, "capture header")
    bank = DecoderBank(cfg)
    pipeline = Pipeline.from_config(cfg)
    decimator = PoseDecimator(cfg.output.pose_rate_hz)
    tt = time.thread_time
    empty = []
    for _ in range(10000):
        a = tt()
        empty.append(tt() - a)
    decode: dict[str, list[float]] = {}
    fuse: dict[str, list[float]] = {}
    publish: list[float] = []
    kinds = bank.kinds
    for rec in islice(reader.records(), records):
        a = tt()
        samples = bank.feed(rec.stream, rec.dir, rec.data, rec.t)
        b = tt()
        decode.setdefault(kinds.get(rec.stream, "other"), []).append(b - a)
        for s in samples:
            a = tt()
            estimates = pipeline.feed(s)
            b = tt()
            fuse.setdefault(type(s).__name__, []).append(b - a)
            for e in estimates:
                a = tt()
                seq = decimator.take(e)
                if seq is not None:
                    pose_bytes(e, seq)
                publish.append(tt() - a)
    return {
        "timer": stats(empty),
        "decode": {k: stats(v) for k, v in decode.items()},
        "fuse": {k: stats(v) for k, v in fuse.items()},
        "publish": stats(publish) if publish else {},
    }


def line(what: str, s: dict[str, float]) -> str:
    return (
        f"{what:28s} n {s['n']:7d}  mean {1e3 * s['mean_ms']:6.1f} us  p50 "
        f"{1e3 * s['p50_ms']:6.1f} us  p99 {s['p99_ms']:5.2f} ms  p99.9 {s['p999_ms']:5.2f} ms"
        f"  max {s['max_ms']:5.2f} ms  over 2 ms {s['over_2ms']}"
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--work", help="directory with (or for) capture.jsonl")
    ap.add_argument("--records", type=int, default=300000, help="first records of the capture")
    ap.add_argument("--cpu", type=int, default=None, help="CPU to pin to")
    args = ap.parse_args()
    cpu = args.cpu if args.cpu is not None else max(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    work = Path(args.work or tempfile.mkdtemp(prefix="bench-steps-"))
    capture = work / "capture.jsonl"
    if not capture.exists():
        from simulator.emit import simulate

        simulate(args.scenario, work, seed=args.seed)
    r = measure(capture, args.records)
    print(f"capture {capture}, first {args.records} records, CPU {cpu}")
    print(line("timer (empty pair)", r["timer"]))
    for k, s in r["decode"].items():
        print(line(f"decode {k}", s))
    for k, s in r["fuse"].items():
        print(line(f"navigators {k}", s))
    if r["publish"]:
        print(line("decimator + pose payload", r["publish"]))
    print(f"load average {os.getloadavg()[0]:.1f}")
    print(json.dumps({"bench": "steps", "scenario": args.scenario, "cpu": cpu, **r}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
