"""Run the service on real sensors: feednav run --config FILE.

``--role primary|standby`` makes it one of a failover pair (both fuse, one publishes);
``--via-gateway`` reads every sensor from a gateway's raw keys (``feednav gateway``) instead
of its configured transport, so a gateway and both instances can share one file.
"""

from __future__ import annotations

import argparse

from api_schema.config import FeedNavConfig
from api_schema.keys import Keys
from service.app import Service
from service.commands.serving import add_config_arguments, banner_tail, serve_config
from service.settings import add_override_arguments, resolve_api_key, validate_config


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_config_arguments(p)
    p.add_argument(
        "--role",
        choices=("single", "primary", "standby"),
        help="failover role (default from config: output.role, single)",
    )
    p.add_argument(
        "--via-gateway",
        action="store_true",
        help="read every sensor from <prefix>/raw/<name> (a feednav gateway) instead of its "
        "configured transport",
    )
    add_override_arguments(p)


def via_gateway(cfg: FeedNavConfig) -> FeedNavConfig:
    """``cfg`` with every sensor's transport ``zenoh:<prefix>/raw/<name>``."""
    keys = Keys(cfg.output.key_prefix)
    raw = cfg.model_dump(mode="python")
    for s in raw["sensors"]:
        s["transport"] = f"zenoh:{keys.raw(s['name'])}"
    return validate_config(raw, "--via-gateway")


def describe(svc: Service) -> str:
    role = "" if svc.role == "single" else f" ({svc.role})"
    published = (
        f"poses on {svc.keys.cabin_pose}, {svc.keys.stewart_pose} "
        f"at {svc.config.output.pose_rate_hz:g} Hz"
    )
    return (
        f"FeedNav {svc.instance}{role}: REST {svc.rest_url}  (docs {svc.rest_url}/docs)\n"
        + banner_tail(svc, published)
    )


def main(args: argparse.Namespace) -> int:
    def adjust(cfg: FeedNavConfig) -> FeedNavConfig:
        if getattr(args, "role", None):
            raw = cfg.model_dump(mode="python")
            raw["output"]["role"] = args.role
            cfg = validate_config(raw, "--role")
        if getattr(args, "via_gateway", False):
            cfg = via_gateway(cfg)
        return cfg

    def make(cfg: FeedNavConfig) -> Service:
        # with --via-gateway the running transports are not the file's: PUT /config applies
        # (filter, geometry) but is not written back over the file the gateway shares
        path = None if getattr(args, "via_gateway", False) else args.config
        return Service(cfg, config_path=path, api_key=resolve_api_key(cfg))

    return serve_config(args, make, describe, adjust)
