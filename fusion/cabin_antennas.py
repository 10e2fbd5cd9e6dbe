"""The cabin's GNSS antennas: what each epoch did to each of them, and the measurement an
epoch of fixes makes (a part of ``fusion.navigator``).

``AntennaBook`` keeps each antenna's counters, when it was last used, since when the gate
refuses its fixes, and the antennas a start left out (held out until a time). From those: the
sources in use (used within ``gnss_timeout_s``; cached for 50 ms of estimate time while no
antenna was used again), the antennas lost, and the receivers whose every fix the gate has
refused for long while they still report.

``epoch_measurement`` makes the filter's measurement of one epoch: every antenna a lever-arm
position (with ``CorrelatedErrors``, the antennas' Gauss-Markov error states, R gets only the
white part of each fix's sigma) and one velocity for the epoch, the mean over the antennas
that report one, at their mean lever arm.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusion.cabin_config import CabinNavigatorConfig
from fusion.error_model import N_STATES
from fusion.gnss_epochs import Fix
from fusion.ins_filter import InsFilter
from fusion.measurements import AntennaPositions, GnssVelocity
from fusion.types import SourceCounters

Array = NDArray[np.float64]
Epoch = dict[str, Fix]


class AntennaBook:
    """Per antenna: counters, last use, refusals, hold-outs; the sources and the lost."""

    def __init__(self, names: Iterable[str], gnss_timeout_s: float) -> None:
        self.names = tuple(names)
        self.counters: dict[str, SourceCounters] = {n: SourceCounters() for n in self.names}
        self.timeout_s = gnss_timeout_s
        self.last_used_t: dict[str, float] = {}
        self.refused_since: dict[str, float] = {}  # antenna: first of its current refusals
        self.last_refused_t: dict[str, float] = {}
        # antennas a start from the baselines left out, held out until this time; then
        # gated like the others (the first updates after a start gate nothing: P is wide)
        self.held_out: dict[str, float] = {}
        self.version = 0  # moves on whenever an antenna is used
        self.src: tuple[str, ...] = ()  # the sources as last computed
        self._src_valid_until = -math.inf
        self._src_version = -1

    def _use(self, n: str, t: float) -> None:
        c = self.counters[n]
        c.used += 1
        c.last_t = t
        self.last_used_t[n] = t
        self.version += 1

    def started(self, ep: Epoch, t: float) -> None:
        """A filter started from the epoch ``ep`` of time ``t``: its antennas are used (but
        those the start holds out)."""
        for n in ep:
            if n not in self.held_out:
                self._use(n, t)
        self.version += 1

    def accepted(self, names: Iterable[str], t: float) -> None:
        for n in names:
            if n in self.counters:
                self._use(n, t)
                self.refused_since.pop(n, None)

    def refused(self, names: Iterable[str], t: float) -> None:
        for n in names:
            c = self.counters.get(n)
            if c is not None:
                c.rejected_gate += 1
                self.refused_since.setdefault(n, t)
                self.last_refused_t[n] = t

    def without_held(self, ep: Epoch, t: float) -> Epoch:
        """``ep`` without the antennas held out at ``t`` (each counted as refused)."""
        if not self.held_out:
            return ep
        held = [n for n in ep if self.held_out.get(n, -math.inf) > t]
        self.refused(held, t)
        return {n: v for n, v in ep.items() if n not in held}

    def sources(self, t: float) -> tuple[str, ...]:
        if t < self._src_valid_until and self._src_version == self.version:
            return self.src
        lim = t - self.timeout_s
        self.src = tuple(sorted(n for n, v in self.last_used_t.items() if v >= lim))
        self._src_valid_until = t + 0.05
        self._src_version = self.version
        return self.src

    def lost(self, t: float | None) -> list[str]:
        """The antennas not used within the timeout before ``t`` (all of them before any)."""
        return sorted(
            n
            for n in self.names
            if t is None or self.last_used_t.get(n, -math.inf) < t - self.timeout_s
        )

    def refusal_problems(self, t: float | None, limit_s: float) -> tuple[str, ...]:
        """The antennas whose every fix the gate refused for over ``limit_s`` until ``t``,
        the latest within 2 s."""
        if t is None:
            return ()
        return tuple(
            f"{n}: every fix refused by the innovation gate for {t - since:.0f} s while its "
            "receiver reports (a wrong lever arm or a receiver fault)"
            for n, since in sorted(self.refused_since.items())
            if t - since > limit_s and t - self.last_refused_t.get(n, -math.inf) < 2.0
        )


@dataclass(frozen=True, slots=True)
class CorrelatedErrors:
    """Each antenna's time-correlated error as three Gauss-Markov filter states (E, N, U):
    ``index`` its first state, ``sigma`` and ``var`` their steady 1-sigma (m) and variance,
    ``floor_var`` the least white variance left to a fix (m^2)."""

    index: dict[str, int]
    sigma: Array
    var: Array
    floor_var: float

    def states(self, names: Iterable[str], aug_x: Array) -> dict[str, tuple[int, Array]]:
        """The antennas of ``names`` with states: their first index and nominal value."""
        return {
            n: (j, aug_x[j - N_STATES : j - N_STATES + 3])
            for n in names
            if (j := self.index.get(n)) is not None
        }

    def reset(self, f: InsFilter, n: str) -> None:
        """Antenna ``n``'s states back to their prior (see ``InsFilter.reset_aug``)."""
        j = self.index[n] - N_STATES
        f.reset_aug(slice(j, j + 3))


