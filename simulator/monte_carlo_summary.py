"""Monte Carlo: the statistics of several runs' evaluations, and their markdown.

:func:`monte_carlo_summary` takes the reports of :func:`simulator.evaluate.evaluate` (one per
seed): mean, standard deviation, min and max of every entry, the consistency over the runs
and each run's verdict against the requirement; :func:`monte_carlo_markdown` writes them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from simulator.report import (
    BODIES,
    KEYS,
    LABELS,
    REQUIREMENT,
    consistency_table,
    fmt_axis,
    worst_axes,
)


def run_verdicts(
    reports: list[dict[str, Any]], seeds: list[int] | None = None
) -> list[dict[str, Any]]:
    """Per run, body and phase: the worst axes by both RMS kinds and whether each meets the
    requirement (``rms`` about the phase mean, the paper's; ``rms_total`` with the mean);
    with ``consistency`` the range of RMS/σ over the axes and the good-mode seconds outside
    the requirement and 3σ (any axis)."""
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
                c = st.get("consistency")
                if c is not None:
                    ratios = [v for v in c["rms_over_sigma"].values() if math.isfinite(v)]
                    cell["consistency"] = {
                        "rms_over_sigma_min": min(ratios, default=math.nan),
                        "rms_over_sigma_max": max(ratios, default=math.nan),
                        "s_outside_requirement": c["s_outside_requirement"]["any"],
                        "s_outside_3sigma": c["s_outside_3sigma"]["any"],
                    }
                row[f"{body}.{ph}"] = cell
        out.append(row)
    return out


def monte_carlo_summary(
    reports: list[dict[str, Any]], seeds: list[int] | None = None
) -> dict[str, Any]:
    """Mean, standard deviation, min and max over runs of every Ave and RMS entry, the
    runs' ``consistency`` (``consistency_summary``), and each run's verdict against the
    requirement (``per_run``)."""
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
            cons = [
                r[body][ph]["consistency"] for r in reports if "consistency" in r[body].get(ph, {})
            ]
            if cons:
                out[body][ph]["consistency"] = consistency_summary(cons)
    return out


def _spread(vals: list[float]) -> dict[str, float]:
    a = np.array(vals, dtype=float)
    if not np.isfinite(a).any():
        return dict.fromkeys(("mean", "std", "min", "max"), math.nan)
    return {
        "mean": float(np.nanmean(a)),
        "std": float(np.nanstd(a)),
        "min": float(np.nanmin(a)),
        "max": float(np.nanmax(a)),
    }


def consistency_summary(cons: list[dict[str, Any]]) -> dict[str, Any]:
    """Over runs: RMS/σ per axis (mean, std, min, max of the runs' ratios) and the seconds
    outside the requirement and 3σ (``total`` over the runs, ``max`` of one run, ``runs``
    with any)."""
    out: dict[str, Any] = {
        "runs": len(cons),
        "good_s": float(sum(c["good_s"] for c in cons)),
        "rms_over_sigma": {k: _spread([c["rms_over_sigma"][k] for c in cons]) for k in KEYS},
    }
    for name in ("s_outside_requirement", "s_outside_3sigma"):
        out[name] = {}
        for k in (*KEYS, "any"):
            v = np.array([c[name][k] for c in cons], dtype=float)
            fin = v[np.isfinite(v)]
            out[name][k] = {
                "total": float(fin.sum()) if fin.size else math.nan,
                "max": float(fin.max()) if fin.size else math.nan,
                "runs": int((fin > 0).sum()),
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
                    f"{fmt_axis(st[stat][k]['mean'], k)} ± {fmt_axis(st[stat][k]['std'], k)} "
                    f"[{fmt_axis(st[stat][k]['min'], k)}, {fmt_axis(st[stat][k]['max'], k)}]"
                    for k in KEYS
                ]
                lines.append(f"| {stat} | " + " | ".join(cells) + " |")
            lines.append("")
            if "consistency" in st:
                lines += _mc_consistency_markdown(body, st["consistency"])
    lines += _per_run_markdown(summary.get("per_run", []))
    return "\n".join(lines)


def _mc_consistency_markdown(body: str, c: dict[str, Any]) -> list[str]:
    req_mm, req_deg = REQUIREMENT[body]
    n = c["runs"]

    def ratio(v: dict[str, float]) -> str:
        if not math.isfinite(v["mean"]):
            return "–"
        return f"{v['mean']:.2f} ± {v['std']:.2f} [{v['min']:.2f}, {v['max']:.2f}]"

    def secs(d: dict[str, Any]) -> str:
        if not math.isfinite(d["total"]):
            return "–"
        return f"{d['total']:.1f} (max {d['max']:.1f}, {d['runs']}/{n} runs)"

    return [
        f"Published σ against the error in a good mode ({c['good_s']:.1f} s over {n} runs): "
        "RMS/σ mean ± standard deviation over the runs [min, max]; seconds published "
        f"outside the requirement ({req_mm:g} mm, {req_deg:g}°) or 3σ, total over the runs "
        "(most in one run, runs with any).",
        "",
        *consistency_table(c, [ratio(c["rms_over_sigma"][k]) for k in KEYS], secs),
    ]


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
