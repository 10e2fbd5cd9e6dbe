"""Run every bench script and write bench/RESULTS.md: each figure with the command behind it.

Run: .venv/bin/python -m bench.run_all [--quick] [--soak-seconds 3600] [--only NAME,...] [--merge]

Each ``bench/*.py`` (but this one) runs in turn, alone, as a child process with the
arguments listed in ``PLAN`` (``--quick`` shortens the long ones); its output goes into
RESULTS.md under the exact command line, with its wall time, exit status and the machine's
load average before and after (the machine may be shared: CPU-time figures are the ones that
hold). Lines that are JSON objects with a ``"bench"`` key go to ``results.json`` beside it
instead. A script that fails is reported as failed, and the others still run. With
``--merge`` the sections (and JSON entries) of scripts not run this time are kept from the
existing files, each still saying when and at which commit it ran (an hour's soak need not be
repeated to refresh the other figures).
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
    "bench_monte_carlo.py": (
        [],
        ["--seeds", "2"],
        "5-seed paper Monte Carlo, --workers 1 against 2 (wall time)",
    ),
    "bench_replay.py": (
        [],
        ["--variants", "all,decode", "--repeat", "1"],
        "replay speed on one core (x real time)",
    ),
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
    "bench_steps.py": (
        [],
        ["--records", "60000"],
        "CPU of each live-path step per sample kind (decode, navigators, pose)",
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


def commit() -> str:
    out = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
    ).stdout.strip()
    return out or "?"


def kept_sections(path: Path, skip: set[str]) -> list[tuple[str, str, list[str]]]:
    """(name, table row, section lines) of each script in an existing RESULTS.md not in skip."""
    if not path.exists():
        return []
    lines = path.read_text().splitlines()
    rows: dict[str, str] = {}
    sections: dict[str, list[str]] = {}
    current: str | None = None
    for line in lines:
        if line.startswith("| `") and current is None:
            name = line.split("`")[1]
            rows[name] = line
        elif line.startswith("## "):
            current = line[3:].strip()
            sections[current] = [line]
        elif current is not None:
            sections[current].append(line)
    return [
        (name, rows.get(name, f"| `{name}` | | | kept |"), _trim(sec))
        for name, sec in sections.items()
        if name not in skip
    ]


def _trim(sec: list[str]) -> list[str]:
    while sec and not sec[-1].strip():
        sec = sec[:-1]
    return sec


def run_one(name: str, args: list[str], timeout: float) -> dict[str, Any]:
    cmd = [".venv/bin/python", f"bench/{name}", *args]
    exe = [sys.executable, str(BENCH / name), *args]
    load0 = os.getloadavg()
    # when and at which commit it started: an hour's soak outlives later commits
    started = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    at_commit = commit()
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
        "date": started,
        "commit": at_commit,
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
    return (
        f"{platform.node()}: {os.cpu_count()} CPUs ({cpu}), Python "
        f"{platform.python_version()}, {platform.system()} {platform.release()}, "
        f"commit {commit()}"
    )


def write_results(
    runs: list[dict[str, Any]],
    quick: bool,
    path: Path,
    kept: list[tuple[str, str, list[str]]] | None = None,
) -> None:
    kept = kept or []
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
        "figures: `results.json` beside it.",
        "",
        *(
            [
                "Sections of scripts not run this time (`--merge`) are kept from earlier runs:",
                "each says when and at which commit it ran.",
                "",
            ]
            if kept
            else []
        ),
        "| script | measures | wall (s) | status |",
        "|---|---|---|---|",
    ]
    for r in runs:
        what = PLAN.get(r["name"], ([], [], ""))[2]
        status = "ok" if r["rc"] == 0 else f"FAILED ({r['rc']})"
        lines.append(f"| `{r['name']}` | {what} | {r['wall_s']:.0f} | {status} |")
    lines += [row for _, row, _ in kept]
    for r in runs:
        lines += [
            "",
            f"## {r['name']}",
            "",
            "```",
            r["command"],
            "```",
            "",
            f"run {r['date']} at commit {r['commit']}; wall {r['wall_s']:.1f} s, exit "
            f"{r['rc']}, load average {r['load_before'][0]:.2f} before, "
            f"{r['load_after'][0]:.2f} after",
            "",
            "```text",
            r["output"].rstrip() or "(no output)",
            "```",
        ]
        if r["rc"] != 0 and r["stderr_tail"]:
            lines += ["", "stderr (last lines):", "", "```text", r["stderr_tail"], "```"]
    for _, _, sec in kept:
        lines += ["", *sec]
    path.write_text("\n".join(lines) + "\n")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs of the long benches")
    ap.add_argument("--soak-seconds", type=float, help="override the soak's duration")
    ap.add_argument("--only", help="comma-separated script names")
    ap.add_argument("--out", default=str(BENCH / "RESULTS.md"))
    ap.add_argument("--timeout", type=float, default=5400.0, help="per script, seconds")
    ap.add_argument(
        "--merge", action="store_true", help="keep the sections of scripts not run this time"
    )
    args = ap.parse_args()
    todo = scripts()
    if args.only:
        want = {n if n.endswith(".py") else f"{n}.py" for n in args.only.split(",")}
        todo = [n for n in todo if n in want]
    out_md = Path(args.out)
    kept = kept_sections(out_md, set(todo)) if args.merge else []
    json_path = out_md.with_name("results.json")  # beside the Markdown
    kept_json: list[dict[str, Any]] = []
    if args.merge and json_path.exists():
        kept_names = {n for n, _, _ in kept}
        kept_json = [e for e in json.loads(json_path.read_text()) if e.get("name") in kept_names]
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
        write_results(runs, args.quick, out_md, kept)
    fresh = [
        {
            "name": r["name"],
            "date": r["date"],
            "commit": r["commit"],
            "command": r["command"],
            "rc": r["rc"],
            "wall_s": r["wall_s"],
            "data": r["data"],
        }
        for r in runs
    ]
    json_path.write_text(json.dumps(fresh + kept_json, indent=1) + "\n")
    return 0 if all(r["rc"] == 0 for r in runs) else 1


if __name__ == "__main__":
    sys.exit(main())