def correlated_errors(cfg: CabinNavigatorConfig) -> CorrelatedErrors | None:
    """Three Gauss-Markov states (E, N, U) of each antenna after the 15 of the SINS, in the
    order of ``cfg.antennas_c``, when the configuration models them."""
    if (
        cfg.gnss_error_model != "gauss_markov"
        or not cfg.antennas_c
        or min(cfg.gnss_correlated_sigma_m) <= 0.0
    ):
        return None
    sc = np.asarray(cfg.gnss_correlated_sigma_m, dtype=float)
    return CorrelatedErrors(
        {n: N_STATES + 3 * i for i, n in enumerate(cfg.antennas_c)},
        sc,
        sc * sc,
        cfg.min_sigma_m * cfg.min_sigma_m,
    )


def epoch_measurement(
    ep: Epoch,
    levers_i: dict[str, Array],
    errors: CorrelatedErrors | None,
    f: InsFilter,
    velocity_sigma_mps: float,
) -> tuple[AntennaPositions, dict[str, tuple[int, Array]] | None]:
    """The measurement of the fixes ``ep`` of one epoch for the filter ``f``, and the
    antennas' correlated error states in it (None without ``errors``)."""
    gm = None
    fixes: dict[str, tuple[float, float, float, Array | tuple[float, float, float]]]
    if errors is not None:
        # the filter carries the correlated part: R gets only what is left of each
        # fix's sigma (a float fix's extra error counts as white)
        # (every antenna's row at once: the same elementwise arithmetic)
        var, floor = errors.var, errors.floor_var
        sig = np.array([v[3] for v in ep.values()], dtype=np.float64).reshape(-1, 3)
        left = np.sqrt(np.maximum(np.square(sig) - var, floor))
        fixes = {n: (v[0], v[1], v[2], left[i]) for i, (n, v) in enumerate(ep.items())}
        gm = errors.states(ep, f.aug_x)
    else:
        fixes = {n: (v[0], v[1], v[2], v[3]) for n, v in ep.items()}
    vel = None
    ve = vn = 0.0
    lever = None
    k = 0
    for n, fx in ep.items():
        w = fx[4]
        if w is not None and n in levers_i:
            ve += w[0]
            vn += w[1]
            lever = levers_i[n] if lever is None else lever + levers_i[n]
            k += 1
    if k and lever is not None:
        # one velocity for the epoch: the mean over the antennas, at their mean lever arm
        vel = GnssVelocity((ve / k, vn / k), lever / k, velocity_sigma_mps)
    model = AntennaPositions(fixes, levers_i, velocity=vel, gm=gm, n_states=f.n_states)
    return model, gm
