"""Sensor error models (seed paper Tables 1-3, FAST field tests), vectorised over a run.

Each function takes the truth a sensor sees and the scenario's table for it and returns what
the sensor reports, before encoding. Random draws come from the generator passed in, so a
run is reproducible from its seed. With ``errors=False`` every model returns the truth
(quantisation and wire formats apart), which is what the physics tests check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.signal import lfilter

Array = NDArray[np.float64]

DEG_H = math.pi / 180.0 / 3600.0  # deg/h -> rad/s
UG = 9.80665e-6  # micro-g -> m/s^2
ARCSEC = math.pi / (180.0 * 3600.0)


def gauss_markov(
    rng: np.random.Generator, n: int, dim: int, sigma: Array | float, tau_s: float, dt: float
) -> Array:
    """First-order Gauss-Markov samples (n, dim), stationary with 1-sigma ``sigma``."""
    return np.asarray(
        gauss_markov_unit(rng, n, dim, tau_s, dt) * np.asarray(sigma, dtype=float), dtype=float
    )


def gauss_markov_unit(
    rng: np.random.Generator, n: int, dim: int, tau_s: float, dt: float, x0: Array | None = None
) -> Array:
    """``gauss_markov`` at unit variance (the state a later window carries on from)."""
    phi = math.exp(-dt / tau_s)
    q = math.sqrt(1.0 - phi * phi)
    w = rng.standard_normal((n, dim))
    if x0 is None:
        w[0] /= q  # start in the stationary distribution
        return np.asarray(lfilter([q], [1.0, -phi], w, axis=0), dtype=float)
    zi = (phi * np.asarray(x0, dtype=float)).reshape(1, dim)
    return np.asarray(lfilter([q], [1.0, -phi], w, axis=0, zi=zi)[0], dtype=float)


def quantise(x: Array, quantum: float) -> Array:
    """Quantise increments carrying the residual (sums are kept to one quantum)."""
    if quantum <= 0:
        return x
    c = np.round(np.cumsum(x, axis=0) / quantum) * quantum
    return np.asarray(np.diff(c, axis=0, prepend=np.zeros((1, x.shape[1]))), dtype=float)


# ---------------------------------------------------------------------------------- SINS


@dataclass
class ImuCarry:
    """What an IMU's errors carry from one window to the next (live streaming): the turn-on
    biases, the scale-factor and misalignment matrices, and the Gauss-Markov instabilities'
    unit states at the window's last sample. A real unit's biases do not jump between the
    simulator's windows."""

    bg0: Array  # rad/s
    ba0: Array  # m/s^2
    mg: Array
    ma: Array
    gm_g: Array  # unit-variance Gauss-Markov states
    gm_a: Array


@dataclass
class ImuOutput:
    dtheta: Array
    dvel: Array
    keep: NDArray[np.bool_]  # frame sent (False: lost)
    t_rx: Array
    gyro_bias: Array  # rad/s, for the record
    accel_bias: Array  # m/s^2
    carry: ImuCarry | None = None


