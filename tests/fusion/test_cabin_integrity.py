"""The cabin's integrity monitor on a bias the Gauss-Markov states would absorb."""

from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np

from fusion.cabin_integrity import CabinIntegrity
from fusion.navigator import CabinNavigator
from fusion.types import GnssFix, Mode, NavEstimate

from . import fusion_scenario as fs
from .test_navigator import _run


def _ramp(sc: fs.Scenario, antenna: str, start_s: float, rate_mps: float) -> fs.Scenario:
    """The scenario with a bias growing on one antenna from ``start_s`` (E and half as much
    up, up to 60 mm): too slow for the gate, what the antenna's error states take up."""
    fr, t0 = sc.truth.frame, sc.truth.t[0]
    ev: list[tuple[float, object]] = []
    for ta, e in sc.events:
        if isinstance(e, GnssFix) and e.antenna == antenna and e.t - t0 > start_s:
            p = fr.geodetic_to_F(math.radians(e.lat_deg), math.radians(e.lon_deg), e.h_m)
            off = min((e.t - t0 - start_s) * rate_mps, 0.06)
            lat, lon, h = fr.F_to_geodetic(p + np.array([off, 0.0, 0.5 * off]))
            e = dataclasses.replace(e, lat_deg=math.degrees(lat), lon_deg=math.degrees(lon), h_m=h)
        ev.append((ta, e))
    return dataclasses.replace(sc, events=ev)


def test_a_slowly_growing_antenna_bias_is_named_excluded_and_refused() -> None:
    sc = fs.make(150.0, seed=3, rate_hz=100.0)
    t0 = sc.truth.t[0]
    first: dict[str, float] = {}

    def hook(nav: CabinNavigator, e: NavEstimate) -> None:
        for p in nav.status().problems if round(e.t * 100) % 50 == 0 else ():
            first.setdefault(p.split(":")[0], e.t - t0)

    nav, out = _run(_ramp(sc, "gnss3", 60.0, 0.001), CabinNavigator(sc.cfg), hook)
    assert set(first) == {"gnss3"}, first  # that antenna and no other
    assert 60.0 < first["gnss3"] < 120.0  # within a minute of the bias starting
    assert nav.counters["gnss3"].refused_quality > 0
    _, dp, _ = fs.errors(sc.truth, out)
    good = np.array([e.mode == Mode.GNSS_INS for e in out])
    assert np.max(np.abs(dp[good])) < 0.015  # the requirement held throughout


def test_error_estimates_past_three_sigma_exclude_the_antenna() -> None:
    ci = CabinIntegrity(gm_window=20)
    sig = np.array([0.004, 0.004, 0.006])
    for k in range(40):
        assert ci.add_errors({"a": 0.5 * sig, "b": -0.8 * sig}, sig, float(k)) == ()
    got = ()
    for k in range(40, 80):
        got = got or ci.add_errors({"a": 0.5 * sig, "b": np.array([0.03, 0.0, 0.0])}, sig, k)
    assert got == ("b",) and ci.excluded("b", 80.0) and not ci.excluded("a", 80.0)
    assert any(p.startswith("b: excluded") and "+30, +0, +0" in p for p in ci.problems(80.0))
    assert not ci.excluded("b", 80.0 + ci.hold_s)


def test_an_inconsistent_filter_gets_wider_sigmas_and_a_problem() -> None:
    ci = CabinIntegrity()
    w: deque[float] = deque(maxlen=50)
    w.extend([1.0] * 49)
    assert ci.whole(w) == 1.0  # not a full window yet
    w.append(1.0)
    assert ci.whole(w) == 1.0 and ci.problems(0.0) == ()
    w.extend([4.0] * 50)
    assert math.isclose(ci.whole(w), 2.0)
    assert any("4.0 times their expected variance" in p for p in ci.problems(0.0))


