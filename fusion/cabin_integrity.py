"""The cabin's integrity monitor: each GNSS antenna, and the filter as a whole.

Three tests, each on a window of epochs:

* **An antenna's innovations** (``fusion.source_integrity``): the median of its NIS per
  degree of freedom, accepted by the gate or not, against the other antennas'.
* **An antenna's error estimate.** With the Gauss-Markov model every antenna has three error
  states; a filter whose model holds has E[g_hat^2] = sigma_c^2 - P_gg <= sigma_c^2 on each
  axis, so the window mean of q = sum over E, N, U of (g_hat / sigma_c)^2 is at most 3. A
  bias the model does not allow (a lever arm, a phase-centre offset, multipath held for
  minutes) is absorbed by those states where the gate cannot see it, and q grows as its
  square: a mean past ``gm_chi2`` (27, the chi-square(3) point at 1e-5, about three sigma
  per axis) names the antenna with the bias it holds. The antenna is excluded, its states go
  back to their prior, and after the hold the gate, no longer fooled, judges its fixes.
* **The IMU's biases**: an estimate past ``bias_sigmas`` (4) of its data sheet (turn-on
  and instability together), which a mounting error of the IMU shows as (the antennas give
  the cabin's tilt, gravity the IMU's: they differ by the mounting error, about bias / g).
* **The filter as a whole**: the mean NIS per degree of freedom of the accepted antennas
  over ``CabinNavigatorConfig.nees_window`` epochs. Past ``inflate_nis`` the published
  sigmas are multiplied by the square root of that mean (a filter the innovations contradict
  does not keep its sigmas) and a problem says so; past ``divergence_nis`` the navigator
  resets (``fusion.cabin_modes``).

Pure: the navigator calls ``add`` after each update; nothing here reads a clock.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fusion.source_integrity import SourceIntegrity

Array = NDArray[np.float64]


@dataclass
class CabinIntegrity:
    """Consistency of the antennas and of the cabin filter (see the module)."""

    gm_window: int = 200  # epochs (10 s at 20 Hz)
    gm_chi2: float = 27.0
    inflate_nis: float = 1.5
    hold_s: float = 60.0
    bias_sigmas: float = 4.0
    sources: SourceIntegrity = field(default_factory=lambda: SourceIntegrity(window=200))
    _q: dict[str, deque[float]] = field(default_factory=dict)
    _bias: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    _scale: float = 1.0
    _nis_mean: float | None = None

    def __post_init__(self) -> None:
        self.sources.hold_s = self.hold_s

    def add_nis(self, nis: Mapping[str, float], names: Iterable[str], t: float) -> None:
        """The NIS (3 degrees of freedom) of the antennas ``names`` of one update."""
        for n in names:
            v = nis.get(n)
            if v is not None:
                self.sources.add(n, v / 3.0, t)

    def add_errors(
        self, estimates: Mapping[str, Array], sigma_c: Array, t: float
    ) -> tuple[str, ...]:
        """The antennas' error estimates (E, N, U, m) after one update; returns the antennas
        this finds biased now (excluded from ``t``; the caller resets their states)."""
        out: list[str] = []
        for n, g in estimates.items():
            w = self._q.get(n)
            if w is None:
                w = self._q[n] = deque(maxlen=self.gm_window)
            w.append(float(np.sum(np.square(g / sigma_c))))
            if len(w) == w.maxlen and math.fsum(w) / len(w) > self.gm_chi2:
                e, nn, u = (float(x) * 1e3 for x in g)
                self._bias[n] = (e, nn, u)
                self.sources.exclude(
                    n,
                    t,
                    f"its error estimate holds ({e:+.0f}, {nn:+.0f}, {u:+.0f}) mm E, N, U, past "
                    "three sigma of the correlated error it may have (a wrong lever arm, a "
                    "phase-centre offset or multipath)",
                )
                w.clear()
                out.append(n)
        return tuple(out)

    def excluded(self, name: str, t: float) -> bool:
        return self.sources.excluded(name, t)

    def whole(self, nis_per_dof: deque[float]) -> float:
        """The sigma scale for the window of the accepted antennas' NIS per dof (1: none)."""
        if nis_per_dof.maxlen is None or len(nis_per_dof) < nis_per_dof.maxlen:
            self._scale, self._nis_mean = 1.0, None
            return 1.0
        m = math.fsum(nis_per_dof) / len(nis_per_dof)
        self._nis_mean = m
        self._scale = math.sqrt(m) if m > self.inflate_nis else 1.0
        return self._scale

    @property
    def sigma_scale(self) -> float:
        return self._scale

    def problems(self, t: float | None) -> tuple[str, ...]:
        out = list(self.sources.problems(t))
        if self._scale > 1.0 and self._nis_mean is not None:
            out.append(
                f"cabin: innovations {self._nis_mean:.1f} times their expected variance over "
                f"the last epochs; the published sigmas are {self._scale:.2f} times the "
                "filter's"
            )
        return tuple(out)

    def imu_problems(
        self, accel_bias: Array, sigma_accel: float, gyro_bias: Array, sigma_gyro: float
    ) -> tuple[str, ...]:
        """The IMU's bias estimates against ``bias_sigmas`` times their specification: an
        accelerometer bias far past its data sheet is what a mounting error (the antennas'
        attitude against gravity: about bias / g rad) or a failing unit looks like."""
        k = self.bias_sigmas
        out: list[str] = []
        if np.any(np.abs(accel_bias) > k * sigma_accel):
            ug = accel_bias / 9.80665e-6
            tilt = math.degrees(float(np.hypot(accel_bias[0], accel_bias[1])) / 9.80665)
            out.append(
                f"cabin IMU: accelerometer bias estimate ({ug[0]:+.0f}, {ug[1]:+.0f}, "
                f"{ug[2]:+.0f}) ug, past {k:.0f} sigma of its specification "
                f"({sigma_accel / 9.80665e-6:.0f} ug): its mounting (rotation_deg) may be "
                f"about {tilt:.3f} deg off, or the unit out of specification"
            )
        if np.any(np.abs(gyro_bias) > k * sigma_gyro):
            dh = np.degrees(gyro_bias) * 3600.0
            out.append(
                f"cabin IMU: gyro bias estimate ({dh[0]:+.4f}, {dh[1]:+.4f}, {dh[2]:+.4f}) "
                f"deg/h, past {k:.0f} sigma of its specification"
            )
        return tuple(out)

    def detail(self) -> dict[str, str]:
        out = {
            f"nis.{n}": f"{m:.2f}"
            for n in self.sources.names()
            if (m := self.sources.median(n)) is not None
        }
        if self._nis_mean is not None:
            out["nis"] = f"{self._nis_mean:.2f}"
        ex = self.sources.exclusions()
        if ex:
            out["exclusions"] = ",".join(f"{k}:{v}" for k, v in sorted(ex.items()))
        return out
