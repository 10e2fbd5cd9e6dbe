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
* **The IMU's biases** (``check_bias``): the accelerometer bias estimate against the spread
  the filter's own model allows it (sqrt(prior - posterior variance)), which a mounting
  error of the IMU breaks (the antennas give the cabin's tilt, gravity the IMU's: they
  differ by the mounting error); the pitch and roll sigmas then carry the disagreement.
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

from fusion.source_integrity import FilterConsistency, SourceIntegrity

Array = NDArray[np.float64]
_U = 2.0**-52  # twice the unit roundoff: a bound on one operation's relative error


class MeanWindow:
    """The last ``size`` values and whether their mean, ``math.fsum(values) / len``, is past
    a threshold: decided on a running sum when its error bound leaves no doubt, else with
    ``math.fsum`` as always (the same answer, without summing the window every time)."""

    __slots__ = ("_err", "_ops", "_sum", "values")

    def __init__(self, size: int) -> None:
        self.values: deque[float] = deque(maxlen=size)
        self._sum = 0.0
        self._err = 0.0  # the sum of |each partial sum|: |exact - _sum| <= _U * _err
        self._ops = 0

    def append(self, x: float) -> None:
        v = self.values
        s = self._sum
        if len(v) == v.maxlen:
            s -= v[0]
            self._err += abs(s)
        v.append(x)
        s += x
        self._err += abs(s)
        self._sum = s
        self._ops += 1
        if self._ops >= 4096:  # start the bound again from the exact sum
            self._sum = self._err = math.fsum(v)
            self._ops = 0

    def clear(self) -> None:
        self.values.clear()
        self._sum = self._err = 0.0
        self._ops = 0

    def full_mean_above(self, threshold: float) -> bool:
        """The window full and ``math.fsum(values) / len(values) > threshold``."""
        v = self.values
        m = len(v)
        if m != v.maxlen or m == 0:
            return False
        if threshold > 0.0:
            thr = threshold * m
            e = _U * self._err
            if self._sum - e > thr * (1.0 + 1e-9):
                return True
            if self._sum + e < thr * (1.0 - 1e-9):
                return False
        return math.fsum(v) / m > threshold


@dataclass
class CabinIntegrity:
    """Consistency of the antennas and of the cabin filter (see the module)."""

    gm_window: int = 200  # epochs (10 s at 20 Hz)
    gm_chi2: float = 27.0
    hold_s: float = 60.0
    bias_sigmas: float = 5.0
    sources: SourceIntegrity = field(default_factory=lambda: SourceIntegrity(window=200))
    _q: dict[str, MeanWindow] = field(default_factory=dict)
    _bias: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    whole_filter: FilterConsistency = field(default_factory=FilterConsistency)
    _tilt: float = 0.0
    _accel_bias: Array = field(default_factory=lambda: np.zeros(3))
    _bias_sigma0: float = 0.0
    _bias_t: float | None = None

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
        s3 = sigma_c.tolist() if sigma_c.shape == (3,) else None
        for n, g in estimates.items():
            w = self._q.get(n)
            if w is None:
                w = self._q[n] = MeanWindow(self.gm_window)
            if s3 is not None and g.shape == (3,):
                # np.sum(np.square(g / sigma_c)) in scalars: numpy sums three in order
                gx, gy, gz = g.tolist()
                a, b, c = gx / s3[0], gy / s3[1], gz / s3[2]
                w.append((a * a + b * b) + c * c)
            else:
                w.append(float(np.sum(np.square(g / sigma_c))))
            if w.full_mean_above(self.gm_chi2):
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
        return self.whole_filter.update(nis_per_dof)

    @property
    def sigma_scale(self) -> float:
        return self.whole_filter.scale

    def problems(self, t: float | None) -> tuple[str, ...]:
        return (*self.sources.problems(t), *self.whole_filter.problems("cabin", "the last epochs"))

    def check_bias(
        self, accel_bias: Array, var_post: Array, sigma0: float, mat_ni: Array, t: float
    ) -> None:
        """Test the accelerometer bias estimate against what the filter's own model allows
        it to be: E[b_hat^2] = sigma0^2 - P on each axis (the prior less what is left), so a
        consistent estimate stays within a few sqrt(sigma0^2 - P). Past ``bias_sigmas`` of
        that, and past 1.5 sigma0 in size, the antennas' tilt and gravity's disagree by more
        than the IMU may: a mounting error (about |b_hat horizontal| / g) or a failing unit.
        The published pitch and roll sigmas then carry three times that disagreement (the
        share of it the states did not take up is not observable) until it has been gone
        for ``hold_s``."""
        s2, least, lim = sigma0 * sigma0, (0.05 * sigma0) ** 2, 1.5 * sigma0
        bad = False
        # per axis in scalars, numpy's elementwise arithmetic: sqrt(max(s2 - P, least)) etc.
        for b, p in zip(accel_bias.tolist(), var_post.tolist(), strict=True):
            d = s2 - p
            # (np.maximum keeps a NaN; max would not)
            spread = math.sqrt(d if d >= least or d != d else least)
            z = abs(b) / spread if spread > 0.0 else (math.inf if b != 0.0 else math.nan)
            if z > self.bias_sigmas and abs(b) > lim:
                bad = True
        if bad:
            b_n = mat_ni @ accel_bias
            self._tilt = math.hypot(float(b_n[0]), float(b_n[1])) / 9.80665
            self._accel_bias = accel_bias.copy()
            self._bias_sigma0 = sigma0
            self._bias_t = t
        elif self._bias_t is not None and t - self._bias_t > self.hold_s:
            self._tilt, self._bias_t = 0.0, None

    @property
    def tilt_floor_rad(self) -> float:
        """The pitch and roll sigma floor while the IMU's bias test has a finding (0: none)."""
        return 3.0 * self._tilt

    def imu_problems(self) -> tuple[str, ...]:
        if self._bias_t is None:
            return ()
        ug = self._accel_bias / 9.80665e-6
        return (
            f"cabin IMU: accelerometer bias estimate ({ug[0]:+.0f}, {ug[1]:+.0f}, "
            f"{ug[2]:+.0f}) ug, past {self.bias_sigmas:.0f} sigma of what the filter allows "
            f"it (data sheet {self._bias_sigma0 / 9.80665e-6:.0f} ug): the antennas' tilt and "
            f"gravity's differ by at least {math.degrees(self._tilt):.3f} deg, its mounting "
            "(rotation_deg) may be off or the unit out of specification; pitch and roll "
            "sigmas widened",
        )

    def detail(self) -> dict[str, str]:
        out = {
            f"nis.{n}": f"{m:.2f}"
            for n in self.sources.names()
            if (m := self.sources.median(n)) is not None
        }
        if self.whole_filter.mean is not None:
            out["nis"] = f"{self.whole_filter.mean:.2f}"
        ex = self.sources.exclusions()
        if ex:
            out["exclusions"] = ",".join(f"{k}:{v}" for k, v in sorted(ex.items()))
        return out
