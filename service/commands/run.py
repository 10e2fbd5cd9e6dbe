"""Run the service on real sensors: feednav run --config FILE.

``--role primary|standby`` makes it one of a failover pair (both fuse, one publishes);
``--via-gateway`` reads every sensor from a gateway's raw keys (``feednav gateway``) instead
of its configured transport, so a gateway and both instances can share one file.
"""

from __future__ import annotations

import argparse
import logging

from api_schema.config import FeedNavConfig
from api_schema.keys import Keys
from service.app import Service
from service.commands.serving import check_only, refuse, serve_until_stopped, where
from service.settings import (
    ConfigError,
    add_override_arguments,
    apply_overrides,
    load_config,
    resolve_api_key,
    validate_config,
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", required=True, help="TOML configuration file")
    p.add_argument("--check", action="store_true", help="validate the configuration and exit")
    p.add_argument("--log-level", default="INFO")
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
    cfg = svc.config
    out = cfg.output
    role = "" if svc.role == "single" else f" ({svc.role})"
    return (
        f"FeedNav {svc.instance}{role}: REST {svc.rest_url}  (docs {svc.rest_url}/docs)\n"
        f"  Zenoh {out.mode} on {where(out)}; poses on {svc.keys.cabin_pose}, "
        f"{svc.keys.stewart_pose} at {out.pose_rate_hz:g} Hz\n"
        f"  capture: {svc.capture.path if svc.capture else 'off'}"
    )


def main(args: argparse.Namespace) -> int:
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(message)s")
    try:
        cfg = apply_overrides(load_config(args.config), args)
        if getattr(args, "role", None):
            raw = cfg.model_dump(mode="python")
            raw["output"]["role"] = args.role
            cfg = validate_config(raw, "--role")
        if getattr(args, "via_gateway", False):
            cfg = via_gateway(cfg)
    except ConfigError as err:
        return refuse(err)
    if check_only(args, cfg):
        return 0
    # with --via-gateway the running transports are not the file's: PUT /config applies
    # (filter, geometry) but is not written back over the file the gateway shares
    path = None if getattr(args, "via_gateway", False) else args.config
    svc = Service(cfg, config_path=path, api_key=resolve_api_key(cfg))
    return serve_until_stopped(svc, describe)
