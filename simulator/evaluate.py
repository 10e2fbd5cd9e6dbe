"""Accuracy the way the seed paper reports it: Ave and RMS of X, Y, Z, yaw, pitch, roll.

``evaluate(run_dir)`` compares ``est_cabin.csv`` / ``est_stewart.csv`` (from ``feednav
replay``) with ``truth_cabin.csv`` / ``truth_stewart.csv`` (from ``feednav simulate``): the
truth is interpolated to each estimate's time, the error is estimate minus truth (yaw
wrapped to +-180 deg), and each phase of ``scenario.json`` except the alignment prelude
gets its statistics. Like the paper's Tables 4-6, "rms" is the RMS about the phase mean (the
paper's yaw Ave of -0.175 deg beside an RMS of 0.018 deg can only be that); ``rms_total``
includes the mean and is what the requirement is checked against.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
Progress = Callable[[float, float], None]

BODIES = ("cabin", "stewart")
KEYS = ("x_mm", "y_mm", "z_mm", "yaw_deg", "pitch_deg", "roll_deg")
LABELS = ("X", "Y", "Z", "yaw", "pitch", "roll")

# DESIGN §1: RMS per axis / per angle
REQUIREMENT = {"cabin": (15.0, 0.1), "stewart": (3.0, 0.1)}


def _row(vals: tuple[float, ...]) -> dict[str, float]:
    return dict(zip(KEYS, vals, strict=True))


# seed paper Tables 4 (cabin, tracking), 5 (Stewart, tracking), 6 (both, changing source)
PAPER: dict[str, dict[str, dict[str, dict[str, float]]]] = {
    "cabin": {
        "tracking": {
            "ave": _row((-0.11, 0.27, 2.84, -0.175, -0.002, -0.001)),
            "rms": _row((5.58, 4.05, 5.62, 0.018, 0.095, 0.095)),
        },
        "changing": {
            "ave": _row((-0.96, 6.72, 2.90, -0.120, -0.141, -0.137)),
            "rms": _row((14.56, 6.43, 6.12, 0.088, 0.094, 0.061)),
        },
    },
    "stewart": {
        "tracking": {
            "ave": _row((-2.82, -1.00, 2.48, 0.110, -0.004, -0.001)),
            "rms": _row((2.62, 1.91, 2.76, 0.027, 0.078, 0.093)),
        },
        "changing": {
            "ave": _row((-0.62, -0.13, 4.26, 0.078, 0.006, -0.172)),
            "rms": _row((2.99, 2.48, 2.99, 0.049, 0.093, 0.075)),
        },
    },
}


def load_trajectory(path: str | Path) -> tuple[Array, Array]:
    """(t, (N, 6) x, y, z [m], yaw, pitch, roll [deg]) of a DESIGN §7 trajectory CSV."""
    path = Path(path)
    with path.open() as f:
        header = [h.strip() for h in f.readline().split(",")]
    cols = [header.index(c) for c in ("t", "x", "y", "z", "yaw", "pitch", "roll")]
    data = np.loadtxt(path, delimiter=",", skiprows=1, usecols=cols, ndmin=2)
    ok = np.all(np.isfinite(data), axis=1)
    data = data[ok]
    order = np.argsort(data[:, 0], kind="stable")
    return data[order, 0], data[order, 1:]


def wrap_deg(a: Array) -> Array:
    return np.asarray((a + 180.0) % 360.0 - 180.0, dtype=float)


def errors(est_t: Array, est: Array, truth_t: Array, truth: Array) -> tuple[Array, Array]:
    """Times inside the truth's span and the (N, 6) errors in mm and deg."""
    inside = (est_t >= truth_t[0]) & (est_t <= truth_t[-1])
    t = est_t[inside]
    tv = truth.copy()
    tv[:, 3] = np.unwrap(np.radians(tv[:, 3])) * 180.0 / math.pi
    ref = np.column_stack([np.interp(t, truth_t, tv[:, j]) for j in range(6)])
    err = est[inside] - ref
    err[:, :3] *= 1e3
    err[:, 3:] = wrap_deg(err[:, 3:])
    return t, err


