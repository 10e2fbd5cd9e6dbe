"""Monte Carlo seeds: simulate, replay and evaluate each seed, here, on every core, or a cluster.

A seed is one task: ``run_seed(SeedJob)``, a top-level function of picklable data, which a
spawned process or a dask worker runs as it is. Each seed owns its directory and its own
random streams, so a seed's numbers do not depend on where it ran or what ran before it, and
``run_seeds`` returns the reports in the order of the jobs, however the seeds finish.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from simulator.scenario import Scenario

Report = dict[str, Any]


@dataclass(frozen=True)
class SeedJob:
    scenario: Scenario
    run: str  # the seed's directory; absolute, so that a worker elsewhere writes it there
    seed: int
    reference: str = "truth"


Done = Callable[[SeedJob], None]


def run_seed(job: SeedJob) -> Report:
    """Simulate, replay and evaluate one seed (no figures); return its report."""
    from service.replay import replay_capture
    from simulator.emit import simulate
    from simulator.evaluate import evaluate

    run = Path(job.run)
    simulate(job.scenario, run, seed=job.seed)
    replay_capture(run / "capture.jsonl", run)
    return evaluate(run, figures=False, reference=job.reference)


def default_workers() -> int:
    return os.cpu_count() or 1


def run_seeds(
    jobs: Sequence[SeedJob],
    workers: int = 1,
    scheduler: str | None = None,
    done: Done | None = None,
) -> list[Report]:
    """Every job's report, in the order of ``jobs``; ``done`` is called as each one finishes.

    ``scheduler`` (``tcp://host:8786``): on that dask.distributed cluster. Otherwise in up to
    ``workers`` spawned processes (numba's and the BLAS's threads make fork unsafe); one
    worker, or one job, runs here, one seed after the other. The first failure (or Ctrl-C) is
    raised and the other seeds are stopped.
    """
    if scheduler is not None:
        return _on_cluster(jobs, scheduler, done)
    if min(workers, len(jobs)) <= 1:
        reports = []
        for job in jobs:
            reports.append(run_seed(job))
            if done is not None:
                done(job)
        return reports
    return _in_processes(jobs, min(workers, len(jobs)), done)


PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _die_with_parent(parent: int) -> None:
    """A worker's initializer: end with the process that started it, however that ended.

    The parent's SIGTERM is turned into the stop below (``_terminated``), but a parent killed
    outright (SIGKILL, the OOM killer) runs nothing: without this its workers would run
    their seeds to the end, orphans loading the machine. Linux only (prctl); elsewhere the
    workers still end at their next seed, when the pool's queue is gone.
    """
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    if os.getppid() != parent:  # the parent died before the prctl took hold
        os._exit(1)


@contextlib.contextmanager
def _terminated() -> Iterator[None]:
    """SIGTERM raised as KeyboardInterrupt meanwhile, so that it stops the seeds as Ctrl-C
    does (only the main thread can take a signal handler; elsewhere nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    old = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _in_processes(jobs: Sequence[SeedJob], workers: int, done: Done | None) -> list[Report]:
    reports: dict[int, Report] = {}
    ctx = multiprocessing.get_context("spawn")
    with (
        _terminated(),
        ProcessPoolExecutor(
            max_workers=workers,
            mp_context=ctx,
            initializer=_die_with_parent,
            initargs=(os.getpid(),),
        ) as pool,
    ):
        try:  # from the first submit: a signal then must not leave the seeds to run out
            index: dict[Future[Report], int] = {
                pool.submit(run_seed, job): i for i, job in enumerate(jobs)
            }
            for fut in as_completed(index):
                i = index[fut]
                reports[i] = fut.result()
                if done is not None:
                    done(jobs[i])
        except BaseException:  # a seed failed, or Ctrl-C: stop the others now
            _stop(pool)
            raise
    return [reports[i] for i in range(len(jobs))]


def _stop(pool: ProcessPoolExecutor) -> None:
    """Cancel the seeds not started and end the running ones.

    shutdown(cancel_futures=True) alone leaves each worker its seed and the one queued next
    (a worker takes a KeyboardInterrupt as that seed's result and goes on); Python 3.14 has
    terminate_workers() for this, 3.11 only the pool's own list of processes.
    """
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for proc in procs:
        proc.terminate()
    for proc in procs:
        proc.join(timeout=10.0)
    pool.shutdown(wait=False, cancel_futures=True)


def _on_cluster(jobs: Sequence[SeedJob], address: str, done: Done | None) -> list[Report]:
    from distributed import Client
    from distributed import as_completed as completed

    reports: dict[int, Report] = {}
    with Client(address, set_as_default=False) as client:  # type: ignore[no-untyped-call]
        # pure=False: a seed run again is run again (its files rewritten), not looked up
        futures = client.map(run_seed, list(jobs), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        finished = completed(futures, loop=client.loop, with_results=True)  # type: ignore[no-untyped-call]
        try:
            for fut, report in finished:
                i = index[fut.key]
                reports[i] = report
                if done is not None:
                    done(jobs[i])
        except BaseException:
            client.cancel(futures)
            raise
    return [reports[i] for i in range(len(jobs))]
