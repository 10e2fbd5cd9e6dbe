"""Run the sensor links only and publish their raw chunks on Zenoh: feednav gateway --config FILE.

Reads every enabled sensor of the configuration (transports, framing, the GeoCOM dialogue),
captures as ``run`` does, and puts each chunk with its time on ``<prefix>/raw/<sensor>`` for
the fusion instances (``feednav run --via-gateway``, or ``transport = "zenoh:<key>"``). REST
(``/health``, ``/readyz``, ``/metrics``) as the service's, without poses.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import sys

from service.gateway import Gateway
from service.settings import (
    ConfigError,
    add_override_arguments,
    apply_overrides,
    load_config,
    resolve_api_key,
)
from service.signals import install_stop_signals


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", required=True, help="TOML configuration file")
    p.add_argument("--check", action="store_true", help="validate the configuration and exit")
    p.add_argument("--log-level", default="INFO")
    add_override_arguments(p)


def describe(gw: Gateway) -> str:
    out = gw.config.output
    where = ", ".join(out.listen) if out.listen else "(not listening)"
    if out.connect:
        where += "; connects to " + ", ".join(out.connect)
    return (
        f"FeedNav gateway {gw.instance}: REST {gw.rest_url}\n"
        f"  Zenoh {out.mode} on {where}; {len(gw.links.sensors)} sensors on "
        f"{gw.keys.raw('<sensor>')}\n"
        f"  capture: {gw.capture.path if gw.capture else 'off'}"
    )


async def serve(gw: Gateway) -> int:
    stop = asyncio.Event()
    remove = install_stop_signals(stop)
    try:
        await gw.run(stop, on_started=lambda g: print(describe(g), flush=True))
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
    gw = Gateway(cfg, config_path=args.config, api_key=resolve_api_key(cfg))
    try:
        return asyncio.run(serve(gw))
    except RuntimeError as err:
        print(f"feednav: {err}", file=sys.stderr)
        return 1
