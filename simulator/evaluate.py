"""Accuracy the way the seed paper reports it: Ave and RMS of X, Y, Z, yaw, pitch, roll.

``evaluate(run_dir)`` compares ``est_cabin.csv`` / ``est_stewart.csv`` (from ``feednav
replay``) with ``truth_cabin.csv`` / ``truth_stewart.csv`` (from ``feednav simulate``): the
truth is interpolated to each estimate's time, the error is estimate minus truth (yaw
wrapped to +-180 deg), and each phase of ``scenario.json`` except the alignment prelude
gets its statistics. Like the paper's Tables 4-6, "rms" is the RMS about the phase mean (the
paper's yaw Ave of -0.175 deg beside an RMS of 0.018 deg can only be that); ``rms_total``
includes the mean and is what the requirement is checked against.

The estimate files also carry each estimate's published 1-sigma (``sx,sy,sz`` in m,
``syaw,spitch,sroll`` in degrees) and ``mode``; each phase then gets ``consistency``, over the
estimates in a good mode (not ``aligning`` or ``invalid``): per axis RMS/σ (the error's total
RMS over the RMS of the published σ: 1 when σ tells the truth), and the seconds published in
a good mode while outside the requirement (|error| above 15 mm / 3 mm per axis, 0.1° per
angle, DESIGN §1) or outside 3σ, per axis and for any axis. An estimate holds until the next
one (at most twice the median spacing: a gap is not published time). Files with only the
seven DESIGN columns still evaluate: without ``mode`` every estimate counts as good, without
the σ columns RMS/σ and the 3σ seconds are NaN.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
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

DESIGN_COLUMNS = ("t", "x", "y", "z", "yaw", "pitch", "roll")
SIGMA_COLUMNS = ("sx", "sy", "sz", "syaw", "spitch", "sroll")
BAD_MODES = ("aligning", "invalid")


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


@dataclass
class Trajectory:
    """A trajectory CSV's rows with finite DESIGN columns, in time order: ``t``, ``pose``
    (N, 6: x, y, z [m], yaw, pitch, roll [deg]); ``sigma`` (N, 6: m and deg) and ``mode``
    (N,) where the file has those columns, else None."""

    t: Array
    pose: Array
    sigma: Array | None = None
    mode: NDArray[np.str_] | None = None


def load_estimates(path: str | Path) -> Trajectory:
    """A DESIGN §7 trajectory CSV, with ``feednav replay``'s σ and mode columns if present
    (other columns, and their order after the header's names, do not matter)."""
    path = Path(path)
    with path.open() as f:
        header = [h.strip() for h in f.readline().split(",")]
    cols = [header.index(c) for c in DESIGN_COLUMNS]
    has_sigma = all(c in header for c in SIGMA_COLUMNS)
    if has_sigma:
        cols += [header.index(c) for c in SIGMA_COLUMNS]
    data = np.loadtxt(path, delimiter=",", skiprows=1, usecols=cols, ndmin=2)
    mode = None
    if "mode" in header:
        mode = np.loadtxt(
            path, delimiter=",", skiprows=1, usecols=header.index("mode"), dtype=str, ndmin=1
        )
    ok = np.all(np.isfinite(data[:, :7]), axis=1)
    order = np.flatnonzero(ok)[np.argsort(data[ok, 0], kind="stable")]
    return Trajectory(
        t=data[order, 0],
        pose=data[order, 1:7],
        sigma=data[order, 7:13] if has_sigma else None,
        mode=mode[order] if mode is not None else None,
    )


def load_trajectory(path: str | Path) -> tuple[Array, Array]:
    """(t, (N, 6) x, y, z [m], yaw, pitch, roll [deg]) of a DESIGN §7 trajectory CSV."""
    tr = load_estimates(path)
    return tr.t, tr.pose


def wrap_deg(a: Array) -> Array:
    return np.asarray((a + 180.0) % 360.0 - 180.0, dtype=float)


def errors(est_t: Array, est: Array, truth_t: Array, truth: Array) -> tuple[Array, Array]:
    """Times inside the truth's span and the (N, 6) errors in mm and deg."""
    inside = _inside(est_t, truth_t)
    t = est_t[inside]
    tv = truth.copy()
    tv[:, 3] = np.unwrap(np.radians(tv[:, 3])) * 180.0 / math.pi
    ref = np.column_stack([np.interp(t, truth_t, tv[:, j]) for j in range(6)])
    err = est[inside] - ref
    err[:, :3] *= 1e3
    err[:, 3:] = wrap_deg(err[:, 3:])
    return t, err


def _inside(est_t: Array, truth_t: Array) -> NDArray[np.bool_]:
    return np.asarray((est_t >= truth_t[0]) & (est_t <= truth_t[-1]))


def hold_times(t: Array) -> Array:
    """How long each estimate stands as the latest: until the next one, at most twice the
    median spacing (a gap is not published time); the last one gets the median."""
    if t.size == 0:
        return np.zeros(0)
    dt = np.diff(t)
    med = float(np.median(dt)) if dt.size else 0.0
    return np.append(np.minimum(dt, 2.0 * med), med)


def consistency_stats(
    err: Array,
    sigma: Array | None,
    mode: NDArray[np.str_] | None,
    hold: Array,
    requirement: tuple[float, float],
) -> dict[str, Any]:
    """Over the estimates in a good mode (all of them when ``mode`` is None): RMS/σ per axis
    and the seconds outside the requirement and outside 3σ, per axis and ``any`` axis.
    ``err`` in mm and deg (yaw already wrapped), ``sigma`` in m and deg, ``hold`` in s."""
    good = np.ones(err.shape[0], dtype=bool) if mode is None else ~np.isin(mode, BAD_MODES)
    e = err[good]
    h = hold[good]
    req = np.array([requirement[0]] * 3 + [requirement[1]] * 3)
    out_req = np.abs(e) > req
    ratio: dict[str, float] = dict.fromkeys(KEYS, math.nan)
    s_3sig: dict[str, float] = dict.fromkeys((*KEYS, "any"), math.nan)
    if sigma is not None:
        sg = sigma[good] * np.array([1e3, 1e3, 1e3, 1.0, 1.0, 1.0])
        for j, k in enumerate(KEYS):
            fin = np.isfinite(sg[:, j])
            if fin.any():
                rs = math.sqrt(float(np.mean(sg[fin, j] ** 2)))
                re = math.sqrt(float(np.mean(e[fin, j] ** 2)))
                ratio[k] = re / rs if rs > 0 else math.inf
        with np.errstate(invalid="ignore"):
            out_3 = np.abs(e) > 3.0 * sg  # a NaN σ is never outside
        s_3sig = _seconds(out_3, h)
    return {
        "n_good": int(good.sum()),
        "good_s": float(h.sum()),
        "modes_known": mode is not None,
        "rms_over_sigma": ratio,
        "s_outside_requirement": _seconds(out_req, h),
        "s_outside_3sigma": s_3sig,
    }


def _seconds(outside: NDArray[np.bool_], hold: Array) -> dict[str, float]:
    d = {k: float(hold[outside[:, j]].sum()) for j, k in enumerate(KEYS)}
    d["any"] = float(hold[outside.any(axis=1)].sum())
    return d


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
        est = load_estimates(est_path)
        et, ev = est.t, est.pose
        t, err = errors(et, ev, tt, tv)
        inside = _inside(et, tt)
        sigma = est.sigma[inside] if est.sigma is not None else None
        mode = est.mode[inside] if est.mode is not None else None
        hold = hold_times(t)
        report[body] = {}
        for ph in phases:
            m = (t >= ph["start"]) & (t < ph["end"])
            st = phase_stats(err[m])
            st["consistency"] = consistency_stats(
                err[m],
                sigma[m] if sigma is not None else None,
                mode[m] if mode is not None else None,
                np.minimum(hold[m], ph["end"] - t[m]),
                REQUIREMENT[body],
            )
            report[body][ph["name"]] = st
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


# the head and the mode of a pose as service.messages.pose_bytes lays it out
_POSE_LINE = re.compile(rb'\{"body":"([^"\\]*)","seq":-?\d+,"t":([^,]+),.*"mode":"([^"\\]*)"')


def mode_shares(
    published: Path, phases: list[dict[str, Any]]
) -> dict[str, dict[str, dict[str, float]]]:
    """Share of the published poses in each mode, per body and phase (replay's
    published.jsonl; empty when there is none)."""
    counts: dict[str, dict[str, dict[str, int]]] = {}
    if not published.exists():
        return {}
    match = _POSE_LINE.match
    with published.open("rb") as f:
        for line in f:
            try:
                m = match(line)
                if m is not None:  # replay's own layout (pose_bytes): 10x faster than json
                    body, mode = m.group(1).decode(), m.group(3).decode()
                    t = float(m.group(2))
                else:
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


def _ratio(v: float) -> str:
    return f"{v:.2f}" if math.isfinite(v) else "–"


def _secs(v: float) -> str:
    return f"{v:.1f}" if math.isfinite(v) else "–"


def _consistency_table(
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
        *_consistency_table(c, [_ratio(c["rms_over_sigma"][k]) for k in KEYS], _secs),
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
                lines.append(f"| {name} | " + " | ".join(_fmt(vals[k], k) for k in KEYS) + " |")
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


# ------------------------------------------------------------------------------ Monte Carlo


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
                    f"{_fmt(st[stat][k]['mean'], k)} ± {_fmt(st[stat][k]['std'], k)} "
                    f"[{_fmt(st[stat][k]['min'], k)}, {_fmt(st[stat][k]['max'], k)}]"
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
        *_consistency_table(c, [ratio(c["rms_over_sigma"][k]) for k in KEYS], secs),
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
