"""gpsd's own decoding of real receivers' NMEA logs (shared/data/gpsd-nmea), for the tests.

Each ``<log>.log.chk`` lists the log's sentences, each followed by the JSON reports gpsd gave
after it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

DATA = Path(__file__).resolve().parents[3] / "shared" / "data" / "gpsd-nmea"


def gpsd_reports(name: str) -> list[tuple[bytes, list[dict[str, Any]]]]:
    """The sentences of log ``name`` (``<name>.log``), each with gpsd's reports after it."""
    out: list[tuple[bytes, list[dict[str, Any]]]] = []
    for raw in (DATA / f"{name}.log.chk").read_bytes().splitlines():
        if raw.startswith(b"$"):
            out.append((raw, []))
        elif raw.startswith(b"{") and out:
            out[-1][1].append(json.loads(raw))
    return out
