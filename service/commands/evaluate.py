"""Compare replayed estimates with the simulator's truth: the paper's tables and figures."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from service.monte_carlo import SeedJob, default_workers, run_seeds
from service.progress import progress_bar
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
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=_positive,
        metavar="N",
        help="with --monte-carlo: seeds in N processes at once (default: one per CPU, "
        f"{default_workers()} here); 1 runs them one after the other in this process",
    )
    where.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="with --monte-carlo: run the seeds on this dask.distributed cluster "
        "(tcp://HOST:8786); each worker writes its seeds' directories under DIR on its own "
        "file system, the summary is written here",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _positive(text: str) -> int:
    n = int(text)
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, not {n}")
    return n


def _one(run: Path, figures: bool, quiet: bool, reference: str = "truth") -> dict[str, object]:
    with progress_bar(f"evaluate {run.name}", "steps", quiet) as progress:
        return evaluate(run, figures=figures, progress=progress, reference=reference)


def _monte_carlo(args: argparse.Namespace) -> int:
    from simulator.scenario import Scenario

    scenario = Scenario.load(args.scenario)  # here: a bad name fails before any seed runs
    root = Path(args.dir)
    seeds = list(range(args.seed, args.seed + args.monte_carlo))
    jobs = [
        SeedJob(scenario, str((root / f"seed{seed:03d}").absolute()), seed, args.reference)
        for seed in seeds
    ]

    def done(job: SeedJob) -> None:
        print(f"seed {job.seed}: done ({root / Path(job.run).name})", file=sys.stderr)

    workers = default_workers() if args.workers is None else args.workers
    reports = run_seeds(jobs, workers=workers, scheduler=args.scheduler, done=done)
    summary = monte_carlo_summary(reports, seeds)
    root.mkdir(parents=True, exist_ok=True)  # on a cluster, the seeds may be elsewhere
    (root / "report_mc.json").write_text(json.dumps(summary, indent=1) + "\n")
    (root / "report_mc.md").write_text(monte_carlo_markdown(summary, scenario.name, seeds))
    print((root / "report_mc.md").read_text())
    return 0


def main(args: argparse.Namespace) -> int:
    if args.monte_carlo <= 0 and (args.workers is not None or args.scheduler is not None):
        print("feednav evaluate: --workers and --scheduler need --monte-carlo", file=sys.stderr)
        return 2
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
