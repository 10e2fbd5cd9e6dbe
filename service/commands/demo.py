"""Run the service on the embedded simulator over loopback (no sensors needed).

Writes a demo configuration (the reference layout on 127.0.0.1), starts
``python -m simulator.live`` as a child process streaming every sensor's real wire format,
and runs the service reading those sockets exactly as it would read hardware. Prints where
the REST API and the Zenoh endpoint are and a one-line live status; runs until stopped
(Ctrl-C, SIGTERM) or for ``--duration`` seconds.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import TextIO

from api_schema.defaults import default_config
from service.app import Service, install_stop_signals
from service.commands.run import describe
from service.commands.serving import start_logging
from service.settings import (
    ConfigError,
    add_override_arguments,
    apply_overrides,
    load_config,
    resolve_api_key,
    save_config,
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--workdir",
        default="feednav-demo",
        help="directory for the demo config and captures (default: %(default)s)",
    )
    p.add_argument("--config", help="use this configuration instead of writing the demo one")
    p.add_argument("--scenario", default="paper", help="simulator scenario (default: paper)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--base-port",
        type=int,
        default=9100,
        help="sensor ports are base+1.. on 127.0.0.1 (default: %(default)s)",
    )
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument(
        "--status-interval", type=float, default=1.0, help="seconds between status lines (0: none)"
    )
    p.add_argument("--log-level", default="WARNING")
    p.add_argument(
        "--no-simulator", action="store_true", help="do not start the simulator (run it yourself)"
    )
    add_override_arguments(p)


def demo_config_path(args: argparse.Namespace) -> Path:
    if args.config:
        return Path(args.config)
    work = Path(args.workdir)
    work.mkdir(parents=True, exist_ok=True)
    path = work / "feednav-demo.toml"
    from simulator.emit import scenario_config
    from simulator.scenario import Scenario

    # the service configured for the sensors the embedded simulator plays: the scenario's
    # rates, data-sheet errors and total-station timing (a tracking instrument or the seed
    # paper's, which date their replies differently)
    cfg = scenario_config(Scenario.load(args.scenario), default_config(base_port=args.base_port))
    raw = cfg.model_dump(mode="python")
    raw["capture"]["directory"] = str(work / "captures")
    for sensor in raw["sensors"]:
        if sensor["kind"] == "total_station":
            # the reply timeout's default (4 s) already outlasts the paper's 2.4 s cycle;
            # the simulator and the service share this machine's two cores: a reply can
            # leave tens of ms after its measurement, as a real instrument's latency would
            sensor["time_sigma_s"] = max(sensor["time_sigma_s"], 0.02)
    from service.settings import validate_config

    save_config(validate_config(raw, "demo"), path, comments=True)
    return path


def start_simulator(args: argparse.Namespace, config: Path) -> subprocess.Popen[bytes]:
    cmd = [
        sys.executable,
        "-m",
        "simulator.live",
        "--scenario",
        args.scenario,
        "--config",
        str(config),
        "--seed",
        str(args.seed),
    ]
    return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, start_new_session=True)


def stop_child(proc: subprocess.Popen[bytes], grace_s: float = 3.0) -> int | None:
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                proc.kill()
            proc.wait(grace_s)
    return proc.returncode


async def _status(svc: Service, interval: float, out: TextIO) -> None:
    tty = out.isatty()
    while True:
        await asyncio.sleep(interval)
        line = svc.status_line()
        if tty:
            out.write("\r\033[K" + line[: os.get_terminal_size(out.fileno()).columns - 1])
        else:
            out.write(line + "\n")
        out.flush()


async def _demo(svc: Service, args: argparse.Namespace, sim: subprocess.Popen[bytes] | None) -> int:
    stop = asyncio.Event()
    remove = install_stop_signals(stop)
    tasks: list[asyncio.Task[None]] = []

    def started(s: Service) -> None:
        print(describe(s), flush=True)
        print(f"REST {s.rest_url}", flush=True)
        if args.status_interval > 0:
            tasks.append(asyncio.create_task(_status(s, args.status_interval, sys.stdout)))

    async def watch() -> None:
        t_end = None if args.duration is None else time.monotonic() + args.duration
        while not stop.is_set():
            if t_end is not None and time.monotonic() >= t_end:
                stop.set()
            if sim is not None and sim.poll() is not None:
                print(f"\nfeednav demo: simulator exited ({sim.returncode})", file=sys.stderr)
                stop.set()
            await asyncio.sleep(0.1)

    tasks.append(asyncio.create_task(watch()))
    try:
        await svc.run(stop, on_started=started)
    finally:
        for t in tasks:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await t
        remove()
    print("\nfeednav demo: stopped", flush=True)
    return 0


def main(args: argparse.Namespace) -> int:
    start_logging(args)
    path = demo_config_path(args)
    try:
        cfg = apply_overrides(load_config(path), args)
    except ConfigError as err:
        print(f"feednav demo: refusing configuration {err.source}:", file=sys.stderr)
        for p in err.problems:
            print(f"  {p}", file=sys.stderr)
        return 2
    if cfg != load_config(path):
        # the simulator reads the effective configuration; a user's --config stays untouched
        work = Path(args.workdir)
        work.mkdir(parents=True, exist_ok=True)
        path = work / "feednav-demo.toml"
        save_config(cfg, path, comments=True)
    svc = Service(cfg, config_path=path, api_key=resolve_api_key(cfg))
    sim = None if args.no_simulator else start_simulator(args, path)
    try:
        return asyncio.run(_demo(svc, args, sim))
    except RuntimeError as err:
        print(f"feednav demo: {err}", file=sys.stderr)
        return 1
    finally:
        if sim is not None:
            stop_child(sim)