def phase_stats(err: Array) -> dict[str, Any]:
    if err.shape[0] == 0:
        nan = _row((math.nan,) * 6)
        return {"ave": nan, "rms": dict(nan), "rms_total": dict(nan), "n": 0}
    ave = err.mean(axis=0)
    rms = err.std(axis=0)
    tot = np.sqrt(np.mean(err**2, axis=0))
    return {
        "ave": _row(tuple(float(v) for v in ave)),
        "rms": _row(tuple(float(v) for v in rms)),
        "rms_total": _row(tuple(float(v) for v in tot)),
        "n": int(err.shape[0]),
    }


def evaluate(
    run_dir: str | Path,
    figures: bool = True,
    progress: Progress | None = None,
    reference: str = "truth",
) -> dict[str, Any]:
    """Write report.json, report.md (and the figures) into ``run_dir``; return the report.

    ``reference="plan"`` compares with the planned trajectories instead (the seed paper's
    reference for the Stewart platform, which then includes its control error) and writes
    report_plan.json / report_plan.md and no figures.
    """
    if reference not in ("truth", "plan"):
        raise ValueError(f"reference must be 'truth' or 'plan', not {reference!r}")
    run = Path(run_dir)
    suffix = "" if reference == "truth" else "_plan"
    figures = figures and reference == "truth"
    meta = json.loads((run / "scenario.json").read_text())
    phases = [p for p in meta["phases"] if p["name"] != "align"]
    report: dict[str, Any] = {}
    series: dict[str, Any] = {}
    steps = float(len(BODIES) + (1 if figures else 0))
    for i, body in enumerate(BODIES):
        tt, tv = load_trajectory(run / f"{reference}_{body}.csv")
        est_path = run / f"est_{body}.csv"
        if not est_path.exists():
            raise FileNotFoundError(f"{est_path} missing: run `feednav replay` first")
        et, ev = load_trajectory(est_path)
        t, err = errors(et, ev, tt, tv)
        report[body] = {}
        for ph in phases:
            m = (t >= ph["start"]) & (t < ph["end"])
            report[body][ph["name"]] = phase_stats(err[m])
        series[body] = {"truth": (tt, tv), "est": (et, ev), "err": (t, err)}
        if progress is not None:
            progress(float(i + 1), steps)
    (run / f"report{suffix}.json").write_text(json.dumps(report, indent=1) + "\n")
    modes = mode_shares(run / "published.jsonl", phases)
    figs: list[str] = []
    if figures:
        from simulator.figures import draw_all

        figs = draw_all(run, meta, series)
        if progress is not None:
            progress(steps, steps)
    (run / f"report{suffix}.md").write_text(markdown(report, meta, figs, reference, modes))
    return report


def mode_shares(
    published: Path, phases: list[dict[str, Any]]
) -> dict[str, dict[str, dict[str, float]]]:
    """Share of the published poses in each mode, per body and phase (replay's
    published.jsonl; empty when there is none)."""
    counts: dict[str, dict[str, dict[str, int]]] = {}
    if not published.exists():
        return {}
    with published.open("rb") as f:
        for line in f:
            try:
                msg = json.loads(line)
                t, body, mode = float(msg["t"]), str(msg["body"]), str(msg["mode"])
            except (ValueError, KeyError, TypeError):
                continue
            for ph in phases:
                if ph["start"] <= t < ph["end"]:
                    c = counts.setdefault(body, {}).setdefault(ph["name"], {})
                    c[mode] = c.get(mode, 0) + 1
    return {
        b: {ph: {m: n / sum(c.values()) for m, n in sorted(c.items())} for ph, c in v.items()}
        for b, v in counts.items()
    }


def _fmt(v: float, key: str) -> str:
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
                lines.append(f"| {name} | " + " | ".join(_fmt(vals[k], k) for k in KEYS) + " |")
            lines.append(
                "| requirement (RMS) | "
                + " | ".join(f"{req_mm:g}" if j < 3 else f"{req_deg:g}" for j in range(6))
                + " |"
            )
            lines += ["", _verdict(body, stats), ""]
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


# ------------------------------------------------------------------------------ Monte Carlo


def run_verdicts(
    reports: list[dict[str, Any]], seeds: list[int] | None = None
) -> list[dict[str, Any]]:
    """Per run, body and phase: the worst axes by both RMS kinds and whether each meets the
    requirement (``rms`` about the phase mean, the paper's; ``rms_total`` with the mean)."""
    out: list[dict[str, Any]] = []
    for i, r in enumerate(reports):
        row: dict[str, Any] = {"seed": seeds[i] if seeds is not None else i}
        for body in BODIES:
            req_mm, req_deg = REQUIREMENT[body]
            for ph, st in r.get(body, {}).items():
                cell: dict[str, Any] = {}
                for stat in ("rms", "rms_total"):
                    mm, deg = worst_axes(st, stat)
                    cell[stat] = {"mm": mm, "deg": deg, "meets": mm <= req_mm and deg <= req_deg}
                row[f"{body}.{ph}"] = cell
        out.append(row)
    return out


