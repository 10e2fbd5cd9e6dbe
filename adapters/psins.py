"""Read the PSINS text SIMU format (PSINS toolbox by Gongmin Yan; data/psins-lasergyro).

``%`` lines are comments; then three header rows (initial attitude/velocity; latitude,
longitude, height, t0, sampling interval in ms, g; gyro and accelerometer scales in arcsec
and ug*s per count), then one row per sample of six integer counts: gyro x, y, z angle
increments and accelerometer x, y, z velocity increments. Axes x right, y forward, z up.
Rows that do not parse as six numbers are counted and skipped, never raised on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from fusion.types import ImuSample

Array = NDArray[np.float64]
ARCSEC = math.pi / 180.0 / 3600.0
UG = 1e-6


@dataclass
class PsinsRecording:
    """Increments in SI (rad, m/s) with sample end times ``t`` (s, from the header's t0)."""

    att0_deg: tuple[float, float, float]  # pitch, roll, yaw as the file states ("maybe inaccurate")
    vel0: tuple[float, float, float]
    lat_deg: float
    lon_deg: float
    h_m: float
    t0: float
    dt: float
    g: float
    t: Array
    dtheta: Array
    dvel: Array
    dropped: dict[str, int] = field(default_factory=dict)

    def samples(self, sensor: str = "psins") -> list[ImuSample]:
        return [
            ImuSample(
                t=float(self.t[k]),
                dt=self.dt,
                dtheta=(float(a[0]), float(a[1]), float(a[2])),
                dvel=(float(v[0]), float(v[1]), float(v[2])),
                seq=k % 128,
                sensor=sensor,
            )
            for k, (a, v) in enumerate(zip(self.dtheta, self.dvel, strict=True))
        ]


def is_psins_text(path: str | Path) -> bool:
    """True if the file starts like a PSINS SIMU text log."""
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            head = fh.read(200)
    except OSError:
        return False
    return head.lstrip().startswith("%")


def read_psins(path: str | Path) -> PsinsRecording:
    """Parse a PSINS text SIMU log (see the module docstring)."""
    header: list[list[float]] = []
    rows: list[list[float]] = []
    dropped: dict[str, int] = {}
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            s = line.strip()
            if not s or s.startswith("%"):
                continue
            parts = s.split()
            try:
                vals = [float(p) for p in parts]
            except ValueError:
                dropped["not_numeric"] = dropped.get("not_numeric", 0) + 1
                continue
            if len(header) < 3:
                if len(vals) != 6:
                    dropped["bad_header"] = dropped.get("bad_header", 0) + 1
                    continue
                header.append(vals)
                continue
            if len(vals) != 6 or not all(math.isfinite(v) for v in vals):
                dropped["bad_row"] = dropped.get("bad_row", 0) + 1
                continue
            rows.append(vals)
    if len(header) < 3:
        raise ValueError(f"{path}: not a PSINS SIMU log (three header rows expected)")
    h1, h2, h3 = header
    dt = h2[4] * 1e-3
    counts = np.array(rows, dtype=float).reshape(-1, 6)
    n = len(counts)
    return PsinsRecording(
        att0_deg=(h1[0], h1[1], h1[2]),
        vel0=(h1[3], h1[4], h1[5]),
        lat_deg=h2[0],
        lon_deg=h2[1],
        h_m=h2[2],
        t0=h2[3],
        dt=dt,
        g=h2[5],
        t=np.asarray(h2[3] + dt * np.arange(1, n + 1), dtype=np.float64),
        dtheta=counts[:, :3] * (np.array(h3[:3]) * ARCSEC),
        dvel=counts[:, 3:] * (np.array(h3[3:]) * UG * h2[5]),
        dropped=dropped,
    )
