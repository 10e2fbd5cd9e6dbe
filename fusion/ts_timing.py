"""Online calibration of when a total station's angles and distances were measured.

The driver dates each part of a reply as well as the wire allows (``adapters.geocom_timing``:
angles at the call, the distance by the instrument's DistTime or by the reply that first
carried it, less the configured ``instrument_delay_s``). What is left is one slowly varying
time error per station and part: a delay configured wrong (10 ms set where 300 ms is true),
the instrument clock envelope's small bias, an instrument that reports older angles than
GeoCOM documents. A measurement dated ``t_nom`` was taken at ``t_nom - x``; the filter
predicts it at ``t_nom - x_hat`` and its innovation r = measured - predicted is

    r = rate (x_hat - x) + noise,     rate = d(predicted)/dt along the prism's velocity,

so a fit of x over the station's recent innovations (weighted by the innovation's own
variance) finds it whenever the prism moves: a source change at 0.4 m/s settles a 0.3 s error
within seconds, tracking at 10 mm/s within tens of seconds. Its variance enters the
measurement noise along the same rate, so an uncalibrated station weighs what its timing
allows and no more.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from numpy.typing import NDArray

from fusion.jit import kernel

Array = NDArray[np.float64]


class TimeCalibrator:
    """x (s): how much older than dated a station's measurements are (see the module).

    The estimate is a robust weighted least-squares fit over the last ``window`` innovations
    of r = b - rate (x - x_used), with x_used the offset the prediction was made with, so
    that a measurement predicted at another time (clamped into the filter's history) still
    counts. A constant offset ``b`` of the innovations (a station coordinate or prism
    constant a few millimetres off, an atmosphere error) is fitted beside x as a nuisance, so
    that it is not taken for a time error; it is not applied to anything (the integrity
    monitor judges such a station by its NIS). Huber weights (``clip`` sigma) keep a blunder
    from dragging the fit; the priors (x ~ 0 +- ``sigma0``, b ~ 0 +- ``bias_sigma``) hold it
    while the prism stands still. ``P`` is the variance of x.

    With ``memory_s`` > 0 what leaves the window is not forgotten: each departing innovation's
    information (at its last weight) is kept, fading with that time constant, so that what a
    slew told the fit still holds through the slow tracking that follows (a sliding window
    alone lets the estimate wander by several of its sigma there, since at a steady rate x
    and b trade against each other). With ``drift_sigma`` > 0 x is a line in time, x0 + d t,
    with d ~ 0 +- ``drift_sigma`` (s/s): an instrument clock that drifts against the host's
    by tens of ppm moves the distances' dating by tens of milliseconds over a night, which a
    fit that remembers must follow. ``x`` and ``P`` are then the line and its variance at
    the last update. Both need each update's time ``t``; a calibrator first updated without
    one keeps to the window (measurements that no instrument clock dates: their dating
    error is the spread of each one's latency, which a memory would average into a
    confidence it does not have).
    """

    def __init__(
        self,
        sigma0: float,
        bias_sigma: float = 0.02,
        window: int = 240,
        clip: float = 2.5,
        lo: float = -1.0,
        hi: float = 1.0,
        refit_every: int = 3,
        memory_s: float = 0.0,
        drift_sigma: float = 0.0,
    ) -> None:
        self.sigma0 = sigma0
        self.memory_s = memory_s
        self.drift_sigma = drift_sigma
        self.d = 0.0  # the drift of x, s/s (drift_sigma > 0)
        # its measurements are dated by an instrument clock (the caller says when not: then
        # it passes no times, and memory and drift do not apply)
        self.clock_dated = True
        self.bias_sigma = bias_sigma
        self.clip = clip
        self.lo, self.hi = lo, hi
        self.refit_every = refit_every
        self.x = 0.0
        self.b = 0.0
        self.P = sigma0 * sigma0
        self.updates = 0
        self.skipped = 0
        self._r: deque[float] = deque(maxlen=window)
        self._rate: deque[float] = deque(maxlen=window)
        self._var: deque[float] = deque(maxlen=window)
        self._long = memory_s > 0.0 or drift_sigma > 0.0
        if self._long:
            n = 3 if drift_sigma > 0.0 else 2
            self._t: deque[float] = deque(maxlen=window)
            self._w_last: deque[float] = deque(maxlen=window)  # each one's last weight
            self._a_past = np.zeros((n, n))  # faded information of what left the window
            self._g_past = np.zeros(n)
            self._t_past: float | None = None
            self._t_ref: float | None = None
            self._t_now = 0.0

    @property
    def sigma(self) -> float:
        return math.sqrt(self.P)

    def update(
        self,
        r: float,
        rate: float,
        var: float,
        x_used: float | None = None,
        t: float | None = None,
    ) -> None:
        """One innovation ``r`` (measured - predicted) of a quantity changing at ``rate``
        (per s), whose variance without this calibrator's own share is ``var``; predicted
        at ``t_nom - x_used`` (None: ``x``, the estimate); ``t`` the time of the
        measurement (for ``memory_s`` and ``drift_sigma``: see the class)."""
        if not (math.isfinite(r) and math.isfinite(rate) and var > 0.0):
            self.skipped += 1
            return
        xu = self.x if x_used is None else x_used
        if self._long and self.updates == 0 and t is None:
            self._long = False  # undated by an instrument clock: the window alone, from the start
        if self._long:
            self._update_long(r - rate * xu, rate, var, self._t_now if t is None else t)
            return
        self._r.append(r - rate * xu)  # = b - rate x + noise
        self._rate.append(rate)
        self._var.append(var)
        self.updates += 1
        if self.updates % self.refit_every == 0 or self.updates < 20:
            self._fit()

    def _fit(self) -> None:
        ok, x, b, cov_xx = fit_window(
            np.fromiter(self._r, float),
            np.fromiter(self._rate, float),
            np.fromiter(self._var, float),
            self.sigma0,
            self.bias_sigma,
            self.clip,
        )
        if not ok:
            return
        self.x = min(self.hi, max(self.lo, x))
        self.b = b
        self.P = max(cov_xx, 1e-12)

    # -- with memory and drift ----------------------------------------------------------------

    def _row(self, rate: float, t: float) -> list[float]:
        """The row of (x0, b) or (x0, d, b) of one innovation; d per 1000 s of t - t_ref."""
        assert self._t_ref is not None
        if self.drift_sigma > 0.0:
            return [-rate, -rate * (t - self._t_ref) * 1e-3, 1.0]
        return [-rate, 1.0]

    def _update_long(self, y: float, rate: float, var: float, t: float) -> None:
        if self._t_ref is None:
            self._t_ref = self._t_past = t
        assert self._t_past is not None
        if self.memory_s > 0.0 and len(self._r) == self._r.maxlen:
            # the oldest leaves the window: its information stays, fading
            fade = math.exp(-max(0.0, t - self._t_past) / self.memory_s)
            self._t_past = t
            h = np.array(self._row(self._rate[0], self._t[0]))
            w = self._w_last[0] / self._var[0]
            self._a_past = self._a_past * fade + w * np.outer(h, h)
            self._g_past = self._g_past * fade + (w * self._r[0]) * h
        self._r.append(y)
        self._rate.append(rate)
        self._var.append(var)
        self._t.append(t)
        self._w_last.append(1.0)
        self._t_now = t
        self.updates += 1
        if self.updates % self.refit_every == 0 or self.updates < 20:
            self._fit_long()

    def _fit_long(self) -> None:
        assert self._t_ref is not None
        n = len(self._g_past)
        prior = [1.0 / self.sigma0**2, 1.0 / self.bias_sigma**2]
        if n == 3:
            prior.insert(1, 1.0 / (self.drift_sigma * 1e3) ** 2)
        ok, theta, cov, k = fit_memory(
            np.fromiter(self._r, float),
            np.fromiter(self._rate, float),
            (np.fromiter(self._t, float) - self._t_ref) * 1e-3,
            np.fromiter(self._var, float),
            self._a_past,
            self._g_past,
            np.array(prior),
            self.clip,
        )
        if not ok:
            return
        self._w_last = deque(k.tolist(), maxlen=self._w_last.maxlen)
        tn = (self._t_now - self._t_ref) * 1e-3
        j = np.zeros(n)
        j[0] = 1.0
        if n == 3:
            j[1] = tn
            self.d = float(theta[1]) * 1e-3
        x = float(j @ theta)
        self.x = min(self.hi, max(self.lo, x))
        self.b = float(theta[-1])
        self.P = max(float(j @ cov @ j), 1e-12)


@kernel
def fit_window(
    y: Array, rate: Array, var: Array, sigma0: float, bias_sigma: float, clip: float
) -> tuple[bool, float, float, float]:
    """(ok, x, b, var of x): the window's robust fit of y = b - rate x + noise (variances
    ``var``), x ~ 0 +- ``sigma0``, b ~ 0 +- ``bias_sigma``, four rounds of Huber weights
    clipped at ``clip`` sigma; ok False when the normal equations are singular."""
    n = len(y)
    h = -rate
    w0 = 1.0 / var
    w = w0.copy()
    p_x, p_b = 1.0 / sigma0**2, 1.0 / bias_sigma**2
    x = b = 0.0
    cov_xx = sigma0**2
    for _ in range(4):
        a11, a12, a22, g1, g2 = p_x, 0.0, p_b, 0.0, 0.0
        for i in range(n):
            wi, hi = w[i], h[i]
            a11 += wi * hi * hi
            a12 += wi * hi
            a22 += wi
            g1 += wi * hi * y[i]
            g2 += wi * y[i]
        det = a11 * a22 - a12 * a12
        if det <= 0.0:
            return False, x, b, cov_xx
        x = (a22 * g1 - a12 * g2) / det
        b = (a11 * g2 - a12 * g1) / det
        cov_xx = a22 / det
        for i in range(n):
            u = abs(y[i] - h[i] * x - b) * math.sqrt(w0[i])  # a standardised residual
            w[i] = w0[i] * min(1.0, clip / max(u, 1e-12))
    return True, x, b, cov_xx


@kernel
def fit_memory(
    y: Array,
    rate: Array,
    tau: Array,
    var: Array,
    a_past: Array,
    g_past: Array,
    prior: Array,
    clip: float,
) -> tuple[bool, Array, Array, Array]:
    """(ok, theta, its covariance, the last Huber weights) of the window with the faded
    information of what left it (``a_past``, ``g_past``): theta = (x0, b) or, with three
    ``prior`` precisions, (x0, d, b), the rows (-rate, -rate tau, 1); four rounds of Huber
    weights clipped at ``clip`` sigma."""
    m, n = len(y), len(g_past)
    h = np.empty((m, n))
    h[:, 0] = -rate
    if n == 3:
        h[:, 1] = -rate * tau
    h[:, n - 1] = 1.0
    w0 = 1.0 / var
    k = np.ones(m)
    theta = np.zeros(n)
    cov = np.diag(1.0 / prior)
    for _ in range(4):
        a = np.diag(prior) + a_past
        g = g_past.copy()
        for i in range(m):
            wi = w0[i] * k[i]
            for p in range(n):
                g[p] += h[i, p] * wi * y[i]
                for q in range(n):
                    a[p, q] += h[i, p] * wi * h[i, q]
        det = np.linalg.det(a)
        if not det > 0.0:
            return False, theta, cov, k
        cov = np.linalg.inv(a)  # type: ignore[assignment]  # (float64: numba)
        theta = cov @ g
        for i in range(m):
            r = y[i]
            for p in range(n):
                r -= h[i, p] * theta[p]
            u = abs(r) * math.sqrt(w0[i])  # a standardised residual
            k[i] = min(1.0, clip / max(u, 1e-12))
    return True, theta, cov, k
