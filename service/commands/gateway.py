"""Run the sensor links only and publish their raw chunks on Zenoh: feednav gateway --config FILE.

Reads every enabled sensor of the configuration (transports, framing, the GeoCOM dialogue),
captures as ``run`` does, and puts each chunk with its time on ``<prefix>/raw/<sensor>`` for
the fusion instances (``feednav run --via-gateway``, or ``transport = "zenoh:<key>"``). REST
(``/health``, ``/readyz``, ``/metrics``) as the service's, without poses.
"""

from __future__ import annotations

import argparse
import logging

from service.commands.serving import check_only, refuse, serve_until_stopped, where
from service.gateway import Gateway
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


def describe(gw: Gateway) -> str:
    out = gw.config.output
    return (
        f"FeedNav gateway {gw.instance}: REST {gw.rest_url}\n"
        f"  Zenoh {out.mode} on {where(out)}; {len(gw.links.sensors)} sensors on "
        f"{gw.keys.raw('<sensor>')}\n"
        f"  capture: {gw.capture.path if gw.capture else 'off'}"
    )


def main(args: argparse.Namespace) -> int:
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(message)s")
    try:
        cfg = apply_overrides(load_config(args.config), args)
    except ConfigError as err:
        return refuse(err)
    if check_only(args, cfg):
        return 0
    gw = Gateway(cfg, config_path=args.config, api_key=resolve_api_key(cfg))
    return serve_until_stopped(gw, describe)
