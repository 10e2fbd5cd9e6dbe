"""What ``run`` and ``gateway`` share: refusing a bad configuration, the Zenoh line of the
start banner, and serving a process until SIGINT/SIGTERM."""

from __future__ import annotations

import argparse
import asyncio
import sys
from collections.abc import Callable
from typing import TypeVar

from api_schema.config import FeedNavConfig, ZenohOutput
from service.base import ServiceBase
from service.settings import ConfigError
from service.signals import install_stop_signals

P = TypeVar("P", bound=ServiceBase)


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
