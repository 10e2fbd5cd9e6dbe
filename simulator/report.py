"""The report of an evaluation, and what it is measured against.

The axes (``KEYS``, ``LABELS``), the bodies, the requirement (DESIGN §1) and the seed paper's
Tables 4-6 (``PAPER``); :func:`markdown` writes one run's ``report.md`` from the numbers of
:func:`simulator.evaluate.evaluate`, :mod:`simulator.monte_carlo_summary` those over runs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

BODIES = ("cabin", "stewart")
KEYS = ("x_mm", "y_mm", "z_mm", "yaw_deg", "pitch_deg", "roll_deg")
LABELS = ("X", "Y", "Z", "yaw", "pitch", "roll")

# DESIGN §1: RMS per axis / per angle
REQUIREMENT = {"cabin": (15.0, 0.1), "stewart": (3.0, 0.1)}


def by_axis(vals: tuple[float, ...]) -> dict[str, float]:
    """The six values keyed by ``KEYS``."""
    return dict(zip(KEYS, vals, strict=True))


# seed paper Tables 4 (cabin, tracking), 5 (Stewart, tracking), 6 (both, changing source)
PAPER: dict[str, dict[str, dict[str, dict[str, float]]]] = {
    "cabin": {
        "tracking": {
            "ave": by_axis((-0.11, 0.27, 2.84, -0.175, -0.002, -0.001)),
            "rms": by_axis((5.58, 4.05, 5.62, 0.018, 0.095, 0.095)),
        },
        "changing": {
            "ave": by_axis((-0.96, 6.72, 2.90, -0.120, -0.141, -0.137)),
            "rms": by_axis((14.56, 6.43, 6.12, 0.088, 0.094, 0.061)),
        },
    },
    "stewart": {
        "tracking": {
            "ave": by_axis((-2.82, -1.00, 2.48, 0.110, -0.004, -0.001)),
            "rms": by_axis((2.62, 1.91, 2.76, 0.027, 0.078, 0.093)),
        },
        "changing": {
            "ave": by_axis((-0.62, -0.13, 4.26, 0.078, 0.006, -0.172)),
            "rms": by_axis((2.99, 2.48, 2.99, 0.049, 0.093, 0.075)),
        },
    },
}


def fmt_axis(v: float, key: str) -> str:
    """``v`` of axis ``key`` as the tables write it (mm to 2 decimals, degrees to 3)."""
    if not math.isfinite(v):
        return "–"
    return f"{v:.2f}" if key.endswith("_mm") else f"{v:.3f}"


def worst_axes(stats: dict[str, Any], stat: str) -> tuple[float, float]:
    """(worst of X, Y, Z in mm, worst of yaw, pitch, roll in degrees) of one RMS kind."""
    vals = stats[stat]
    return max(vals[k] for k in KEYS[:3]), max(vals[k] for k in KEYS[3:])


def _verdict(body: str, stats: dict[str, Any]) -> str:
    req_mm, req_deg = REQUIREMENT[body]
    worst_mm, worst_deg = worst_axes(stats, "rms_total")
    if not (math.isfinite(worst_mm) and math.isfinite(worst_deg)):
        return "no estimates in this phase"
    ok = worst_mm <= req_mm and worst_deg <= req_deg
    return (
        f"worst total RMS {worst_mm:.2f} mm, {worst_deg:.3f}° against "
        f"{req_mm:g} mm, {req_deg:g}°: **{'meets' if ok else 'misses'}** the requirement"
    )


def _ratio(v: float) -> str:
    return f"{v:.2f}" if math.isfinite(v) else "–"


def _secs(v: float) -> str:
    return f"{v:.1f}" if math.isfinite(v) else "–"


def consistency_table(
    c: dict[str, Any], ratios: list[str], secs: Callable[[Any], str]
) -> list[str]:
    """A consistency table: the RMS/σ row (``ratios``, one cell per axis), then the seconds
    outside the requirement and outside 3σ (``c``'s entries, each put as ``secs`` puts it)."""
    return [
        "| | " + " | ".join(LABELS) + " | any |",
        "|---|" + "---:|" * 7,
        "| RMS/σ | " + " | ".join(ratios) + " | |",
        "| s outside requirement | "
        + " | ".join(secs(c["s_outside_requirement"][k]) for k in (*KEYS, "any"))
        + " |",
        "| s outside 3σ | "
        + " | ".join(secs(c["s_outside_3sigma"][k]) for k in (*KEYS, "any"))
        + " |",
        "",
    ]


def _consistency_markdown(body: str, c: dict[str, Any]) -> list[str]:
    """The RMS/σ and good-mode-outside table of one body and phase."""
    req_mm, req_deg = REQUIREMENT[body]
    who = (
        "in a good mode (not `aligning` or `invalid`)"
        if c["modes_known"]
        else "(no `mode` column: every estimate counted as good)"
    )
    return [
        f"Published σ against the error, {c['n_good']} estimates {who}, "
        f"{c['good_s']:.1f} s: RMS/σ (total RMS of the error over the RMS of σ; 1 is "
        f"honest, above 1 overconfident) and the seconds published while outside the "
        f"requirement ({req_mm:g} mm per axis, {req_deg:g}° per angle) or outside 3σ.",
        "",
        *consistency_table(c, [_ratio(c["rms_over_sigma"][k]) for k in KEYS], _secs),
    ]


def markdown(
    report: dict[str, Any],
    meta: dict[str, Any],
    figs: list[str],
    reference: str = "truth",
    modes: dict[str, dict[str, dict[str, float]]] | None = None,
) -> str:
    lines = [
        f"# Evaluation: scenario `{meta['name']}` (seed {meta['seed']})",
        "",
        str(meta.get("description", "")),
        "",
        f"Error = estimate − {'planned trajectory' if reference == 'plan' else 'truth'}. "
        "Ave and RMS per axis as in the seed paper's Tables 4–6 "
        "(RMS about the mean, as the paper's figures imply; `RMS total` includes the "
        "mean). Units mm and degrees. `paper` rows: the paper's measured values; "
        "requirement (DESIGN §1): cabin 15 mm / 0.1°, Stewart 3 mm / 0.1° RMS.",
        "",
    ]
    for body in BODIES:
        req_mm, req_deg = REQUIREMENT[body]
        for phase, stats in report.get(body, {}).items():
            lines += [
                f"## {body.capitalize()} — {phase} ({stats['n']} estimates)",
                "",
                "| | "
                + " | ".join(f"{lab} ({'mm' if j < 3 else 'deg'})" for j, lab in enumerate(LABELS))
                + " |",
                "|---|" + "---:|" * 6,
            ]
            paper = PAPER.get(body, {}).get(phase)
            rows = [("Ave", stats["ave"]), ("RMS", stats["rms"]), ("RMS total", stats["rms_total"])]
            if paper is not None:
                rows += [("paper Ave", paper["ave"]), ("paper RMS", paper["rms"])]
            for name, vals in rows:
                lines.append(f"| {name} | " + " | ".join(fmt_axis(vals[k], k) for k in KEYS) + " |")
            lines.append(
                "| requirement (RMS) | "
                + " | ".join(f"{req_mm:g}" if j < 3 else f"{req_deg:g}" for j in range(6))
                + " |"
            )
            lines += ["", _verdict(body, stats), ""]
            if "consistency" in stats:
                lines += _consistency_markdown(body, stats["consistency"])
            share = (modes or {}).get(body, {}).get(phase)
            if share:
                lines += [
                    "Published modes: "
                    + ", ".join(f"{m} {100 * v:.1f} %" for m, v in share.items()),
                    "",
                ]
    if figs:
        lines += ["## Figures", ""] + [f"![{Path(f).stem}]({Path(f).name})" for f in figs] + [""]
    return "\n".join(lines)
