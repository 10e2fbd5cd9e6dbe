"""``feednav``: argparse front end; one module per subcommand in ``service.commands``.

Each command module exposes ``add_arguments(parser)``, ``main(args) -> int`` and a
docstring whose first line is the subcommand's help. A module that is missing or fails to
import leaves its subcommand listed as unavailable instead of breaking the others.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from types import ModuleType

COMMANDS: tuple[str, ...] = (
    "run",
    "gateway",
    "demo",
    "replay",
    "simulate",
    "evaluate",
    "align",
    "decode",
    "status",
    "schema",
)


def _load(name: str) -> tuple[ModuleType | None, str | None]:
    try:
        return importlib.import_module(f"service.commands.{name}"), None
    except Exception as err:  # a helper's module not written yet, or broken
        return None, f"{type(err).__name__}: {err}"


def build_parser(
    only: str | None = None,
) -> tuple[argparse.ArgumentParser, dict[str, ModuleType | str]]:
    """The parser; with ``only``, just that command's module is imported (fast start)."""
    parser = argparse.ArgumentParser(
        prog="feednav",
        description="Real-time position and attitude of FAST's feed cabin and Stewart manipulator.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    loaded: dict[str, ModuleType | str] = {}
    for name in COMMANDS:
        if only is not None and name != only:
            sub.add_parser(name, help="(see feednav --help)", add_help=False)
            loaded[name] = "not loaded"
            continue
        mod, err = _load(name)
        if mod is None or not hasattr(mod, "main"):
            why = err or "module has no main()"
            sub.add_parser(name, help=f"(unavailable: {why})", add_help=False)
            loaded[name] = why
            continue
        doc = (mod.__doc__ or name).strip().splitlines()[0]
        p = sub.add_parser(name, help=doc, description=(mod.__doc__ or "").strip())
        add = getattr(mod, "add_arguments", None)
        if add is not None:
            add(p)
        loaded[name] = mod
    return parser, loaded


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    first = next((a for a in argv if not a.startswith("-")), None)
    only = first if first in COMMANDS and "-h" not in argv[:1] else None
    parser, loaded = build_parser(only)
    args, rest = parser.parse_known_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    mod = loaded[args.command]
    if isinstance(mod, str):
        print(f"feednav {args.command}: this subcommand is unavailable ({mod})", file=sys.stderr)
        return 2
    if rest:
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    result = mod.main(args)
    return int(result) if result is not None else 0


if __name__ == "__main__":
    sys.exit(main())
