"""What ``run`` and ``gateway`` share: their first arguments, the Zenoh and capture lines of
the start banner, and ``serve_config``: the logging, the configuration with its overrides (or its
refusal, or ``--check``'s verdict), then serving a process until SIGINT/SIGTERM."""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys
from collections.abc import Callable
from typing import TypeVar

from api_schema.config import FeedNavConfig, ZenohOutput
from service.base import ServiceBase
from service.settings import ConfigError, apply_overrides, load_config
from service.signals import install_stop_signals

P = TypeVar("P", bound=ServiceBase)


def add_config_arguments(p: argparse.ArgumentParser) -> None:
    """``--config``, ``--check`` and ``--log-level`` (the overrides go last, with
    ``service.settings.add_override_arguments``)."""
    p.add_argument("--config", required=True, help="TOML configuration file")
    p.add_argument("--check", action="store_true", help="validate the configuration and exit")
    p.add_argument("--log-level", default="INFO")


def start_logging(args: argparse.Namespace) -> None:
    """Log at ``--log-level`` on stderr, with the time and the logger's name."""
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(message)s")


def refuse(err: ConfigError) -> int:
    """Say why the configuration is refused; the exit status 2."""
    print(f"feednav: refusing configuration {err.source}:", file=sys.stderr)
    for p in err.problems:
        print(f"  {p}", file=sys.stderr)
    return 2


def check_only(args: argparse.Namespace, cfg: FeedNavConfig) -> bool:
    """With ``--check``: say the configuration is valid; True (then exit 0)."""
    if args.check:
        print(f"{args.config}: valid ({len(cfg.sensors)} sensors)")
    return bool(args.check)


def where(out: ZenohOutput) -> str:
    """Where the Zenoh session listens and connects, for the start banner."""
    at = ", ".join(out.listen) if out.listen else "(not listening)"
    if out.connect:
        at += "; connects to " + ", ".join(out.connect)
    return at


def banner_tail(proc: ServiceBase, published: str) -> str:
    """The start banner's last lines: the Zenoh session and what ``proc`` puts on it
    (``published``), then the capture file."""
    out = proc.config.output
    return (
        f"  Zenoh {out.mode} on {where(out)}; {published}\n"
        f"  capture: {proc.capture.path if proc.capture else 'off'}"
    )


async def serve(proc: P, describe: Callable[[P], str]) -> int:
    """Run ``proc`` until SIGINT/SIGTERM, printing ``describe(proc)`` once it is up."""
    stop = asyncio.Event()
    remove = install_stop_signals(stop)
    try:
        await proc.run(stop, on_started=lambda p: print(describe(p), flush=True))
    finally:
        remove()
    return 0


def serve_until_stopped(proc: P, describe: Callable[[P], str]) -> int:
    """``serve`` in a new event loop; 1 (with the reason) when it could not start."""
    try:
        return asyncio.run(serve(proc, describe))
    except RuntimeError as err:
        print(f"feednav: {err}", file=sys.stderr)
        return 1


def serve_config(
    args: argparse.Namespace,
    make: Callable[[FeedNavConfig], P],
    describe: Callable[[P], str],
    adjust: Callable[[FeedNavConfig], FeedNavConfig] | None = None,
) -> int:
    """A serving command's ``main``: ``--config`` with the overrides (and ``adjust``, which may
    refuse it too), then ``make(cfg)`` served until stopped; the exit status."""
    start_logging(args)
    try:
        cfg = apply_overrides(load_config(args.config), args)
        if adjust is not None:
            cfg = adjust(cfg)
    except ConfigError as err:
        return refuse(err)
    if check_only(args, cfg):
        return 0
    return serve_until_stopped(make(cfg), describe)
