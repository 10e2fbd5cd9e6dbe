"""The short cuts of the shipped scenarios that tests simulate (one place for all of them),
and a capture simulated from one."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple


class Cut(NamedTuple):
    """How long a short cut runs: ``align_s`` of alignment, then ``source_s`` of source with
    ``changing_s`` of source change; the slew from az 328, za 11 deg runs from 2 s to
    ``slew_end_s``."""

    source_s: float
    align_s: float
    changing_s: float
    slew_end_s: float


def short_scenario(base: str, name: str, description: str, cut: Cut, extra: str = "") -> str:
    """The TOML of scenario ``base`` cut short as ``cut`` says. ``extra``: more lines of
    the ``[slew]`` table."""
    return f"""
base = "{base}"
name = "{name}"
description = "{description}"
[source]
duration_s = {cut.source_s}
[phases]
align_s = {cut.align_s}
changing_s = {cut.changing_s}
[slew]
from_az_deg = 328.0
from_za_deg = 11.0
start_s = 2.0
end_s = {cut.slew_end_s}
{extra}"""


# tests/simulator's (conftest.py: short_path)
SHORT = short_scenario(
    "paper",
    "short",
    "A 70 s cut of the paper scenario for tests",
    Cut(source_s=60.0, align_s=10.0, changing_s=30.0, slew_end_s=25.0),
)

# tests/service/test_replay.py's
SHORT_REPLAY = short_scenario(
    "paper",
    "short-replay",
    "A 25 s cut of the paper scenario: every sensor, for the block decoding",
    Cut(source_s=15.0, align_s=10.0, changing_s=10.0, slew_end_s=12.0),
)


def short_blocks(base: str) -> str:
    """tests/service/test_replay_blocks.py's: a 20 s alignment prelude, a 16 s source change,
    then tracking; every sensor."""
    return short_scenario(
        base,
        f"short-{base}",
        f"A 45 s cut of the {base} scenario, for the replay block sizes",
        Cut(source_s=25.0, align_s=20.0, changing_s=20.0, slew_end_s=18.0),
        extra="fit_max_speed = false\n",
    )


def simulated_capture(d: Path, scenario: str, seed: int) -> Path:
    """Simulate the scenario TOML ``scenario`` with ``seed`` in folder ``d``; its capture."""
    from simulator.emit import simulate

    (d / "short.toml").write_text(scenario)
    simulate(str(d / "short.toml"), d / "sim", seed=seed)
    return d / "sim" / "capture.jsonl"
