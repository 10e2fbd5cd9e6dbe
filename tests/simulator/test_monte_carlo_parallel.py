"""evaluate --monte-carlo on every core and on a dask cluster: the same numbers as one by one."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from service.cli import main as feednav
from service.monte_carlo import SeedJob, run_seeds
from simulator.scenario import Scenario

# every file a seed writes whose bytes must not depend on where it ran (replay.json holds a
# wall time and the absolute paths)
REPO = Path(__file__).resolve().parents[2]
SEED_FILES = (
    "capture.jsonl",
    "est_cabin.csv",
    "est_stewart.csv",
    "published.jsonl",
    "report.json",
    "report.md",
)


def _mc(short_path: str, out: Path, *where: str) -> list[str]:
    args = ["evaluate", str(out), "--monte-carlo", "2", "--scenario", short_path, "--seed", "3"]
    assert feednav([*args, "--quiet", *where]) == 0
    return sorted(p.name for p in out.iterdir())


@pytest.fixture(scope="module")
def one_by_one(short_path: str, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("mc") / "sequential"
    _mc(short_path, out, "--workers", "1")
    return out


def _assert_same(a: Path, b: Path) -> None:
    for name in ("report_mc.json", "report_mc.md"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    for seed in ("seed003", "seed004"):
        for name in SEED_FILES:
            assert (a / seed / name).read_bytes() == (b / seed / name).read_bytes(), (seed, name)


def _cabin_tracking_x(run: Path) -> float:
    x = json.loads((run / "report.json").read_text())["cabin"]["tracking"]["rms"]["x_mm"]
    assert isinstance(x, float)
    return x


def test_the_reference_run_has_two_different_seeds(one_by_one: Path) -> None:
    # identical files below are only worth something if the seeds differ and hold numbers
    a, b = (_cabin_tracking_x(one_by_one / s) for s in ("seed003", "seed004"))
    assert math.isfinite(a) and math.isfinite(b) and 0.0 < a < 15.0 and a != b
    per_run = json.loads((one_by_one / "report_mc.json").read_text())["per_run"]
    assert [r["seed"] for r in per_run] == [3, 4]


def test_two_processes_give_the_same_files(
    one_by_one: Path, short_path: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    capsys.readouterr()
    names = _mc(short_path, tmp_path / "w2", "--workers", "2")
    out = capsys.readouterr()
    assert names == ["report_mc.json", "report_mc.md", "seed003", "seed004"]
    assert out.out == (one_by_one / "report_mc.md").read_text() + "\n"
    assert sorted(out.err.splitlines()) == [
        f"seed 3: done ({tmp_path / 'w2' / 'seed003'})",
        f"seed 4: done ({tmp_path / 'w2' / 'seed004'})",
    ]
    _assert_same(one_by_one, tmp_path / "w2")


def test_a_dask_cluster_gives_the_same_files(
    one_by_one: Path, short_path: str, tmp_path: Path
) -> None:
    from distributed import LocalCluster

    with LocalCluster(  # type: ignore[no-untyped-call]
        n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None
    ) as cluster:
        _mc(short_path, tmp_path / "dask", "--scheduler", cluster.scheduler_address)
    _assert_same(one_by_one, tmp_path / "dask")


def test_a_seed_that_fails_in_a_worker_fails_the_run(short_path: str, tmp_path: Path) -> None:
    (tmp_path / "file").write_text("")
    scn = Scenario.load(short_path)
    jobs = [SeedJob(scn, str(tmp_path / "file" / f"seed{s}"), s) for s in (1, 2)]
    with pytest.raises(NotADirectoryError):
        run_seeds(jobs, workers=2)


def test_workers_and_scheduler_are_for_monte_carlo_only(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert feednav(["evaluate", str(tmp_path), "--workers", "2"]) == 2
    assert "need --monte-carlo" in capsys.readouterr().err
    for bad in (["--workers", "0"], ["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"]):
        with pytest.raises(SystemExit):
            feednav(["evaluate", str(tmp_path), "--monte-carlo", "2", *bad])


PARENT = """
import sys
from service.monte_carlo import SeedJob, run_seeds
from simulator.scenario import Scenario

scn = Scenario.load("paper")  # minutes a seed: the workers are busy when the parent ends
run_seeds([SeedJob(scn, sys.argv[1] + f"/seed{s}", s) for s in (1, 2)], workers=2)
"""


@pytest.mark.parametrize("how", [signal.SIGTERM, signal.SIGKILL])
def test_the_workers_end_with_the_parent(how: signal.Signals, tmp_path: Path) -> None:
    """A Monte Carlo stopped (SIGTERM) or killed (SIGKILL) leaves no worker running its seed
    on: each one ends within seconds of its parent."""
    parent = subprocess.Popen([sys.executable, "-c", PARENT, str(tmp_path)], cwd=REPO)
    try:
        proc = psutil.Process(parent.pid)
        deadline = time.monotonic() + 60.0
        workers: list[psutil.Process] = []
        while time.monotonic() < deadline:
            workers = [c for c in proc.children() if "spawn_main" in " ".join(c.cmdline())]
            if len(workers) == 2 and all(w.cpu_times().user > 3.0 for w in workers):
                break  # both past their imports (about 1.5 s), into their seeds
            time.sleep(0.2)
        assert len(workers) == 2, proc.children()
        everyone = proc.children(recursive=True)
        parent.send_signal(how)
        assert parent.wait(timeout=20.0) != 0
        _, alive = psutil.wait_procs(everyone, timeout=20.0)
        assert not alive, [(p.pid, p.cmdline()) for p in alive]
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
