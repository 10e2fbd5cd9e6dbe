"""Replay speed of the simulated paper scenario, as a multiple of real time on one core.

Run: .venv/bin/python bench/bench_replay.py [--scenario paper] [--seed 0] [--work DIR]
     [--against DIR]  (DIR: another checkout, e.g. ``git archive REV | tar -x -C DIR``)

1. ``simulator.emit.simulate`` writes the scenario's capture (two IMUs at 200 Hz, six GNSS
   at 20 Hz, six total stations, weather, encoders; the alignment prelude included), unless
   ``--work`` already holds one.
2. ``service.replay.replay_capture`` (the live path's decoders, navigators and pose
   decimator) runs over it in a child process pinned to one CPU (``sched_setaffinity``,
   BLAS threads 1), three times: the whole layout, the cabin alone (its IMU and antennas),
   the Stewart platform alone (its IMU, total stations, weather, encoders; without the
   cabin's estimates its chain has no cabin pose), and a baseline in the same run: reading
   and decoding every record with no navigator ("decode", in blocks as replay does;
   "decode_records", one ``DecoderBank.feed`` per record as live). Speed =
   capture span / wall time, and span / CPU time of the child (the figure that holds on a
   busy machine). Each variant runs ``--repeat`` times, interleaved with the others; the
   best run is reported, with the median and every run's CPU seconds beside it. The
   child imports the code and loads the compiled kernels (``fusion.warmup.warm_up``, about
   0.8 s from the cache) before the clock starts.
3. With ``--against DIR`` every run is repeated with the code of the checkout DIR, right
   after this tree's, and each variant's CPU time is given as a ratio (this tree / DIR, of
   the best runs and of the medians): the comparison that holds on a shared machine.

The last line is a JSON object with every figure.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CABIN = ("imu_cabin", "gnss")
STEWART = ("imu_stewart", "ts", "weather", "actuators")


def _variant_config(header_cfg: dict[str, Any], variant: str) -> Any:
    from service.settings import validate_config

    raw = json.loads(json.dumps(header_cfg))
    keep = {"all": None, "cabin": CABIN, "stewart": STEWART}[variant]
    if keep is not None:
        for s in raw["sensors"]:
            s["enabled"] = s["name"].startswith(keep)
    return validate_config(raw, f"bench variant {variant}")


def child(capture: str, variant: str, cpu: int) -> dict[str, Any]:
    """Replay ``capture`` on one CPU; return the figures."""
    os.sched_setaffinity(0, {cpu})
    from fusion.warmup import warm_up
    from service.capture import CaptureReader
    from service.replay import replay_capture

    warm_up()  # the compiled kernels load from their cache before the clock, as imports do

    if variant in ("decode", "decode_records"):
        return decode_only(capture, cpu, variant)
    cfg = _variant_config(CaptureReader.open(capture).config, variant)
    with tempfile.TemporaryDirectory() as out:
        c0 = time.process_time()
        w0 = time.perf_counter()
        res = replay_capture(capture, out, cfg=cfg)
        wall = time.perf_counter() - w0
        cpu_s = time.process_time() - c0
    return {
        "variant": variant,
        "cpu": cpu,
        "span_s": res.span_s,
        "wall_s": wall,
        "cpu_s": cpu_s,
        "x_real_time_wall": res.span_s / wall,
        "x_real_time_cpu": res.span_s / cpu_s,
        "records": res.records,
        "samples": res.samples,
        "estimates": res.estimates,
        "published": res.published,
        "navigator_errors": res.navigator_errors,
    }


def decode_only(capture: str, cpu: int, variant: str = "decode") -> dict[str, Any]:
    """The baseline: read the capture and decode every record, no navigators: in blocks as
    replay does (``decode``), or one record at a time through ``DecoderBank.feed`` as live
    (``decode_records``); the first with the cyclic collector as ``replay_capture`` has it
    (``replay_collector``), the second as live has it."""
    from contextlib import nullcontext
    from itertools import islice

    from service.capture import CaptureReader
    from service.decoders import DecoderBank
    from service.replay import DECODE_RECORDS, decode_block, replay_collector
    from service.settings import validate_config

    reader = CaptureReader.open(capture)
    bank = DecoderBank(validate_config(reader.config, "capture header"))
    c0 = time.process_time()
    w0 = time.perf_counter()
    n = samples = 0
    t_first = t_last = None
    with replay_collector() if variant == "decode" else nullcontext():
        if variant == "decode":
            records = reader.records()
            while block := list(islice(records, DECODE_RECORDS)):
                n += len(block)
                if t_first is None:
                    t_first = block[0].t
                t_last = block[-1].t
                samples += len(decode_block(bank, block))
        else:
            for rec in reader.records():
                n += 1
                if t_first is None:
                    t_first = rec.t
                t_last = rec.t
                samples += len(bank.feed(rec.stream, rec.dir, rec.data, rec.t))
    wall = time.perf_counter() - w0
    cpu_s = time.process_time() - c0
    span = (t_last or 0.0) - (t_first or 0.0)
    return {
        "variant": variant,
        "cpu": cpu,
        "span_s": span,
        "wall_s": wall,
        "cpu_s": cpu_s,
        "x_real_time_wall": span / wall,
        "x_real_time_cpu": span / cpu_s,
        "records": n,
        "samples": samples,
        "estimates": {},
        "published": {},
        "navigator_errors": {},
    }


def run_child(capture: Path, variant: str, cpu: int, tree: Path = ROOT) -> dict[str, Any]:
    """One run of ``variant`` in a child, with the code of ``tree`` (a checkout)."""
    env = dict(os.environ)
    for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[k] = "1"
    r = subprocess.run(
        [
            sys.executable,
            str(tree / "bench" / "bench_replay.py"),
            "--child",
            variant,
            "--capture",
            str(capture),
            "--cpu",
            str(cpu),
        ],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        timeout=3600,
        check=True,
    )
    return dict(json.loads(r.stdout.strip().splitlines()[-1]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--work", help="directory with (or for) capture.jsonl")
    ap.add_argument("--cpu", type=int, default=None, help="CPU to pin the replay to")
    ap.add_argument("--variants", default="all,cabin,stewart,decode,decode_records")
    ap.add_argument(
        "--repeat",
        type=int,
        default=3,
        help="runs of each variant, interleaved; the best is reported (timeit's rule: the "
        "others are slower by what else the machine did), with the median beside it",
    )
    ap.add_argument(
        "--against",
        help="another checkout (e.g. a git archive of an earlier commit): every variant also "
        "runs with its code, interleaved with this tree's runs, and the CPU-time ratios "
        "(this tree / that one, best and median) are printed",
    )
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--capture", help=argparse.SUPPRESS)
    args = ap.parse_args()
    cpu = args.cpu if args.cpu is not None else max(os.sched_getaffinity(0))
    if args.child:
        print(json.dumps(child(args.capture, args.child, cpu)))
        return 0
    work = Path(args.work or tempfile.mkdtemp(prefix="bench-replay-"))
    capture = work / "capture.jsonl"
    sim_s = None
    if not capture.exists():
        from simulator.emit import simulate

        w0 = time.perf_counter()
        simulate(args.scenario, work, seed=args.seed)
        sim_s = time.perf_counter() - w0
    size_mb = capture.stat().st_size / 1e6
    took = f", simulated in {sim_s:.0f} s" if sim_s else ""
    print(f"capture {capture} ({size_mb:.0f} MB){took}")
    variants = args.variants.split(",")
    trees = {"": ROOT}
    if args.against:
        trees["against"] = Path(args.against).resolve()
    runs: dict[tuple[str, str], list[dict[str, Any]]] = {
        (tree, v): [] for v in variants for tree in trees
    }
    for _ in range(max(1, args.repeat)):
        for v in variants:  # interleaved: a slow spell of the machine hits every variant
            for tree, path in trees.items():
                runs[tree, v].append(run_child(capture, v, cpu, path))
    rows = []
    best_cpu: dict[tuple[str, str], tuple[float, float]] = {}
    for (tree, v), vruns in runs.items():
        best = min(vruns, key=lambda r: r["cpu_s"])
        cpus = sorted(r["cpu_s"] for r in vruns)
        best["cpu_s_runs"] = cpus
        best["x_real_time_cpu_median"] = best["span_s"] / cpus[len(cpus) // 2]
        best["tree"] = str(trees[tree])
        best_cpu[tree, v] = (cpus[0], cpus[len(cpus) // 2])
        rows.append(best)
        r = best
        name = f"{v} ({tree})" if tree else v
        print(
            f"replay {name:8s}: {r['span_s']:.0f} s of capture in {r['wall_s']:.1f} s wall "
            f"({r['x_real_time_wall']:.0f}x real time), {r['cpu_s']:.1f} s CPU "
            f"({r['x_real_time_cpu']:.0f}x; median of {len(cpus)} runs "
            f"{r['x_real_time_cpu_median']:.0f}x, CPU s {', '.join(f'{c:.1f}' for c in cpus)}); "
            f"{r['records']} records, {r['samples']} samples, estimates {r['estimates']}",
            flush=True,
        )
    ratios = {}
    if args.against:
        for v in variants:
            (b, m), (b0, m0) = best_cpu["", v], best_cpu["against", v]
            ratios[v] = {"best": b / b0, "median": m / m0}
            print(
                f"CPU time {v}: this tree / {args.against}: best {b / b0:.3f}, median {m / m0:.3f}"
            )
    load = os.getloadavg()
    print(
        json.dumps(
            {
                "bench": "replay",
                "scenario": args.scenario,
                "capture_mb": size_mb,
                "cpu_pinned": cpu,
                "loadavg": load,
                "results": rows,
                "cpu_ratio_against": ratios,
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
