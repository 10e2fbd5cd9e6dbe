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

The report's markdown and the requirement are in :mod:`simulator.report`, the summary over
Monte Carlo runs in :mod:`simulator.monte_carlo_summary`.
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

# the summary over runs, imported from here by service.commands.evaluate
from simulator.monte_carlo_summary import monte_carlo_markdown as monte_carlo_markdown
from simulator.monte_carlo_summary import monte_carlo_summary as monte_carlo_summary
from simulator.report import BODIES, KEYS, REQUIREMENT, by_axis, markdown

Array = NDArray[np.float64]
Progress = Callable[[float, float], None]

DESIGN_COLUMNS = ("t", "x", "y", "z", "yaw", "pitch", "roll")
SIGMA_COLUMNS = ("sx", "sy", "sz", "syaw", "spitch", "sroll")
BAD_MODES = ("aligning", "invalid")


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
        nan = by_axis((math.nan,) * 6)
        return {"ave": nan, "rms": dict(nan), "rms_total": dict(nan), "n": 0}
    ave = err.mean(axis=0)
    rms = err.std(axis=0)
    tot = np.sqrt(np.mean(err**2, axis=0))
    return {
        "ave": by_axis(tuple(float(v) for v in ave)),
        "rms": by_axis(tuple(float(v) for v in rms)),
        "rms_total": by_axis(tuple(float(v) for v in tot)),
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