def imu_model(
    rng: np.random.Generator,
    t_end: Array,
    dth: Array,
    dv: Array,
    p: dict[str, Any],
    errors: bool = True,
    carry: ImuCarry | None = None,
) -> ImuOutput:
    """Biases (repeatability + Gauss-Markov instability), random walks, scale factors,
    misalignments and quantisation on the true increments; receive delay and jitter.
    ``carry``: the previous window's (``ImuOutput.carry``), so that the errors go on from
    where it left them instead of being drawn again."""
    n = dth.shape[0]
    dt = 1.0 / float(p["rate_hz"])
    out_carry: ImuCarry | None = None
    if errors:
        s_g = p["gyro_bias_instability_deg_h"] * DEG_H
        s_a = p["accel_bias_instability_ug"] * UG
        tau_g, tau_a = p["gyro_bias_corr_time_s"], p["accel_bias_corr_time_s"]
        if carry is None:
            bg0 = rng.standard_normal(3) * p["gyro_bias_repeatability_deg_h"] * DEG_H
            ug = gauss_markov_unit(rng, n, 3, tau_g, dt)
            ba0 = rng.standard_normal(3) * p["accel_bias_ug"] * UG
            ua = gauss_markov_unit(rng, n, 3, tau_a, dt)
            mis = p["misalignment_arcsec"] * ARCSEC

            def _m(scale_ppm: float) -> Array:
                m = np.eye(3) + np.diag(rng.standard_normal(3) * scale_ppm * 1e-6)
                off = rng.standard_normal((3, 3)) * mis
                np.fill_diagonal(off, 0.0)
                return np.asarray(m + off, dtype=float)

            mg, ma = _m(p["gyro_scale_ppm"]), _m(p["accel_scale_ppm"])
        else:
            bg0, ba0, mg, ma = carry.bg0, carry.ba0, carry.mg, carry.ma
            ug = gauss_markov_unit(rng, n, 3, tau_g, dt, carry.gm_g)
            ua = gauss_markov_unit(rng, n, 3, tau_a, dt, carry.gm_a)
        bg = bg0 + np.asarray(ug * np.asarray(s_g, dtype=float), dtype=float)
        ba = ba0 + np.asarray(ua * np.asarray(s_a, dtype=float), dtype=float)
        out_carry = ImuCarry(bg0, ba0, mg, ma, ug[-1].copy(), ua[-1].copy()) if n else carry
        arw = p["gyro_arw_deg_rt_h"] * math.pi / 180.0 / 60.0  # rad/sqrt(s)
        vrw = p["accel_vrw_ug_rt_hz"] * UG  # (m/s^2)/sqrt(Hz) = m/s/sqrt(s)
        g = dth @ mg.T + bg * dt + rng.standard_normal((n, 3)) * arw * math.sqrt(dt)
        a = dv @ ma.T + ba * dt + rng.standard_normal((n, 3)) * vrw * math.sqrt(dt)
        g = quantise(g, float(p["gyro_quantum_rad"]))
        a = quantise(a, float(p["accel_quantum_mps"]))
        keep = np.asarray(rng.uniform(0.0, 1.0, n) >= float(p["drop_prob"]), dtype=bool)
        jitter = np.asarray(rng.exponential(max(float(p["rx_jitter_s"]), 1e-12), n), dtype=float)
    else:
        bg = np.zeros((n, 3))
        ba = np.zeros((n, 3))
        g, a = dth.copy(), dv.copy()
        keep = np.ones(n, dtype=bool)
        jitter = np.zeros(n)
    # saturation at the measurement range (Table 1: +-400 deg/s, +-50 g)
    g_max = math.radians(float(p.get("gyro_range_deg_s", 400.0))) * dt
    a_max = float(p.get("accel_range_g", 50.0)) * 9.80665 * dt
    g, a = np.clip(g, -g_max, g_max), np.clip(a, -a_max, a_max)
    t_rx = np.maximum.accumulate(t_end + float(p["rx_delay_s"]) + jitter)
    return ImuOutput(g, a, keep, t_rx, bg, ba, out_carry)


# ---------------------------------------------------------------------------------- links


def reorder_late(
    rng: np.random.Generator,
    t_rx: Array,
    sent: NDArray[np.bool_],
    prob: float,
    period: float,
    span: float = 0.0,
    margin: float = 2e-5,
) -> tuple[Array, NDArray[np.bool_]]:
    """UDP reordering: each sent item arrives after its successor with probability ``prob``.

    An item's datagrams arrive over [t_rx, t_rx + span] (a GNSS epoch's three sentences;
    0 for an IMU frame). A picked item gets an extra delay uniform in one to two
    ``period``, and in any case arrives ``margin`` after its successor's last datagram and
    clear of every other item's (an epoch stays whole). Never two in a row, never the last
    sent item (its successor is not in this window). Returns the new receive times and the
    mask of delayed items; the draws do not depend on ``sent``.
    """
    t_rx = np.asarray(t_rx, dtype=float)
    n = t_rx.size
    pick = rng.uniform(0.0, 1.0, n) < prob
    extra = rng.uniform(1.0, 2.0, n) * period
    out = t_rx.copy()
    late = np.zeros(n, dtype=bool)
    idx = np.flatnonzero(np.asarray(sent, dtype=bool))
    prev_late = False
    for j in range(idx.size - 1):
        k = int(idx[j])
        if not pick[k] or prev_late:
            prev_late = False
            continue
        t = max(t_rx[k] + extra[k], t_rx[idx[j + 1]] + span + margin)
        near = idx[j + 1 : j + 16]  # the items it may land among (a few periods on)
        moved = True
        while moved:
            moved = False
            for i in near.tolist():
                if abs(out[i] - t) < span + margin:
                    t = out[i] + span + margin
                    moved = True
        out[k] = t
        late[k] = prev_late = True
    return out, late


# ---------------------------------------------------------------------------------- GNSS


