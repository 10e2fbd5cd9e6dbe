"""How long `feednav simulate` takes for the paper scenario, step by step (README figure).

Run: .venv/bin/python bench/bench_simulate.py [--scenario paper] [--seed 1]
Prints wall and CPU time of the truth, each sensor kind, the capture writer and the totals.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from simulator.emit import scenario_config, sensor_chunks, write_capture, write_truth
from simulator.feed_support import FeedSupportTruth
from simulator.scenario import Scenario


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    scn = Scenario.load(args.scenario)
    cfg = scenario_config(scn)
    marks: list[tuple[str, float, float]] = []
    w0, c0 = time.perf_counter(), time.process_time()
    last = [w0, c0]

    def mark(name: str) -> None:
        w, c = time.perf_counter(), time.process_time()
        marks.append((name, w - last[0], c - last[1]))
        last[0], last[1] = w, c

    truth = FeedSupportTruth(scn, cfg, args.seed)
    mark("truth (sky, plan, splines)")
    chunks = sensor_chunks(truth, cfg, args.seed, truth.t_begin, truth.t_end, progress=mark)
    with tempfile.TemporaryDirectory() as d:
        n = write_capture(Path(d) / "capture.jsonl", cfg, chunks, truth.t_begin)
        mark("capture.jsonl")
        write_truth(truth, Path(d))
        mark("truth csv files")
        size = (Path(d) / "capture.jsonl").stat().st_size
    span = truth.t_end - truth.t_begin
    for name, w, c in marks:
        print(f"{name:32s} {w:7.2f} s wall {c:7.2f} s cpu")
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    print(
        f"{'total':32s} {wall:7.2f} s wall {cpu:7.2f} s cpu  ({span:.0f} s scenario, "
        f"{span / cpu:.0f}x real time per CPU second, {n} records, {size / 1e6:.0f} MB)"
    )


if __name__ == "__main__":
    main()
