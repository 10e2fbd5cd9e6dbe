"""PNG figures like the seed paper's 4-12 (matplotlib, Agg backend, no display needed).

4/5: cabin position and attitude during tracking (estimate and truth); 6/7: the cabin's
position and attitude errors; 8: the source's azimuth and zenith angle; 9-12: the same for
the Stewart platform. Error plots cover the whole run with the phases shaded.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

POS = ("X", "Y", "Z")
ATT = ("yaw", "pitch", "roll")
PHASE_COLOURS = {"align": "#eeeeee", "changing": "#fff2cc", "tracking": "#e2f0d9"}


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _shade(ax: Any, meta: dict[str, Any], t0: float) -> None:
    for p in meta["phases"]:
        ax.axvspan(
            p["start"] - t0,
            p["end"] - t0,
            color=PHASE_COLOURS.get(p["name"], "#f4f4f4"),
            zorder=0,
            lw=0,
        )


def _tracking(meta: dict[str, Any]) -> tuple[float, float]:
    for p in meta["phases"]:
        if p["name"] == "tracking":
            return float(p["start"]), float(p["end"])
    return float(meta["t_begin"]), float(meta["t_end"])


class _Quantity(NamedTuple):
    """What a figure shows: its columns of the series, their names and units."""

    what: str  # position | attitude
    cols: slice
    names: tuple[str, ...]
    unit: str
    error_unit: str
    frame: str  # said in the title of the pose figure


QUANTITIES = (
    _Quantity("position", slice(0, 3), POS, "m", "mm", " (F)"),
    _Quantity("attitude", slice(3, 6), ATT, "deg", "deg", ""),
)


def _finish(plt: Any, fig: Any, axes: Any, title: str, xlabel: str, path: Path) -> None:
    axes[0].set_title(title)
    axes[-1].set_xlabel(xlabel)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _pose_figure(
    path: Path, title: str, series: dict[str, Any], q: _Quantity, meta: dict[str, Any]
) -> None:
    plt = _plt()
    a, b = _tracking(meta)
    tt, tv = series["truth"]
    et, ev = series["est"]
    mt, me = (tt >= a) & (tt < b), (et >= a) & (et < b)
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for j, ax in enumerate(axes):
        c = q.cols.start + j
        ax.plot(tt[mt] - a, tv[mt, c], "r-", lw=1.2, label="truth")
        ax.plot(et[me] - a, ev[me, c], "b-", lw=0.6, label="estimate")
        ax.set_ylabel(f"{q.names[j]} ({q.unit})")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    _finish(plt, fig, axes, title, "time since tracking start (s)", path)


def _error_figure(
    path: Path, title: str, series: dict[str, Any], q: _Quantity, meta: dict[str, Any]
) -> None:
    plt = _plt()
    t, err = series["err"]
    t0 = float(meta["t_start"])
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for j, ax in enumerate(axes):
        _shade(ax, meta, t0)
        ax.plot(t - t0, err[:, q.cols.start + j], "b-", lw=0.6)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(f"{q.names[j]} error ({q.error_unit})")
        ax.grid(alpha=0.3)
    title += " (shaded: align / changing / tracking)"
    _finish(plt, fig, axes, title, "time since observation start (s)", path)


def _source_figure(path: Path, run: Path, meta: dict[str, Any]) -> None:
    plt = _plt()
    data = np.loadtxt(run / "source.csv", delimiter=",", skiprows=1, ndmin=2)
    t0 = float(meta["t_start"])
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for ax, col, name in ((axes[0], 1, "azimuth (deg)"), (axes[1], 2, "zenith angle (deg)")):
        _shade(ax, meta, t0)
        ax.plot(data[:, 0] - t0, data[:, col], "r-")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    title = f"Source {meta['scenario']['source']['name']} seen from the sphere centre"
    _finish(plt, fig, axes, title, "time since observation start (s)", path)


def draw_all(run: Path, meta: dict[str, Any], series: dict[str, Any]) -> list[str]:
    """Draw figures 4-12 into ``run``; return their paths."""
    out: list[str] = []
    specs = (
        ("cabin", 4, "Feed cabin"),
        ("stewart", 9, "Stewart platform"),
    )
    for body, first, label in specs:
        s = series[body]
        for k, q in enumerate(QUANTITIES):
            p = run / f"fig{first + k:02d}_{body}_{q.what}.png"
            _pose_figure(p, f"{label}: {q.what} during tracking{q.frame}", s, q, meta)
            out.append(str(p))
            p = run / f"fig{first + 2 + k:02d}_{body}_{q.what}_error.png"
            _error_figure(p, f"{label}: {q.what} error", s, q, meta)
            out.append(str(p))
        if body == "cabin":
            p = run / "fig08_source.png"
            _source_figure(p, run, meta)
            out.append(str(p))
    return sorted(out)
