"""The timing calibration of a total station's measurements against synthetic innovations."""

from __future__ import annotations

import numpy as np

from fusion.ts_timing import TimeCalibrator


def _feed(
    cal: TimeCalibrator,
    rng: np.random.Generator,
    x_true: float,
    n: int,
    sigma: float = 5e-4,
    bias: float = 0.0,
    blunder_every: int = 0,
    speed: float = 0.4,
) -> None:
    for k in range(n):
        rate = speed * np.sin(0.05 * k) + 0.2 * speed  # the prism's range rate, m/s
        r = bias - rate * (x_true - cal.x) + rng.normal(0.0, sigma)
        if blunder_every and k % blunder_every == 0:
            r += 0.05  # a 5 cm blunder
        cal.update(r, rate, sigma**2)


def test_a_delay_configured_0_29_s_wrong_is_found_in_seconds_of_a_source_change() -> None:
    rng = np.random.default_rng(1)
    cal = TimeCalibrator(0.3)
    _feed(cal, rng, 0.29, 60)  # 10 s of distances at 6 Hz
    assert abs(cal.x - 0.29) < 3 * cal.sigma and cal.sigma < 0.005, (cal.x, cal.sigma)
    neg = TimeCalibrator(0.3)
    _feed(neg, np.random.default_rng(2), -0.25, 60)  # configured too long: younger than dated
    assert abs(neg.x + 0.25) < 3 * neg.sigma and neg.sigma < 0.005


def test_blunders_and_a_constant_offset_are_not_taken_for_a_delay() -> None:
    cal = TimeCalibrator(0.3)
    _feed(cal, np.random.default_rng(3), 0.0, 240, bias=0.005, blunder_every=5)
    assert abs(cal.x) < max(3 * cal.sigma, 0.002), (cal.x, cal.sigma)
    assert abs(cal.b - 0.005) < 0.001


def test_a_still_prism_leaves_the_prior() -> None:
    cal = TimeCalibrator(0.3)
    _feed(cal, np.random.default_rng(4), 0.2, 100, speed=0.0)
    assert abs(cal.x) < 0.01 and cal.sigma > 0.25  # nothing to learn from: still unsure


def _slew_then_track(cal: TimeCalibrator, x0: float, drift: float, seed: int) -> list[float]:
    """3 min of a 0.4 m/s source change, then 10 min of 11 mm/s tracking, 6 distances a
    second; the true offset x0 + drift t (an instrument clock drifting against the host's).
    Returns the errors of the estimate against the truth, every 10 s of tracking, in sigma."""
    rng = np.random.default_rng(seed)
    z = []
    for k in range(6 * 780):
        t = k / 6.0
        speed = 0.4 if t < 180.0 else 0.011
        rate = speed * (np.sin(0.05 * k) + 0.2)
        x_true = x0 + drift * t
        r = -rate * (x_true - cal.x) + rng.normal(0.0, 5e-4)
        cal.update(r, rate, 25e-8, None, t)
        if t > 200.0 and k % 60 == 0:
            z.append((cal.x - x_true) / cal.sigma)
    return z


def test_a_calibration_with_memory_follows_a_drifting_clock_through_tracking() -> None:
    cal = TimeCalibrator(0.3, bias_sigma=0.01, memory_s=600.0, drift_sigma=50e-6)
    z = _slew_then_track(cal, 0.015, 30e-6, 5)
    assert max(abs(v) for v in z) < 3.5, z  # honest all along
    assert cal.sigma < 0.002 and abs(cal.d - 30e-6) < 10e-6, (cal.sigma, cal.d)


def test_without_the_drift_a_remembering_calibration_lags_the_clock() -> None:
    cal = TimeCalibrator(0.3, bias_sigma=0.01, memory_s=600.0)
    z = _slew_then_track(cal, 0.015, 30e-6, 5)
    assert max(abs(v) for v in z) > 4.0  # what it remembers holds it back, too sure


def test_a_calibration_first_fed_without_times_keeps_to_its_window() -> None:
    """Measurements no instrument clock dates (no time given) get no memory and no drift:
    the calibration behaves as the window alone, update for update."""
    a = TimeCalibrator(0.3, memory_s=600.0, drift_sigma=50e-6)
    b = TimeCalibrator(0.3)
    _feed(a, np.random.default_rng(7), 0.2, 400)
    _feed(b, np.random.default_rng(7), 0.2, 400)
    assert (a.x, a.P, a.b) == (b.x, b.P, b.b)


def test_the_compiled_fits_are_their_numpy_originals() -> None:
    """The window's fit and the remembering fit, compiled, against their Python source run
    by numpy (``py_func``) on the same data, blunders and the faded past included."""
    from fusion.ts_timing import fit_memory, fit_window

    rng = np.random.default_rng(3)
    m = 240
    rate = 0.4 * np.sin(0.05 * np.arange(m)) + 0.08
    y = 0.004 - rate * 0.02 + rng.normal(0.0, 5e-4, m)
    y[::37] += 0.05
    var = np.full(m, 2.5e-7)
    tau = np.linspace(0.0, 0.3, m)
    got = fit_window(y, rate, var, 0.3, 0.02, 2.5)
    ref = fit_window.py_func(y, rate, var, 0.3, 0.02, 2.5)
    assert got[0] and ref[0]
    np.testing.assert_allclose(got[1:], ref[1:], rtol=1e-9)
    assert abs(got[1] - 0.02) < 3e-3 and abs(got[2] - 0.004) < 1e-3  # and it finds them
    for n in (2, 3):
        a_past = np.eye(n) * 1e3
        g_past = np.full(n, 1.0)
        prior = np.array([1.0 / 0.3**2, 1.0 / 0.05**2, 1.0 / 0.02**2][:n])
        g = fit_memory(y, rate, tau, var, a_past, g_past, prior, 2.5)
        r = fit_memory.py_func(y, rate, tau, var, a_past, g_past, prior, 2.5)
        assert g[0] and r[0]
        for u, v in zip(g[1:], r[1:], strict=True):
            np.testing.assert_allclose(u, v, rtol=1e-9, atol=1e-15)
