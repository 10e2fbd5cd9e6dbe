"""Smooth random processes as sums of sinusoids: analytic at any time, to any derivative.

The truth must be smooth (C-infinity here) so that the IMU sees physical accelerations and the
increments can be computed from exact derivatives. A sum of K sinusoids with random phases
has variance sum(a_k^2)/2; its spectrum is set by where the frequencies are drawn.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

_CHUNK = 40000


@dataclass(frozen=True)
class SinusoidSum:
    """x_j(t) = sum_k amp[k, j] sin(omega[k] t' + phase[k, j]), t' = t - t_ref.

    ``shape`` optionally maps the D columns onto more outputs (a mode: one modal coordinate
    times a mode shape).
    """

    omega: Array  # (K,) rad/s
    amp: Array  # (K, D)
    phase: Array  # (K, D)
    t_ref: float = 0.0

    def _trig(self, t: Array) -> tuple[Array, Array]:
        arg = (np.asarray(t, dtype=float).ravel() - self.t_ref)[:, None] * self.omega[None, :]
        return np.sin(arg), np.cos(arg)

    def eval(self, t: Array, deriv: int = 0) -> Array:
        """(N, D) values (deriv 0), or their first or second time derivatives."""
        return self.eval3(t, deriv)[deriv]

    def eval3(self, t: Array, up_to: int = 2) -> list[Array]:
        """[value, first, second derivative] (each (N, D)), up to ``up_to``.

        sin(w t + phi) = sin(w t) cos(phi) + cos(w t) sin(phi): one sin and one cos per
        sample and frequency, the rest is matrix products.
        """
        t = np.asarray(t, dtype=float).ravel()
        ac = self.amp * np.cos(self.phase)
        as_ = self.amp * np.sin(self.phase)
        w = self.omega[:, None]
        outs = [np.empty((t.size, self.amp.shape[1])) for _ in range(up_to + 1)]
        for i in range(0, t.size, _CHUNK):
            sn, cs = self._trig(t[i : i + _CHUNK])
            outs[0][i : i + _CHUNK] = sn @ ac + cs @ as_
            if up_to >= 1:
                outs[1][i : i + _CHUNK] = cs @ (w * ac) - sn @ (w * as_)
            if up_to >= 2:
                outs[2][i : i + _CHUNK] = -(sn @ (w * w * ac) + cs @ (w * w * as_))
        return outs


def band_process(
    rng: np.random.Generator,
    sigma: Array,
    f_min_hz: float,
    f_max_hz: float,
    n_terms: int,
    t_ref: float,
) -> SinusoidSum:
    """Independent columns with 1-sigma ``sigma``, frequencies log-uniform in a band."""
    sigma = np.atleast_1d(np.asarray(sigma, dtype=float))
    # one set of frequencies for every column (cheap to evaluate), phases independent
    f = np.exp(rng.uniform(math.log(f_min_hz), math.log(f_max_hz), n_terms))
    amp = np.tile(sigma * math.sqrt(2.0 / n_terms), (n_terms, 1))
    phase = rng.uniform(0.0, 2.0 * math.pi, (n_terms, sigma.size))
    return SinusoidSum(2.0 * math.pi * f, amp, phase, t_ref)


def mode_process(
    rng: np.random.Generator,
    shape_sigma: Array,
    freq_hz: float,
    damping: float,
    n_terms: int,
    t_ref: float,
) -> SinusoidSum:
    """A lightly damped mode rung by broadband wind: one narrow-band modal coordinate.

    Frequencies are drawn from the resonance's Cauchy-like power spectrum (half-power width
    2 damping freq), so the envelope wanders on a time of order 1/(2 damping freq); the
    columns (the mode shape, 1-sigma each) move in phase.
    """
    shape_sigma = np.asarray(shape_sigma, dtype=float)
    u = rng.uniform(0.05, 0.95, n_terms)
    f = freq_hz * (1.0 + damping * np.tan(math.pi * (u - 0.5)))
    f = np.clip(f, 0.5 * freq_hz, 1.5 * freq_hz)
    amp = np.outer(np.full(n_terms, math.sqrt(2.0 / n_terms)), shape_sigma)
    ph = rng.uniform(0.0, 2.0 * math.pi, n_terms)
    phase = np.repeat(ph[:, None], shape_sigma.size, axis=1)
    return SinusoidSum(2.0 * math.pi * f, amp, phase, t_ref)
