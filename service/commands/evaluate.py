"""Compare replayed estimates with the simulator's truth: the paper's tables and figures."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from simulator.evaluate import evaluate, monte_carlo_markdown, monte_carlo_summary


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "dir",
        help="run directory (simulate + replay output); with --monte-carlo "
        "the directory that receives one sub-directory per seed",
    )
    p.add_argument("--no-figures", action="store_true", help="tables only")
    p.add_argument(
        "--reference",
        choices=("truth", "plan"),
        default="truth",
        help="compare with the truth (default) or with the planned trajectory, as the seed "
        "paper does for the Stewart platform (writes report_plan.md/json)",
    )
    p.add_argument(
        "--monte-carlo",
        type=int,
        metavar="N",
        default=0,
        help="simulate, replay and evaluate N seeds, then summarise the spread",
    )
    p.add_argument("--scenario", default="paper", help="scenario for --monte-carlo")
    p.add_argument("--seed", type=int, default=0, help="first seed for --monte-carlo")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _one(run: Path, figures: bool, quiet: bool, reference: str = "truth") -> dict[str, object]:
    progress = None
    if not quiet:
        from service.progress import Progress

        progress = Progress(f"evaluate {run.name}", unit="steps")
    try:
        return evaluate(run, figures=figures, progress=progress, reference=reference)
    finally:
        if progress is not None:
            progress.close()


def _monte_carlo(args: argparse.Namespace) -> int:
    from service.replay import replay_capture
    from simulator.emit import simulate

    root = Path(args.dir)
    seeds = list(range(args.seed, args.seed + args.monte_carlo))
    reports = []
    for seed in seeds:
        run = root / f"seed{seed:03d}"
        simulate(args.scenario, run, seed=seed)
        replay_capture(run / "capture.jsonl", run)
        reports.append(_one(run, figures=False, quiet=True, reference=args.reference))
        print(f"seed {seed}: done ({run})", file=sys.stderr)
    summary = monte_carlo_summary(reports, seeds)
    (root / "report_mc.json").write_text(json.dumps(summary, indent=1) + "\n")
    from simulator.scenario import Scenario

    name = Scenario.load(args.scenario).name
    (root / "report_mc.md").write_text(monte_carlo_markdown(summary, name, seeds))
    print((root / "report_mc.md").read_text())
    return 0


def main(args: argparse.Namespace) -> int:
    try:
        if args.monte_carlo > 0:
            return _monte_carlo(args)
        _one(Path(args.dir), not args.no_figures, args.quiet, args.reference)
    except (OSError, ValueError, KeyError) as err:
        print(f"feednav evaluate: {err}", file=sys.stderr)
        return 1
    name = "report.md" if args.reference == "truth" else "report_plan.md"
    print((Path(args.dir) / name).read_text())
    return 0
