"""Run every bench script and write bench/RESULTS.md: each figure with the command behind it.

Run: .venv/bin/python -m bench.run_all [--quick] [--soak-seconds 3600] [--only NAME,...]

Each ``bench/*.py`` (but this one) runs in turn, alone, as a child process with the
arguments listed in ``PLAN`` (``--quick`` shortens the long ones); its output goes into
RESULTS.md under the exact command line, with its wall time, exit status and the machine's
load average before and after (the machine may be shared: CPU-time figures are the ones that
hold). Lines that are JSON objects with a ``"bench"`` key go to ``bench/results.json``
instead. A script that fails is reported as failed, and the others still run.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "bench"

# script -> (full arguments, quick arguments, what it measures)
PLAN: dict[str, tuple[list[str], list[str], str]] = {
    "bench_adapters.py": ([], [], "decoding cost per frame of each codec"),
    "bench_fusion.py": ([], ["--duration", "60", "--repeat", "1"], "navigation core costs"),
    "bench_simulate.py": ([], [], "time to simulate the paper scenario"),
    "bench_replay.py": ([], ["--variants", "all,decode"], "replay speed on one core (x real time)"),
    "bench_latency.py": (
        ["--seconds", "60"],
        ["--seconds", "15"],
        "IMU send -> pose at a Zenoh subscriber, 200 and 1000 Hz",
    ),
    "bench_soak.py": (
        ["--seconds", "3600"],
        ["--seconds", "120", "--sample", "2"],
        "demo soak: CPU share, RSS slope, frames lost",
    ),
    "bench_service.py": (
        [],
        ["--sim-s", "60", "--live-s", "20"],
        "replay per CPU second, pose age (service helper's view)",
    ),
    "bench_stream.py": ([], ["--seconds", "5"], "operator stream cost"),
    "bench_supervisor_udp.py": ([], ["1000", "5"], "UDP supervisor throughput"),
    "stewart_sim.py": (
        ["--scenario", "paper"],
        ["--scenario", "paper"],
        "Stewart navigator accuracy on the simulator's models",
    ),
}


def scripts() -> list[str]:
    names = sorted(
        p.name for p in BENCH.glob("*.py") if p.name not in ("run_all.py", "__init__.py")
    )
    known = [n for n in PLAN if n in names]
    return known + [n for n in names if n not in PLAN]


def run_one(name: str, args: list[str], timeout: float) -> dict[str, Any]:
    cmd = [".venv/bin/python", f"bench/{name}", *args]
    exe = [sys.executable, str(BENCH / name), *args]
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    try:
        r = subprocess.run(exe, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)
        rc: int | str = r.returncode
        out, err = r.stdout, r.stderr
    except subprocess.TimeoutExpired as e:
        rc = f"timeout after {timeout:.0f} s"
        out = e.stdout.decode() if isinstance(e.stdout, bytes) else (e.stdout or "")
        err = e.stderr.decode() if isinstance(e.stderr, bytes) else (e.stderr or "")
    wall = time.perf_counter() - t0
    text, data = [], []
    for line in out.splitlines():
        s = line.strip()
        if s.startswith("{") and '"bench"' in s:
            try:
                data.append(json.loads(s))
                continue
            except ValueError:
                pass
        text.append(line)
    return {
        "name": name,
        "command": " ".join(shlex.quote(c) for c in cmd),
        "rc": rc,
        "wall_s": wall,
        "load_before": load0,
        "load_after": os.getloadavg(),
        "output": "\n".join(text),
        "stderr_tail": "\n".join(err.splitlines()[-15:]),
        "data": data,
    }


def machine() -> str:
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
    ).stdout.strip()
    return (
        f"{platform.node()}: {os.cpu_count()} CPUs ({cpu}), Python "
        f"{platform.python_version()}, {platform.system()} {platform.release()}, "
        f"commit {commit or '?'}"
    )


def write_results(runs: list[dict[str, Any]], quick: bool, path: Path) -> None:
    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "# Bench results",
        "",
        f"Written by `.venv/bin/python -m bench.run_all{' --quick' if quick else ''}` on {now}.",
        f"Machine: {machine()}.",
        "",
        "Each section: what the script measures, the exact command, its wall time and exit",
        "status, the load average around it (the machine may be shared with other work; the",
        "CPU-time figures are the ones that hold there), then its output. Machine-readable",
        "figures: `bench/results.json`.",
        "",
        "| script | measures | wall (s) | status |",
        "|---|---|---|---|",
    ]
    for r in runs:
        what = PLAN.get(r["name"], ([], [], ""))[2]
        status = "ok" if r["rc"] == 0 else f"FAILED ({r['rc']})"
        lines.append(f"| `{r['name']}` | {what} | {r['wall_s']:.0f} | {status} |")
    for r in runs:
        lines += [
            "",
            f"## {r['name']}",
            "",
            "```",
            r["command"],
            "```",
            "",
            f"wall {r['wall_s']:.1f} s, exit {r['rc']}, load average "
            f"{r['load_before'][0]:.2f} before, {r['load_after'][0]:.2f} after",
            "",
            "```text",
            r["output"].rstrip() or "(no output)",
            "```",
        ]
        if r["rc"] != 0 and r["stderr_tail"]:
            lines += ["", "stderr (last lines):", "", "```text", r["stderr_tail"], "```"]
    path.write_text("\n".join(lines) + "\n")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs of the long benches")
    ap.add_argument("--soak-seconds", type=float, help="override the soak's duration")
    ap.add_argument("--only", help="comma-separated script names")
    ap.add_argument("--out", default=str(BENCH / "RESULTS.md"))
    ap.add_argument("--timeout", type=float, default=5400.0, help="per script, seconds")
    args = ap.parse_args()
    todo = scripts()
    if args.only:
        want = {n if n.endswith(".py") else f"{n}.py" for n in args.only.split(",")}
        todo = [n for n in todo if n in want]
    runs = []
    for name in todo:
        full, quick, _ = PLAN.get(name, ([], [], ""))
        a = list(quick if args.quick else full)
        if name == "bench_soak.py" and args.soak_seconds:
            a = ["--seconds", f"{args.soak_seconds:g}", "--sample", "5"]
        print(f"running {name} {' '.join(a)}", flush=True)
        r = run_one(name, a, args.timeout)
        print(f"  {r['rc']} in {r['wall_s']:.0f} s", flush=True)
        runs.append(r)
        write_results(runs, args.quick, Path(args.out))
    (BENCH / "results.json").write_text(
        json.dumps(
            [
                {
                    "name": r["name"],
                    "command": r["command"],
                    "rc": r["rc"],
                    "wall_s": r["wall_s"],
                    "data": r["data"],
                }
                for r in runs
            ],
            indent=1,
        )
        + "\n"
    )
    return 0 if all(r["rc"] == 0 for r in runs) else 1


if __name__ == "__main__":
    sys.exit(main())
