"""Run the service on real sensors: feednav run --config FILE."""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys

from service.app import Service, install_stop_signals
from service.settings import (
    ConfigError,
    add_override_arguments,
    apply_overrides,
    load_config,
    resolve_api_key,
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", required=True, help="TOML configuration file")
    p.add_argument("--check", action="store_true", help="validate the configuration and exit")
    p.add_argument("--log-level", default="INFO")
    add_override_arguments(p)


def describe(svc: Service) -> str:
    cfg = svc.config
    out = cfg.output
    where = ", ".join(out.listen) if out.listen else "(not listening)"
    if out.connect:
        where += "; connects to " + ", ".join(out.connect)
    return (
        f"FeedNav {svc.instance}: REST {svc.rest_url}  (docs {svc.rest_url}/docs)\n"
        f"  Zenoh {out.mode} on {where}; poses on {svc.keys.cabin_pose}, "
        f"{svc.keys.stewart_pose} at {out.pose_rate_hz:g} Hz\n"
        f"  capture: {svc.capture.path if svc.capture else 'off'}"
    )


async def serve(svc: Service) -> int:
    stop = asyncio.Event()
    remove = install_stop_signals(stop)
    try:
        await svc.run(stop, on_started=lambda s: print(describe(s), flush=True))
    finally:
        remove()
    return 0


def main(args: argparse.Namespace) -> int:
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(message)s")
    try:
        cfg = apply_overrides(load_config(args.config), args)
    except ConfigError as err:
        print(f"feednav: refusing configuration {err.source}:", file=sys.stderr)
        for p in err.problems:
            print(f"  {p}", file=sys.stderr)
        return 2
    if args.check:
        print(f"{args.config}: valid ({len(cfg.sensors)} sensors)")
        return 0
    svc = Service(cfg, config_path=args.config, api_key=resolve_api_key(cfg))
    try:
        return asyncio.run(serve(svc))
    except RuntimeError as err:
        print(f"feednav: {err}", file=sys.stderr)
        return 1
