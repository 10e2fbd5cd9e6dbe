"""Short cuts of a shipped scenario for tests: the scenario file of one, and a capture
simulated from it."""

from __future__ import annotations

from pathlib import Path


def short_scenario(
    base: str,
    name: str,
    description: str,
    *,
    source_s: float,
    align_s: float,
    changing_s: float,
    slew_end_s: float,
    extra: str = "",
) -> str:
    """The TOML of ``base`` cut short: ``align_s`` of alignment, then ``source_s`` of source
    with ``changing_s`` of source change; the slew from az 328, za 11 deg runs from 2 s to
    ``slew_end_s``. ``extra``: more lines of the ``[slew]`` table."""
    return f"""
base = "{base}"
name = "{name}"
description = "{description}"
[source]
duration_s = {source_s}
[phases]
align_s = {align_s}
changing_s = {changing_s}
[slew]
from_az_deg = 328.0
from_za_deg = 11.0
start_s = 2.0
end_s = {slew_end_s}
{extra}"""


def simulated_capture(d: Path, scenario: str, seed: int) -> Path:
    """Simulate the scenario TOML ``scenario`` with ``seed`` in folder ``d``; its capture."""
    from simulator.emit import simulate

    (d / "short.toml").write_text(scenario)
    simulate(str(d / "short.toml"), d / "sim", seed=seed)
    return d / "sim" / "capture.jsonl"
