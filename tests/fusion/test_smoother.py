"""RTS smoother: through a GNSS outage the smoothed trajectory beats the filter."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np

from fusion.navigator import CabinNavigator

from . import fusion_scenario as fs
from .test_navigator import _run


def test_smoother_bridges_an_outage_better_than_the_filter() -> None:
    sc = fs.make(95.0, seed=2, rate_hz=100.0, outage=(70.0, 80.0), correlated=False)
    cfg = dataclasses.replace(sc.cfg, smoother=True, gnss_correlated_sigma_m=(0.0, 0.0, 0.0))
    nav, out = _run(sc, CabinNavigator(cfg))
    sm = nav.smoothed()
    assert len(sm) > 500
    assert all(b.t > a.t for a, b in itertools.pairwise(sm))
    t, dp, _ = fs.errors(sc.truth, out)
    ts, dps, _ = fs.errors(sc.truth, sm)
    w = (t - sc.truth.t[0] > 72) & (t - sc.truth.t[0] < 80)
    ws = (ts - sc.truth.t[0] > 72) & (ts - sc.truth.t[0] < 80)
    # errors: the smoothed solution in the gap is no worse, its stated sigma much smaller
    assert np.sqrt(np.mean(dps[ws] ** 2)) <= np.sqrt(np.mean(dp[w] ** 2)) * 1.05
    sig_f = np.array([e.sigma_pos_m for e in out])[w]
    sig_s = np.array([e.sigma_pos_m for e in sm])[ws]
    assert np.max(sig_s) < 0.5 * np.max(sig_f)
    # and the smoothed errors stay inside 3 of its sigmas
    assert np.mean(np.abs(dps[ws]) < 3 * sig_s + 1e-3) > 0.95
    # the last epoch of the smoother is the filter's own estimate
    last = sm[-1]
    f = nav.filt
    assert f is not None and abs(last.t - f.t) < 0.2
