"""Run the sensor links only and publish their raw chunks on Zenoh: feednav gateway --config FILE.

Reads every enabled sensor of the configuration (transports, framing, the GeoCOM dialogue),
captures as ``run`` does, and puts each chunk with its time on ``<prefix>/raw/<sensor>`` for
the fusion instances (``feednav run --via-gateway``, or ``transport = "zenoh:<key>"``). REST
(``/health``, ``/readyz``, ``/metrics``) as the service's, without poses.
"""

from __future__ import annotations

import argparse

from api_schema.config import FeedNavConfig
from service.commands.serving import add_config_arguments, banner_tail, serve_config
from service.gateway import Gateway
from service.settings import add_override_arguments, resolve_api_key


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_config_arguments(p)
    add_override_arguments(p)


def describe(gw: Gateway) -> str:
    published = f"{len(gw.links.sensors)} sensors on {gw.keys.raw('<sensor>')}"
    return f"FeedNav gateway {gw.instance}: REST {gw.rest_url}\n" + banner_tail(gw, published)


def main(args: argparse.Namespace) -> int:
    def make(cfg: FeedNavConfig) -> Gateway:
        return Gateway(cfg, config_path=args.config, api_key=resolve_api_key(cfg))

    return serve_config(args, make, describe)
