"""Compile (or load from numba's cache) every kernel of ``fusion`` before it is needed.

``fusion.jit`` marks the kernels; this module sits above them and calls each once with the
argument types the navigators pass (float64 scalars, tuples of float64, C-contiguous float64
arrays), so no sample waits for the compiler: a fresh checkout compiles in 12-17 s here,
later starts load the cache in well under a second. ``python -m fusion.warmup`` runs it
(set-up, the Docker image and CI do); the service runs it before it opens its sensors.
"""

from __future__ import annotations

import time

import numpy as np

from fusion import (
    cabin_estimate,
    error_model,
    ins_filter,
    kalman,
    measurements,
    rotation,
    stewart,
    stewart_imu,
    stewart_output,
    strapdown,
    ts_measurements,
    ts_timing,
)
from fusion.jit import COMPILED


def warm_up() -> float:
    """Call every kernel once with the navigators' types; return the seconds it took."""
    t0 = time.perf_counter()
    z3, q = (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)
    terms = (6.4e6, 6.4e6, 9.8, 0.4, 0.4, 0.9, 7.3e-5)
    nav = (0.4, 1.8, 1e3, 0.0, 0.0, 0.0)
    strapdown.step_kernel(nav, q, z3, z3, z3, z3, z3, z3, 0.005, terms)
    eye3 = np.eye(3)
    F = error_model.system_matrix_kernel(
        0.4, 6.4e6, 6.4e6, 9.8, 0.0, 0.0, 0.0, 0.0, 0.0, 9.8, eye3, -1e-4, -1e-4
    )
    P = np.eye(error_model.N_STATES)
    Phi, Qd = error_model.discretize_series(F, P * 1e-9, 0.05)
    P = kalman.predict(P, Phi, Qd)
    v3 = (0.0, 0.0, 0.0)
    error_model.propagate_covariance(
        P, 0.4, 6.4e6, 6.4e6, 9.8, v3, v3, eye3, (-1e-4, -1e-4), Qd, 0.05
    )
    Pa = np.eye(error_model.N_STATES + 3)
    error_model.propagate_augmented(Pa, P, Phi, np.ones(3), np.zeros(3))
    H, R = np.zeros((3, error_model.N_STATES)), np.eye(3)
    H, PHt, S, _ = kalman.innovation(P, H, R, np.zeros(3), F, 0.1)
    kalman.joseph(P, PHt, S, H, R, np.zeros(3))
    stewart_imu.body_attitude_sigmas_deg(P, eye3, eye3)
    ins_filter.position_sigmas(P, 6.4e6, 6.4e6)
    ins_filter.block_nis(S, np.zeros(3), np.array([[0, 3]], dtype=np.int64))
    r3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    rotation.quat_mult_t(q, q)
    rotation.quat_rotate_small_t(z3, q)
    rotation.mat_from_quat_t(q)
    rotation.mat_from_quat_scaled_t(q, 2.0)
    rotation.quat_from_mat_t(r3)
    rotation.ypr_from_mat_t(r3)
    cabin_estimate.rotate(q, z3)
    cabin_estimate.cabin_point(q, q, q, z3, z3, z3, z3)
    stewart_output.body_pose(q, z3, z3, r3, r3, z3, z3, False, r3)
    sp = stewart.StewartParams()  # read-only joint arrays, as the navigators pass them
    home = np.array(sp.home_s_in_base)
    legs = stewart.leg_lengths(sp.b, sp.p, home, eye3) + 1e-3  # off home: Newton steps
    stewart.newton_kernel(sp.b, sp.p, legs, home, eye3, 1e-11, 2)
    a2 = np.zeros((2, 3))
    measurements.velocity_rows(eye3, np.zeros(3), 0.4, np.zeros(3), np.zeros(3), 0.0, 0.0)
    measurements.antenna_rows(a2, a2, a2 + 0.01, eye3, eye3, np.zeros(3), eye3, 2, 0.01)
    p3 = np.array([100.0, 50.0, 20.0])
    ts_measurements.polar(100.0, 50.0, 20.0)
    noise = (1e-12, 1e-8, 1.0, 1e-3, 0.0)
    meas = (0.1, 1.2, 110.0)
    ts_measurements.ts_rows(
        p3,
        eye3,
        eye3,
        p3,
        p3 * 0.0,
        eye3,
        p3 * 0.5,
        eye3,
        meas,
        p3,
        eye3,
        noise,
        True,
        True,
        27,
        20,
    )
    y = np.linspace(-1e-3, 1e-3, 8)
    ts_timing.fit_window(y, y + 0.1, y * 0.0 + 1e-6, 0.3, 0.02, 2.5)
    prior = np.array([1.0, 1.0, 1.0])
    ts_timing.fit_memory(y, y + 0.1, y, y * 0.0 + 1e-6, np.eye(3), np.zeros(3), prior, 2.5)
    ts_timing.fit_memory(y, y + 0.1, y, y * 0.0 + 1e-6, np.eye(2), np.zeros(2), prior[:2], 2.5)
    return time.perf_counter() - t0


if __name__ == "__main__":
    print(f"fusion kernels ready in {warm_up():.1f} s (compiled: {COMPILED})")
