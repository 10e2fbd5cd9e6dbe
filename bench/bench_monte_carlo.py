"""Wall time of a Monte Carlo of the paper scenario, one seed at a time against all cores.

Run: .venv/bin/python bench/bench_monte_carlo.py [--scenario paper] [--seeds 5] [--seed 0]
     [--workers 1,2] [--work DIR]

For each ``--workers`` value, in turn, ``feednav evaluate DIR --monte-carlo N --scenario S
--seed K --workers W`` runs as a child process, exactly as a user types it (simulate, replay
and evaluate each seed; no figures). Reported: its wall time, the CPU time of it and its
worker processes, the speed-up of each value over the first (wall time of the first / this
one), and whether the runs agree: ``report_mc.json``, ``report_mc.md`` and every seed's
``report.json``, ``est_cabin.csv``, ``est_stewart.csv`` and ``published.jsonl`` compared byte
for byte with the first value's. N seeds on W workers cannot beat ceil(N / W) seeds' time:
5 seeds on 2 workers at best 5/3 = 1.67x. The seeds' directories go to a temporary
directory (removed afterwards) unless ``--work`` names one.

The last line is a JSON object with every figure.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]

SEED_FILES = ("report.json", "est_cabin.csv", "est_stewart.csv", "published.jsonl")


def digests(out: Path) -> dict[str, str]:
    """sha256 of every file whose bytes must not depend on the number of workers."""
    names = ["report_mc.json", "report_mc.md"]
    names += sorted(f"{d.name}/{f}" for d in out.iterdir() if d.is_dir() for f in SEED_FILES)
    return {n: hashlib.sha256((out / n).read_bytes()).hexdigest() for n in names}


def run_mc(out: Path, scenario: str, seeds: int, seed: int, workers: int) -> dict[str, Any]:
    cmd = ["feednav", "evaluate", str(out), "--monte-carlo", str(seeds)]
    cmd += ["--scenario", scenario, "--seed", str(seed), "--workers", str(workers)]
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load0 = os.getloadavg()[0]
    w0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "service.cli", *cmd[1:]],
        cwd=ROOT,
        env=env,
        check=True,
        capture_output=True,
        timeout=7200,
    )
    wall = time.perf_counter() - w0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {
        "workers": workers,
        "command": " ".join(cmd),
        "wall_s": wall,
        "cpu_s": cpu,
        "load_before": load0,
        "load_after": os.getloadavg()[0],
        "digests": digests(out),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--seeds", type=int, default=5, help="seeds in the Monte Carlo")
    ap.add_argument("--seed", type=int, default=0, help="first seed")
    ap.add_argument("--workers", default="1,2", help="comma-separated --workers values")
    ap.add_argument("--work", help="directory for the runs (kept); default: a temporary one")
    args = ap.parse_args()
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="bench-mc-"))
    runs = []
    try:
        for w in (int(v) for v in args.workers.split(",")):
            r = run_mc(work / f"workers{w}", args.scenario, args.seeds, args.seed, w)
            runs.append(r)
            print(
                f"{r['command']}: {r['wall_s']:.1f} s wall, {r['cpu_s']:.1f} s CPU "
                f"(load average {r['load_before']:.2f} before, {r['load_after']:.2f} after)",
                flush=True,
            )
    finally:
        if not args.work:
            shutil.rmtree(work, ignore_errors=True)
    first = runs[0]
    for r in runs[1:]:
        r["speedup"] = first["wall_s"] / r["wall_s"]
        r["identical"] = r["digests"] == first["digests"]
    for r in runs:
        r["files_compared"] = len(r.pop("digests"))
    for r in runs[1:]:
        print(
            f"--workers {r['workers']} against --workers {first['workers']}: "
            f"{r['speedup']:.2f}x faster by wall time; {r['files_compared']} files "
            f"{'identical' if r['identical'] else 'DIFFERENT'}"
        )
    print(
        json.dumps(
            {
                "bench": "monte_carlo",
                "scenario": args.scenario,
                "seeds": args.seeds,
                "first_seed": args.seed,
                "cpus": os.cpu_count(),
                "runs": runs,
            }
        )
    )
    return 0 if all(r.get("identical", True) for r in runs) else 1


if __name__ == "__main__":
    sys.exit(main())
