"""Write the JSON Schema of the Zenoh messages (pose, health, actuators)."""

from __future__ import annotations

import argparse

from api_schema.export import SCHEMA_DIR, write_schemas
from api_schema.keys import DEFAULT_PREFIX


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default=str(SCHEMA_DIR), help="directory (default: %(default)s)")
    p.add_argument("--prefix", default=DEFAULT_PREFIX, help="Zenoh key prefix named in $comment")


def main(args: argparse.Namespace) -> int:
    for path in write_schemas(args.out, args.prefix):
        print(path)
    return 0
