"""Scenario files: TOML under ``simulator/scenarios/``, one per named run.

A scenario may start with ``base = "<other>"``: it is then the other scenario with these
tables merged over it (tables merge key by key; arrays and values replace). Times inside a
scenario are seconds from ``source.start_utc`` (the observation start, phase "changing");
the "align" prelude runs before it.
"""

from __future__ import annotations

import copy
import tomllib
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

SCENARIO_DIR = Path(__file__).with_name("scenarios")


def available() -> list[str]:
    """Names of the scenarios shipped with the simulator."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def load_dict(name_or_path: str, _depth: int = 0) -> dict[str, Any]:
    """The scenario's merged table (a name of a shipped scenario or a path to a TOML file)."""
    path = Path(name_or_path)
    if not path.suffix:
        path = SCENARIO_DIR / f"{name_or_path}.toml"
    if not path.is_file():
        raise FileNotFoundError(f"no scenario {name_or_path!r}; shipped: {', '.join(available())}")
    with path.open("rb") as f:
        data = tomllib.load(f)
    base = data.pop("base", None)
    if base is not None:
        if _depth > 8:
            raise ValueError("scenario base chain too deep")
        data = _merge(load_dict(str(base), _depth + 1), data)
    return data


@dataclass(frozen=True)
class Phase:
    name: str
    start: float
    end: float


@dataclass
class Scenario:
    """A loaded scenario: its table plus the absolute times derived from it."""

    name: str
    data: dict[str, Any]

    @classmethod
    def load(cls, name_or_path: str) -> Scenario:
        d = load_dict(name_or_path)
        return cls(str(d.get("name", Path(name_or_path).stem)), d)

    def section(self, key: str) -> dict[str, Any]:
        node: Any = self.data
        for part in key.split("."):
            node = node[part]
        if not isinstance(node, dict):
            raise KeyError(key)
        return node

    @property
    def t_start(self) -> float:
        """Observation start (UTC POSIX s)."""
        s = str(self.data["source"]["start_utc"])
        dt = datetime.fromisoformat(s.replace("Z", "+00:00"))
        if dt.tzinfo is None:
            dt = dt.replace(tzinfo=UTC)
        return dt.timestamp()

    @property
    def t_begin(self) -> float:
        """First simulated instant (the align prelude's start)."""
        return self.t_start - float(self.data["phases"]["align_s"])

    @property
    def t_end(self) -> float:
        return self.t_start + float(self.data["source"]["duration_s"])

    def phases(self) -> list[Phase]:
        t0 = self.t_start
        ch = float(self.data["phases"]["changing_s"])
        return [
            Phase("align", self.t_begin, t0),
            Phase("changing", t0, t0 + ch),
            Phase("tracking", t0 + ch, self.t_end),
        ]

    def rel(self, pairs: list[list[float]]) -> list[tuple[float, float]]:
        """Absolute (start, end) of intervals given in seconds from the observation start."""
        return [(self.t_start + float(a), self.t_start + float(b)) for a, b in pairs]