@dataclass
class GnssOutput:
    err_enu: Array  # (n, 3) m, the error added in the antenna's local ENU
    quality: Array  # (n,) 4 fixed, 5 float
    sigma_enu: Array  # (n, 3) m, what GST says (lon, lat, alt order is E, N, U)
    vel_err: Array  # (n, 2) m/s
    latency: Array  # (n,) s
    carry: Array | None = None  # the Gauss-Markov part's unit state at the last epoch


def gnss_model(
    rng: np.random.Generator,
    n: int,
    p: dict[str, Any],
    errors: bool = True,
    carry: Array | None = None,
) -> GnssOutput:
    """Per-antenna error: half white, half 60 s Gauss-Markov; float episodes; latency.
    ``carry``: the previous window's ``GnssOutput.carry``, so that the correlated error goes
    on (a float episode still ends with its window)."""
    dt = 1.0 / float(p["rate_hz"])
    sig = np.array([p["sigma_h_mm"], p["sigma_h_mm"], p["sigma_v_mm"]]) * 1e-3
    ws = float(p["white_share"])
    quality = np.full(n, 4, dtype=int)
    sigma = np.tile(sig, (n, 1))
    if not errors:
        return GnssOutput(
            np.zeros((n, 3)), quality, sigma, np.zeros((n, 2)), np.full(n, float(p["latency_s"]))
        )
    white = rng.standard_normal((n, 3)) * sig * math.sqrt(ws)
    unit = gauss_markov_unit(rng, n, 3, p["gm_corr_time_s"], dt, carry)
    err = white + np.asarray(unit * np.asarray(sig * math.sqrt(1.0 - ws), dtype=float), dtype=float)
    # float episodes: Poisson arrivals, a large wandering offset, quality 5, honest GST
    rate = float(p["float_rate_per_h"]) / 3600.0
    t_run = n * dt
    k = rng.poisson(rate * t_run) if rate > 0 else 0
    d_lo, d_hi = p["float_duration_s"]
    s_lo, s_hi = p["float_sigma_mm"]
    for _ in range(int(k)):
        start = rng.uniform(0.0, t_run)
        dur = rng.uniform(d_lo, d_hi)
        i0, i1 = int(start / dt), min(n, int((start + dur) / dt))
        if i1 <= i0:
            continue
        s_f = math.exp(rng.uniform(math.log(s_lo), math.log(s_hi))) * 1e-3
        s3 = np.array([s_f, s_f, 1.5 * s_f])
        m = i1 - i0
        off = rng.standard_normal(3) * s3 * math.sqrt(0.5)
        off = off + gauss_markov(rng, m, 3, s3 * math.sqrt(0.5), 5.0, dt)
        err[i0:i1] += off
        quality[i0:i1] = 5
        sigma[i0:i1] = np.sqrt(sig**2 + s3**2)
    vel = rng.standard_normal((n, 2)) * float(p["velocity_sigma_mps"])
    lat = float(p["latency_s"]) + rng.uniform(-1.0, 1.0, n) * float(p["latency_jitter_s"])
    return GnssOutput(err, quality, sigma, vel, lat, unit[-1].copy() if n else carry)


# ---------------------------------------------------------------------------------- weather


def weather_noise(
    rng: np.random.Generator, n: int, p: dict[str, Any], errors: bool = True
) -> Array:
    """(n, 3) measurement noise of (temperature, pressure, humidity)."""
    if not errors:
        return np.zeros((n, 3))
    s = np.array([p["temp_sigma_c"], p["pressure_sigma_hpa"], p["humidity_sigma_pct"]])
    return np.asarray(rng.standard_normal((n, 3)) * s, dtype=float)


# ---------------------------------------------------------------------------------- encoders


def encoder_noise(
    rng: np.random.Generator, n: int, p: dict[str, Any], errors: bool = True
) -> tuple[Array, Array]:
    """(n, 2) A-B angle noise (rad) and (n, 6) leg noise (m)."""
    if not errors:
        return np.zeros((n, 2)), np.zeros((n, 6))
    ab = rng.standard_normal((n, 2)) * p["ab_sigma_arcsec"] * ARCSEC
    legs = rng.standard_normal((n, 6)) * p["leg_sigma_mm"] * 1e-3
    return np.asarray(ab, dtype=float), np.asarray(legs, dtype=float)


def in_intervals(t: Array, intervals: list[tuple[float, float]]) -> NDArray[np.bool_]:
    """Boolean mask of times inside any [start, end) interval."""
    t = np.asarray(t, dtype=float)
    m = np.zeros(t.shape, dtype=bool)
    for a, b in intervals:
        m |= (t >= a) & (t < b)
    return m
