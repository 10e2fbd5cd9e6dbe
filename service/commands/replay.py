"""Replay a capture through the decoders and navigators; write trajectory CSVs."""

from __future__ import annotations

import argparse
import json
import sys

from service.progress import progress_bar
from service.replay import replay_capture
from service.settings import ConfigError, load_config


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("capture", help="capture file (JSON Lines, DESIGN §7)")
    p.add_argument("--out", required=True, help="directory for est_cabin.csv, est_stewart.csv")
    p.add_argument("--config", help="use this configuration instead of the capture's header")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--every-sample",
        action="store_true",
        help="an estimate per IMU sample in the CSVs (slower; default: the published poses)",
    )


def main(args: argparse.Namespace) -> int:
    cfg = None
    try:
        if args.config:
            cfg = load_config(args.config)
    except ConfigError as err:
        print(f"feednav replay: {err}", file=sys.stderr)
        return 2
    with progress_bar("replay", "s", args.quiet) as progress:
        try:
            res = replay_capture(
                args.capture, args.out, cfg=cfg, progress=progress, every_sample=args.every_sample
            )
        except (OSError, ValueError) as err:
            print(f"feednav replay: {err}", file=sys.stderr)
            return 1
    summary = {k: v for k, v in res.as_dict().items() if k not in ("files",)}
    print(json.dumps({"files": res.files, **summary}, indent=1))
    return 0
