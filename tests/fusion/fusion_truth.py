"""A compact truth generator for the fusion tests: a body swaying in F, exact IMU increments.

The body (c frame) follows pos_F(t) = p0 + v0 t + sum A sin(2 pi f t + ph) and 3-1-2 angles
with sinusoidal sway; the IMU (frame i, rotation mat_ci, lever arm in c) measures the integral
of omega_Ii^i and of the specific force over each interval (3-point Gauss-Legendre), Earth
rotation and normal gravity included, so an error-free strapdown must reproduce the truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fusion import earth
from fusion.rotation import mat_from_ypr

Array = NDArray[np.float64]
_GL_X = np.array([-math.sqrt(3 / 5), 0.0, math.sqrt(3 / 5)])
_GL_W = np.array([5 / 9, 8 / 9, 5 / 9])


@dataclass
class Motion:
    p0: tuple[float, float, float] = (0.0, 0.0, 138.0)
    v0: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # (amplitude xyz m, frequency Hz, phase rad)
    pos_terms: list[tuple[tuple[float, float, float], float, float]] = field(
        default_factory=lambda: [((0.05, 0.03, 0.01), 0.15, 0.3), ((0.02, 0.04, 0.005), 0.12, 1.1)]
    )
    ypr0: tuple[float, float, float] = (0.6, 0.05, -0.03)
    # (amplitude yaw/pitch/roll rad, frequency Hz, phase rad)
    att_terms: list[tuple[tuple[float, float, float], float, float]] = field(
        default_factory=lambda: [((2e-3, 3e-3, 3e-3), 0.17, 0.0), ((1e-3, 1e-3, 2e-3), 0.13, 2.0)]
    )

    def pos(self, t: Array) -> tuple[Array, Array, Array]:
        t = np.asarray(t, dtype=float)
        p = np.array(self.p0)[None, :] + np.outer(t, self.v0)
        v = np.tile(np.array(self.v0, dtype=float), (len(t), 1))
        a = np.zeros_like(p)
        for amp, fr, ph in self.pos_terms:
            w = 2 * math.pi * fr
            A = np.array(amp)[None, :]
            s, c = np.sin(w * t + ph)[:, None], np.cos(w * t + ph)[:, None]
            p = p + A * s
            v = v + A * w * c
            a = a - A * w * w * s
        return p, v, a

    def ypr(self, t: Array) -> Array:
        t = np.asarray(t, dtype=float)
        out = np.tile(np.array(self.ypr0, dtype=float), (len(t), 1))
        for amp, fr, ph in self.att_terms:
            out = out + np.array(amp)[None, :] * np.sin(2 * math.pi * fr * t + ph)[:, None]
        return out

    def mat_Fc(self, t: Array) -> Array:
        return np.array([mat_from_ypr(*row) for row in self.ypr(t)])


def _mats(m: Motion, t: Array) -> Array:
    y = m.ypr(t)
    cy, sy = np.cos(y[:, 0]), np.sin(y[:, 0])
    cp, sp = np.cos(y[:, 1]), np.sin(y[:, 1])
    cr, sr = np.cos(y[:, 2]), np.sin(y[:, 2])
    M = np.empty((len(t), 3, 3))
    # Rz(yaw) Rx(pitch) Ry(roll)
    M[:, 0, 0] = cy * cr - sy * sp * sr
    M[:, 0, 1] = -sy * cp
    M[:, 0, 2] = cy * sr + sy * sp * cr
    M[:, 1, 0] = sy * cr + cy * sp * sr
    M[:, 1, 1] = cy * cp
    M[:, 1, 2] = sy * sr - cy * sp * cr
    M[:, 2, 0] = -cp * sr
    M[:, 2, 1] = sp
    M[:, 2, 2] = cp * cr
    return M


@dataclass
class Truth:
    t: Array  # sample end times, (N,)
    dtheta: Array  # (N, 3) in the IMU frame
    dvel: Array  # (N, 3)
    frame: earth.FastFrame
    motion: Motion
    mat_ci: Array
    lever_c: Array

    def imu_pose(self, t: Array) -> tuple[Array, Array]:
        """IMU position in F (N, 3) and mat_Fi (N, 3, 3)."""
        p, _, _ = self.motion.pos(t)
        C = _mats(self.motion, t)
        return p + C @ self.lever_c, C @ self.mat_ci

    def point_F(self, t: Array, point_c: Array) -> Array:
        p, _, _ = self.motion.pos(t)
        C = _mats(self.motion, t)
        return p + C @ np.asarray(point_c, dtype=float)


def generate(
    motion: Motion,
    duration: float,
    rate_hz: float = 200.0,
    mat_ci: Array | None = None,
    lever_c: Array | None = None,
    frame: earth.FastFrame | None = None,
    t0: float = 0.0,
) -> Truth:
    frame = frame or earth.FastFrame()
    mat_ci = np.eye(3) if mat_ci is None else np.asarray(mat_ci, dtype=float)
    lever_c = np.zeros(3) if lever_c is None else np.asarray(lever_c, dtype=float)
    dt = 1.0 / rate_hz
    n = round(duration * rate_hz)
    ends = t0 + dt * np.arange(1, n + 1)
    mids = ends - 0.5 * dt
    tq = (mids[:, None] + 0.5 * dt * _GL_X[None, :]).ravel()
    w_e = np.array([0.0, 0.0, earth.OMEGA_IE])
    mat_Fe = frame.mat_Fe
    w_F = mat_Fe @ w_e  # Earth rate in F
    # body attitude and its rate
    d = 1e-4
    C = _mats(motion, tq - t0)
    Cp, Cm = _mats(motion, tq - t0 + d), _mats(motion, tq - t0 - d)
    Cdot = (Cp - Cm) / (2 * d)
    W = np.einsum("nji,njk->nik", C, Cdot)  # C^T Cdot = [w_Fc^c x]
    w_c = np.stack([W[:, 2, 1] - W[:, 1, 2], W[:, 0, 2] - W[:, 2, 0], W[:, 1, 0] - W[:, 0, 1]], 1)
    w_c *= 0.5
    w_ic = w_c + np.einsum("nji,j->ni", C, w_F)
    # IMU point kinematics
    p, v, a = motion.pos(tq - t0)
    dd = 1e-3
    L = lever_c
    arm = C @ L
    arm_v = (Cp @ L - Cm @ L) / (2 * d)
    Cpp, Cmm = _mats(motion, tq - t0 + dd), _mats(motion, tq - t0 - dd)
    arm_a = (Cpp @ L - 2 * arm + Cmm @ L) / (dd * dd)
    pos_i = p + arm
    vel_i = v + arm_v
    acc_i = a + arm_a
    # gravity (normal, incl. centrifugal) at each point, in F
    # (exact on every 30th point, linear in between: sub-nano-g over a 0.15 s span)
    r_e = frame.F_to_ecef(pos_i)
    idx = np.unique(np.concatenate([np.arange(0, len(tq), 30), [len(tq) - 1]]))
    g_s = np.empty((len(idx), 3))
    for j, k in enumerate(idx):
        lat, lon, h = earth.ecef_to_geodetic(r_e[k])
        up_F = mat_Fe @ earth.mat_en(lat, lon)[:, 2]
        g_s[j] = -earth.gravity(lat, h) * up_F
    g_F = np.stack([np.interp(tq, tq[idx], g_s[:, i]) for i in range(3)], 1)
    f_F = acc_i + 2.0 * np.cross(w_F, vel_i) - g_F
    f_c = np.einsum("nji,nj->ni", C, f_F)
    w_i = w_ic @ mat_ci  # (mat_ci^T w_c) row-wise
    f_i = f_c @ mat_ci
    wts = np.tile(_GL_W, n) * 0.5 * dt
    dth = (w_i * wts[:, None]).reshape(n, 3, 3).sum(1)
    dv = (f_i * wts[:, None]).reshape(n, 3, 3).sum(1)
    return Truth(ends, dth, dv, frame, motion, mat_ci, lever_c)


def gauss_markov(rng: np.random.Generator, n: int, dt: float, sigma: float, tau: float) -> Array:
    """First-order Gauss-Markov sequence with stationary 1-sigma ``sigma``."""
    phi = math.exp(-dt / tau)
    q = sigma * math.sqrt(1 - phi * phi)
    out = np.empty(n)
    x = rng.normal(0, sigma)
    e = rng.normal(0, q, n)
    for k in range(n):
        x = phi * x + e[k]
        out[k] = x
    return out
