"""The 15-state SINS error model of the seed paper (eqs. 7, 9, 12, 15-17) and its discretisation.

State order (paper eq. 7), all errors defined as computed minus true except the attitude:

    0-2   phi_E, phi_N, phi_U   misalignment, rad: C_i^n(true) = (I + phi x) C_i^n(computed)
    3-5   dV_E, dV_N, dV_U      velocity error, m/s
    6-8   dL, dlambda, dh       position error, rad, rad, m
    9-11  eps_x,y,z             gyro bias residual (true minus estimated) in the sensor frame, rad/s
    12-14 nabla_x,y,z           accelerometer bias residual in the sensor frame, m/s^2

The biases are first-order Gauss-Markov processes (bias instability as 1-sigma with a
correlation time). Data-sheet units are converted in ``ImuErrorSpec.from_datasheet`` only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from fusion import earth, kalman
from fusion.earth import OMEGA_IE
from fusion.jit import kernel

Array = NDArray[np.float64]

N_STATES = 15
PHI, DV, DP, EPS, NAB = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)

G0 = 9.80665
DEG = math.pi / 180.0
DEG_PER_H = DEG / 3600.0


@dataclass(frozen=True, slots=True)
class ImuErrorSpec:
    """IMU errors in SI: rad/sqrt(s), rad/s, m/s/sqrt(s), m/s^2, s.

    ``*_bias_sigma`` is the Gauss-Markov 1-sigma (bias instability) and ``*_bias_init`` the
    1-sigma of the turn-on bias (repeatability), used for the initial covariance.
    """

    gyro_arw: float = 0.001 * DEG / 60.0
    gyro_bias_sigma: float = 0.01 * DEG_PER_H
    gyro_bias_tau: float = 3600.0
    gyro_bias_init: float = 0.01 * DEG_PER_H
    accel_vrw: float = 10e-6 * G0
    accel_bias_sigma: float = 100e-6 * G0
    accel_bias_tau: float = 3600.0
    accel_bias_init: float = 100e-6 * G0
    gyro_scale: float = 20e-6
    accel_scale: float = 100e-6

    @classmethod
    def from_datasheet(
        cls,
        gyro_arw_deg_rt_h: float = 0.001,
        gyro_bias_instability_deg_h: float = 0.01,
        gyro_bias_repeatability_deg_h: float = 0.01,
        gyro_bias_corr_time_s: float = 3600.0,
        accel_vrw_ug_rt_hz: float = 10.0,
        accel_bias_ug: float = 100.0,
        accel_bias_instability_ug: float = 100.0,
        accel_bias_corr_time_s: float = 3600.0,
        gyro_scale_ppm: float = 20.0,
        accel_scale_ppm: float = 100.0,
    ) -> ImuErrorSpec:
        """Convert data-sheet units (seed paper Table 1, api_schema ImuSpec) to SI."""
        return cls(
            gyro_arw=gyro_arw_deg_rt_h * DEG / 60.0,
            gyro_bias_sigma=gyro_bias_instability_deg_h * DEG_PER_H,
            gyro_bias_tau=gyro_bias_corr_time_s,
            gyro_bias_init=max(gyro_bias_repeatability_deg_h, 1e-6) * DEG_PER_H,
            accel_vrw=accel_vrw_ug_rt_hz * 1e-6 * G0,
            accel_bias_sigma=accel_bias_instability_ug * 1e-6 * G0,
            accel_bias_tau=accel_bias_corr_time_s,
            accel_bias_init=max(accel_bias_ug, 1e-3) * 1e-6 * G0,
            gyro_scale=gyro_scale_ppm * 1e-6,
            accel_scale=accel_scale_ppm * 1e-6,
        )

    @classmethod
    def from_turn_on_biases(
        cls,
        gyro_arw_deg_rt_h: float,
        gyro_bias_deg_h: float,
        accel_vrw_ug_rt_hz: float,
        accel_bias_ug: float,
    ) -> ImuErrorSpec:
        """A data sheet that gives one bias a sensor, its turn-on 1-sigma: the in-run
        instability is taken as half of it (the rest as ``from_datasheet``'s)."""
        return cls.from_datasheet(
            gyro_arw_deg_rt_h=gyro_arw_deg_rt_h,
            gyro_bias_instability_deg_h=gyro_bias_deg_h / 2.0,
            gyro_bias_repeatability_deg_h=gyro_bias_deg_h,
            accel_vrw_ug_rt_hz=accel_vrw_ug_rt_hz,
            accel_bias_ug=accel_bias_ug,
            accel_bias_instability_ug=accel_bias_ug / 2.0,
        )

    def gyrocompass_yaw_sigma(self, lat: float, duration_s: float) -> float:
        """1-sigma yaw (rad) of static gyrocompassing: east gyro bias and ARW over the window."""
        wh = earth.OMEGA_IE * math.cos(lat)
        noise = self.gyro_arw / math.sqrt(max(duration_s, 1e-9))
        return math.hypot(self.gyro_bias_init, noise) / wh


def system_matrix(
    lat: float,
    h: float,
    vel_n: Array,
    f_n: Array,
    mat_ni: Array,
    spec: ImuErrorSpec,
) -> Array:
    """Continuous-time F (15x15) of the error model, evaluated on the nominal trajectory.

    Blocks as in PSINS (Yan Gongmin): Maa = -(w_in x), Mav, Map = M1 + M2, Mva = (f^n x),
    Mvv = (V x) Mav - ((w_Ie + w_in) x), Mvp = (V x)(2 M1 + M2) + gravity gradient,
    Mpv, Mpp; biases as first-order Gauss-Markov.
    """
    rm, rn = earth.radii(lat)
    return system_matrix_kernel(
        lat,
        rm + h,
        rn + h,
        earth.gravity(lat, h),
        float(vel_n[0]),
        float(vel_n[1]),
        float(vel_n[2]),
        float(f_n[0]),
        float(f_n[1]),
        float(f_n[2]),
        np.ascontiguousarray(mat_ni, dtype=np.float64),
        -1.0 / spec.gyro_bias_tau,
        -1.0 / spec.accel_bias_tau,
    )


@kernel
def system_matrix_kernel(
    lat: float,
    rmh: float,
    rnh: float,
    g: float,
    ve: float,
    vn: float,
    vu: float,
    fx: float,
    fy: float,
    fz: float,
    mat_ni: Array,
    gb: float,
    ab: float,
) -> Array:
    """``system_matrix`` on scalars: R_M + h, R_N + h, gravity, V^n, f^n, C_i^n and the bias
    decay rates -1/tau (gyro, accelerometer)."""
    sl, cl = math.sin(lat), math.cos(lat)
    tl, secl = sl / cl, 1.0 / cl
    wie = OMEGA_IE
    wx, wy, wz = -vn / rmh, wie * cl + ve / rnh, wie * sl + ve * tl / rnh  # w_in
    ux, uy, uz = wx, wy + wie * cl, wz + wie * sl  # w_Ie + w_in
    F = np.zeros((N_STATES, N_STATES))
    # phi row
    F[0, 1], F[0, 2] = wz, -wy
    F[1, 0], F[1, 2] = -wz, wx
    F[2, 0], F[2, 1] = wy, -wx
    F[0, 4] = -1.0 / rmh
    F[1, 3] = 1.0 / rnh
    F[2, 3] = tl / rnh
    rmh2, rnh2 = rmh * rmh, rnh * rnh
    F[0, 8] = vn / rmh2
    F[1, 6] = -wie * sl
    F[1, 8] = -ve / rnh2
    F[2, 6] = wie * cl + ve * secl * secl / rnh
    F[2, 8] = -ve * tl / rnh2
    F[0:3, 9:12] = -mat_ni
    # dV row
    F[3, 1], F[3, 2] = -fz, fy
    F[4, 0], F[4, 2] = fz, -fx
    F[5, 0], F[5, 1] = -fy, fx
    Mav = F[0:3, 3:6].copy()
    sv = _skew3(ve, vn, vu)
    F[3:6, 3:6] = sv @ Mav - _skew3(ux, uy, uz)
    M = np.zeros((3, 3))  # 2 M1 + M2
    M[0, 2] = vn / rmh2
    M[1, 0] = -2.0 * wie * sl
    M[1, 2] = -ve / rnh2
    M[2, 0] = 2.0 * wie * cl + ve * secl * secl / rnh
    M[2, 2] = -ve * tl / rnh2
    F[3:6, 6:9] = sv @ M
    F[5, 8] += 2.0 * g / math.sqrt(rmh * rnh)
    F[3:6, 12:15] = mat_ni
    # position row
    F[6, 4] = 1.0 / rmh
    F[7, 3] = secl / rnh
    F[8, 5] = 1.0
    F[6, 8] = -vn / rmh2
    F[7, 6] = ve * secl * tl / rnh
    F[7, 8] = -ve * secl / rnh2
    for i in range(9, 12):
        F[i, i] = gb
    for i in range(12, 15):
        F[i, i] = ab
    return F


@kernel
def propagate_covariance(
    P: Array,
    lat: float,
    rmh: float,
    rnh: float,
    g: float,
    vel_n: tuple[float, float, float],
    f_n: tuple[float, float, float],
    mat_ni: Array,
    decay: tuple[float, float],
    Qc: Array,
    dt: float,
) -> tuple[Array, Array, Array]:
    """P over ``dt`` on the nominal trajectory (``system_matrix_kernel``, ``discretize_series``,
    ``kalman.predict``); returns P, F and Phi. ``decay``: -1/tau of the gyro and accelerometer
    biases."""
    F = system_matrix_kernel(
        lat, rmh, rnh, g, vel_n[0], vel_n[1], vel_n[2], f_n[0], f_n[1], f_n[2], mat_ni,
        decay[0], decay[1],
    )  # fmt: skip
    Phi, Qd = discretize_series(F, Qc, dt)
    return kalman.predict(P, Phi, Qd), F, Phi


@kernel
def propagate_augmented(P: Array, Pc: Array, Phi: Array, g: Array, q: Array) -> Array:
    """P of the 15 SINS error states plus m uncoupled first-order Gauss-Markov states over
    one interval, in closed form: the 15x15 block ``Pc`` (propagated already), the cross
    block Phi P_xa diag(g), and the augmented block g_i g_j P_ij + diag(q), with
    g = exp(-dt / tau) and q = sigma^2 (1 - g^2) (exact for Gauss-Markov states).
    O(15^2 m + m^2) instead of O((15 + m)^3)."""
    n = P.shape[0]
    Pn = np.empty((n, n))
    Pn[:N_STATES, :N_STATES] = Pc
    X = Phi @ np.ascontiguousarray(P[:N_STATES, N_STATES:])
    for j in range(n - N_STATES):
        gj = g[j]
        for i in range(N_STATES):
            v = X[i, j] * gj
            Pn[i, N_STATES + j] = v
            Pn[N_STATES + j, i] = v
        for i in range(n - N_STATES):
            Pn[N_STATES + i, N_STATES + j] = P[N_STATES + i, N_STATES + j] * g[i] * gj
        Pn[N_STATES + j, N_STATES + j] += q[j]
    return Pn


@kernel
def _skew3(x: float, y: float, z: float) -> Array:
    m = np.zeros((3, 3))
    m[0, 1], m[0, 2] = -z, y
    m[1, 0], m[1, 2] = z, -x
    m[2, 0], m[2, 1] = -y, x
    return m


def noise_matrix(spec: ImuErrorSpec) -> Array:
    """Continuous-time process noise spectral density G Q G^T (15x15).

    White gyro and accelerometer noise are isotropic, so their rotation into n drops out.
    """
    q = np.zeros(N_STATES)
    q[PHI] = spec.gyro_arw**2
    q[DV] = spec.accel_vrw**2
    q[EPS] = 2.0 * spec.gyro_bias_sigma**2 / spec.gyro_bias_tau
    q[NAB] = 2.0 * spec.accel_bias_sigma**2 / spec.accel_bias_tau
    return np.diag(q)


def initial_covariance(
    spec: ImuErrorSpec,
    sigma_att: tuple[float, float, float],
    sigma_vel: float,
    sigma_pos_m: float,
    lat: float,
    h: float,
) -> Array:
    """Diagonal P0 from 1-sigma attitude (rad), velocity (m/s), position (m) and the spec."""
    rm, rn = earth.radii(lat)
    d = np.zeros(N_STATES)
    d[PHI] = np.square(sigma_att)
    d[DV] = sigma_vel**2
    d[6] = (sigma_pos_m / (rm + h)) ** 2
    d[7] = (sigma_pos_m / ((rn + h) * math.cos(lat))) ** 2
    d[8] = sigma_pos_m**2
    # the turn-on bias (repeatability) and the instability are both there at the start
    d[EPS] = spec.gyro_bias_init**2 + spec.gyro_bias_sigma**2
    d[NAB] = spec.accel_bias_init**2 + spec.accel_bias_sigma**2
    return np.diag(d)


def discretize_van_loan(F: Array, Qc: Array, dt: float) -> tuple[Array, Array]:
    """Exact discretisation of dx = F x dt + dw, E[dw dw^T] = Qc dt (Van Loan, 1978)."""
    n = F.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -F
    M[:n, n:] = Qc
    M[n:, n:] = F.T
    E = scipy.linalg.expm(M * dt)
    Phi = E[n:, n:].T
    Qd = Phi @ E[:n, n:]
    return Phi, 0.5 * (Qd + Qd.T)


@kernel
def discretize_series(F: Array, Qc: Array, dt: float) -> tuple[Array, Array]:
    """Second-order series: Phi = I + F dt + (F dt)^2/2, Qd to third order in dt.

    Accurate when ||F dt|| << 1 (the case for navigation errors over tens of milliseconds).
    """
    n = F.shape[0]
    Fdt = F * dt
    Phi = np.eye(n) + Fdt + 0.5 * (Fdt @ Fdt)
    q = np.diag(Qc)
    diagonal = np.count_nonzero(Qc) == np.count_nonzero(q)
    FQ = F * q.reshape((1, n)) if diagonal else F @ Qc  # diagonal Qc: cheaper products
    FQF = FQ @ F.T
    Qd = Qc * dt + (FQ + FQ.T) * (0.5 * dt * dt) + FQF * (dt**3 / 3.0)
    return Phi, Qd
