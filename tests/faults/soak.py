"""A soak of ``feednav demo``: the simulator's real streams for N seconds, then the accounts.

The service runs as ``feednav demo --no-simulator`` in a child process; the simulator's
``run_live`` runs in this process (a thread) with an ``on_send`` hook that counts every
datagram and the frames in it, per sensor. Every second the service's resident memory and
CPU time are read from ``/proc``. At the end the simulator stops first, the service gets a
moment to drain, and each UDP sensor's frames sent are compared with what the service
counted: decoded frames plus refused ones (``/health``), plus datagrams its UDP queue
overflowed. Lost = sent - counted; on loopback it must be zero.
"""

from __future__ import annotations

import asyncio
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from api_schema.config import FeedNavConfig
from tests.faults.harness import ServiceProcess, fault_config, wait_for

CLK_TCK = os.sysconf("SC_CLK_TCK")
PAGE = os.sysconf("SC_PAGE_SIZE")


def frames_in(kind: str, data: bytes) -> int:
    """How many protocol frames a datagram of ``kind`` carries."""
    if kind == "imu":
        return len(data) // 36
    if kind == "gnss":
        return data.count(b"$")
    return max(1, data.count(b"\n"))


def proc_sample(pid: int) -> tuple[float, float]:
    """(CPU seconds used so far, resident set in bytes) of a process."""
    with open(f"/proc/{pid}/stat") as f:
        parts = f.read().rsplit(")", 1)[1].split()
    cpu = (int(parts[11]) + int(parts[12])) / CLK_TCK
    with open(f"/proc/{pid}/statm") as f:
        rss = int(f.read().split()[1]) * PAGE
    return cpu, float(rss)


@dataclass
class SoakResult:
    duration_s: float
    sent: dict[str, int]
    counted: dict[str, int]
    lost: dict[str, int]
    bad_frames: dict[str, dict[str, int]]
    rss_mb: list[tuple[float, float]]
    cpu_share: float
    rss_slope_mb_per_h: float
    rss_growth_mb: float
    modes: dict[str, str]
    fusion: dict[str, Any] = field(default_factory=dict)
    ts_used: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


class LiveSimulator:
    """``simulator.live.run_live`` in a thread, counting what it sends."""

    def __init__(self, cfg: FeedNavConfig, scenario: str = "paper", seed: int = 0) -> None:
        self.cfg = cfg
        self.scenario = scenario
        self.seed = seed
        self.kinds = {s.name: s.kind for s in cfg.sensors}
        self.sent: dict[str, int] = {}
        self.datagrams: dict[str, int] = {}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None

    def _on_send(self, name: str, _t: float, data: bytes) -> None:
        self.datagrams[name] = self.datagrams.get(name, 0) + 1
        self.sent[name] = self.sent.get(name, 0) + frames_in(self.kinds.get(name, ""), data)

    def start(self) -> LiveSimulator:
        from simulator.live import run_live

        ready = threading.Event()

        def run() -> None:
            loop = asyncio.new_event_loop()
            self._loop = loop

            async def main() -> None:
                self._stop = asyncio.Event()
                ready.set()
                await run_live(
                    self.scenario, self.cfg, self._stop, self.seed, on_send=self._on_send
                )

            try:
                loop.run_until_complete(main())
            except BaseException as err:  # reported by stop()
                self.error = err
            finally:
                loop.close()

        self._thread = threading.Thread(target=run, name="live-sim", daemon=True)
        self._thread.start()
        ready.wait(30.0)
        return self

    def stop(self) -> None:
        loop, self._loop = self._loop, None
        if loop is not None and self._stop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(30.0)
        err, self.error = self.error, None
        if err is not None:
            raise RuntimeError(f"simulator failed: {err!r}") from err


def soak_config(workdir: Path) -> FeedNavConfig:
    """The reference layout (demo's) on a free port block, short alignment, capture here.

    The total stations' default reply timeout (4 s) outlasts the simulated 2.4 s cycle.
    """
    return fault_config(workdir)


def run_soak(
    duration_s: float, workdir: Path, sample_s: float = 1.0, scenario: str = "paper"
) -> SoakResult:
    workdir.mkdir(parents=True, exist_ok=True)
    cfg = soak_config(workdir)
    svc = ServiceProcess(
        cfg,
        workdir,
        command="demo",
        extra_args=("--no-simulator", "--status-interval", "0", "--workdir", str(workdir)),
    )
    svc.start()
    sim = LiveSimulator(cfg, scenario)
    samples: list[tuple[float, float, float]] = []
    try:
        assert svc.proc is not None
        pid = svc.proc.pid
        sim.start()
        wait_for(lambda: sum(sim.sent.values()) > 0, 60.0, 0.1, "simulator streaming")
        t0 = time.monotonic()
        cpu0, _ = proc_sample(pid)
        while (now := time.monotonic()) - t0 < duration_s:
            cpu, rss = proc_sample(pid)
            samples.append((now - t0, cpu, rss))
            time.sleep(max(0.0, sample_s - (time.monotonic() - now)))
        cpu1, _ = proc_sample(pid)
        wall = time.monotonic() - t0
        # the modes while the plant still streams: once it stops, /health honestly says
        # invalid (no estimate for the watchdog's time)
        live = svc.health()
        sim.stop()
        time.sleep(1.0)  # let the service drain its sockets and queue
        h = svc.health()
    finally:
        try:
            sim.stop()
        finally:
            svc.stop()
    counted: dict[str, int] = {}
    bad: dict[str, dict[str, int]] = {}
    for s in h["sensors"]:
        if s["name"] not in sim.sent:
            continue
        dropped = {k: v for k, v in s["bad_frames"].items() if k != "queue_full"}
        bad[s["name"]] = dict(s["bad_frames"])
        counted[s["name"]] = int(s["frames"]) + sum(dropped.values())
    lost = {n: sim.sent[n] - counted.get(n, 0) for n in sim.sent}
    t = np.array([x[0] for x in samples])
    rss = np.array([x[2] for x in samples]) / 1e6
    half = t >= t[-1] / 3.0  # after the warm-up
    slope = float(np.polyfit(t[half], rss[half], 1)[0]) * 3600.0 if half.sum() > 3 else 0.0
    return SoakResult(
        duration_s=wall,
        sent=dict(sim.sent),
        counted=counted,
        lost=lost,
        bad_frames=bad,
        rss_mb=[(round(float(a), 1), round(float(b), 2)) for a, b in zip(t, rss, strict=True)],
        cpu_share=(cpu1 - cpu0) / wall,
        rss_slope_mb_per_h=slope,
        rss_growth_mb=float(rss[half][-1] - rss[half][0]) if half.any() else 0.0,
        modes={n["body"]: n["mode"] for n in live["navigators"]},
        fusion=dict(h.get("fusion", {})),
        ts_used={s["name"]: s["used"] for s in h["sensors"] if s["kind"] == "total_station"},
    )