def monte_carlo_summary(
    reports: list[dict[str, Any]], seeds: list[int] | None = None
) -> dict[str, Any]:
    """Mean, standard deviation, min and max over runs of every Ave and RMS entry, and each
    run's verdict against the requirement (``per_run``)."""
    out: dict[str, Any] = {"runs": len(reports), "per_run": run_verdicts(reports, seeds)}
    for body in BODIES:
        phases = sorted({p for r in reports for p in r.get(body, {})})
        out[body] = {}
        for ph in phases:
            out[body][ph] = {}
            for stat in ("ave", "rms", "rms_total"):
                vals = np.array(
                    [
                        [r[body][ph][stat][k] for k in KEYS]
                        for r in reports
                        if ph in r.get(body, {})
                    ],
                    dtype=float,
                )
                out[body][ph][stat] = {
                    k: {
                        "mean": float(np.nanmean(vals[:, j])),
                        "std": float(np.nanstd(vals[:, j])),
                        "min": float(np.nanmin(vals[:, j])),
                        "max": float(np.nanmax(vals[:, j])),
                    }
                    for j, k in enumerate(KEYS)
                }
    return out


def monte_carlo_markdown(summary: dict[str, Any], scenario: str, seeds: list[int]) -> str:
    lines = [
        f"# Monte Carlo: scenario `{scenario}`, {summary['runs']} runs (seeds "
        f"{', '.join(map(str, seeds))})",
        "",
        "mean ± standard deviation over the runs [min, max]; units mm and degrees.",
        "",
    ]
    for body in BODIES:
        for ph, st in summary.get(body, {}).items():
            lines += [
                f"## {body.capitalize()} — {ph}",
                "",
                "| | " + " | ".join(LABELS) + " |",
                "|---|" + "---:|" * 6,
            ]
            for stat in ("ave", "rms", "rms_total"):
                cells = [
                    f"{_fmt(st[stat][k]['mean'], k)} ± {_fmt(st[stat][k]['std'], k)} "
                    f"[{_fmt(st[stat][k]['min'], k)}, {_fmt(st[stat][k]['max'], k)}]"
                    for k in KEYS
                ]
                lines.append(f"| {stat} | " + " | ".join(cells) + " |")
            lines.append("")
    lines += _per_run_markdown(summary.get("per_run", []))
    return "\n".join(lines)


def _per_run_markdown(per_run: list[dict[str, Any]]) -> list[str]:
    """Each run's worst axes per body and phase, RMS about the mean / total RMS."""
    if not per_run:
        return []
    cols = [k for k in per_run[0] if k != "seed"]
    lines = [
        "## Each run against the requirement",
        "",
        "Worst position axis (mm) and worst angle (°) per body and phase: RMS about the phase "
        "mean (the paper's) / total RMS (with the mean); ✗ where the requirement (cabin 15 mm, "
        "Stewart 3 mm, 0.1°) is missed.",
        "",
        "| seed | " + " | ".join(cols) + " |",
        "|---|" + "---|" * len(cols),
    ]
    for row in per_run:
        cells = []
        for c in cols:
            a, t = row[c]["rms"], row[c]["rms_total"]
            cells.append(
                f"{a['mm']:.2f}{'' if a['meets'] else ' ✗'} / {t['mm']:.2f}"
                f"{'' if t['meets'] else ' ✗'} mm, {a['deg']:.3f} / {t['deg']:.3f}°"
            )
        lines.append(f"| {row['seed']} | " + " | ".join(cells) + " |")
    n = len(per_run)
    lines += [""]
    for c in cols:
        k_rms = sum(1 for r in per_run if r[c]["rms"]["meets"])
        k_tot = sum(1 for r in per_run if r[c]["rms_total"]["meets"])
        lines.append(
            f"- {c}: meets in {k_rms} of {n} runs (RMS about the mean), {k_tot} of {n} (total RMS)"
        )
    lines.append("")
    return lines