def test_a_bias_estimate_the_model_does_not_allow_widens_the_tilt_sigmas() -> None:
    ci = CabinIntegrity()
    s0 = 141e-6 * 9.80665
    eye = np.eye(3)
    # an estimate inside what the filter learnt (prior 141 ug, posterior 120 ug): nothing
    ci.check_bias(np.array([1.5 * s0, 0.0, 0.0]), np.full(3, (0.85 * s0) ** 2), s0, eye, 1.0)
    assert ci.tilt_floor_rad == 0.0 and ci.imu_problems() == ()
    # 600 ug where it could learn only about 74 ug of spread: a mounting error
    b = np.array([0.0, -600e-6 * 9.80665, 0.0])
    ci.check_bias(b, np.full(3, (0.85 * s0) ** 2), s0, eye, 2.0)
    assert math.isclose(ci.tilt_floor_rad, 3.0 * 600e-6, rel_tol=1e-3)
    (p,) = ci.imu_problems()
    assert p.startswith("cabin IMU: accelerometer bias estimate (+0, -600, +0) ug")
    ci.check_bias(np.zeros(3), np.full(3, (0.85 * s0) ** 2), s0, eye, 2.0 + ci.hold_s + 1.0)
    assert ci.tilt_floor_rad == 0.0 and ci.imu_problems() == ()


def test_mean_window_decides_as_fsum() -> None:
    """``MeanWindow.full_mean_above`` is ``len == maxlen and fsum / len > threshold`` through
    appends past the window, clears, values at the threshold and long runs (the running
    sum's bound restarts)."""
    from fusion.cabin_integrity import MeanWindow

    rng = np.random.default_rng(7)
    w, ref = MeanWindow(20), deque(maxlen=20)
    for i in range(20000):
        # chi-square-like values, runs near the threshold, and exact ties with it
        x = float(rng.chisquare(3)) * (9.0 if (i // 500) % 3 == 1 else 1.0)
        if i % 997 == 0:
            x = 27.0
        w.append(x)
        ref.append(x)
        for thr in (3.0, 27.0, float(np.mean(ref)), 1e-300):
            want = len(ref) == ref.maxlen and math.fsum(ref) / len(ref) > thr
            assert w.full_mean_above(thr) == want, (i, thr)
        if i % 4111 == 0:
            w.clear()
            ref.clear()
    ties = MeanWindow(4)
    for _ in range(4):
        ties.append(27.0)
    assert not ties.full_mean_above(27.0) and ties.full_mean_above(26.999999999)


def test_error_q_is_numpys_sum() -> None:
    """add_errors' q in scalars is float(np.sum(np.square(g / sigma_c))), bit for bit."""
    rng = np.random.default_rng(3)
    sig = np.array([0.004, 0.004, 0.009])
    for k in range(300):
        ci = CabinIntegrity(gm_window=2)
        g = rng.normal(size=3) * 10.0 ** rng.uniform(-5, -1)
        ci.add_errors({"a": g}, sig, float(k))
        assert ci._q["a"].values[-1] == float(np.sum(np.square(g / sig)))


def test_check_bias_is_numpys_test() -> None:
    """check_bias in scalars finds what the numpy expression finds: sqrt(max(s0^2 - P,
    (0.05 s0)^2)), |b| / spread past bias_sigmas and |b| past 1.5 s0, NaN never."""
    rng = np.random.default_rng(9)
    s0 = 1e-3
    eye = np.eye(3)
    for k in range(3000):
        b = rng.normal(size=3) * s0 * rng.uniform(0.1, 4.0)
        var = np.square(rng.uniform(0.0, 1.2, 3) * s0)
        if k % 50 == 0:
            b[k % 3] = math.nan
        if k % 70 == 0:
            var[k % 3] = s0 * s0 - (0.05 * s0) ** 2  # at the floor
        spread = np.sqrt(np.maximum(s0 * s0 - var, (0.05 * s0) ** 2))
        want = bool(np.any((np.abs(b) / spread > 5.0) & (np.abs(b) > 1.5 * s0)))
        ci = CabinIntegrity(bias_sigmas=5.0)
        ci.check_bias(b, var, s0, eye, 1.0)
        assert (ci._bias_t is not None) == want, k
