"""Simulate a scenario: capture.jsonl, truth trajectories, source track, scenario.json."""

from __future__ import annotations

import argparse
import json
import sys

from service.progress import progress_bar
from simulator.emit import simulate
from simulator.scenario import available


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scenario",
        default="paper",
        help=f"scenario name ({', '.join(available())}) or a TOML file",
    )
    p.add_argument("--out", help="directory to write into (created)")
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed, same files)")
    p.add_argument(
        "--no-errors",
        action="store_true",
        help="error-free sensors (the truth in the sensors' wire formats)",
    )
    p.add_argument("--list", action="store_true", help="list the shipped scenarios and exit")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def main(args: argparse.Namespace) -> int:
    if args.list:
        for name in available():
            print(name)
        return 0
    if not args.out:
        print("feednav simulate: --out DIR is required", file=sys.stderr)
        return 2
    with progress_bar("simulate", "steps", args.quiet) as progress:
        try:
            res = simulate(
                args.scenario,
                args.out,
                seed=args.seed,
                errors=not args.no_errors,
                progress=progress,
            )
        except (OSError, ValueError, KeyError) as err:
            print(f"feednav simulate: {err}", file=sys.stderr)
            return 1
    print(
        json.dumps(
            {
                "out": str(res.out_dir),
                "records": res.records,
                "span_s": res.t_end - res.t_begin,
                "phases": res.phases,
            },
            indent=1,
        )
    )
    return 0
