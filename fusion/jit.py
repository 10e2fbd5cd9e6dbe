"""Compilation of the hot numerical kernels with numba, when numba is there.

``kernel`` marks a function written in the subset of Python and numpy that numba compiles
(scalars, tuples, contiguous float arrays, ``@``). With numba installed it is compiled on
first call in nopython mode and cached beside its module (``__pycache__``), so a process
pays the compilation once per source change, not per start. Without numba, or with
``NUMBA_DISABLE_JIT=1`` in the environment (numba's own switch), the same source runs as
plain Python: slower, with the same results to rounding.

A kernel compiles once per argument-type signature. The callers pass float64 scalars,
tuples of float64 and C-contiguous float64 arrays only, and ``warm_up`` calls every kernel
once with those types: the service runs it before it opens its sensors, so no sample waits
for the compiler (a fresh checkout compiles in 12-17 s here, later starts load the cache in
well under one).

Each kernel keeps its Python original as ``.py_func`` (numba's attribute; set here too when
nothing is compiled), so tests can compare the two.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, TypeVar, cast

Fn = TypeVar("Fn", bound=Callable[..., Any])

_numba: Any
try:
    import numba as _numba
except ImportError:  # pragma: no cover - numba is a declared dependency
    _numba = None

COMPILED: bool = _numba is not None and not _numba.config.DISABLE_JIT


def kernel(fn: Fn) -> Fn:
    """Compile ``fn`` with ``numba.njit(cache=True)``, or return it unchanged."""
    if not COMPILED:
        setattr(fn, "py_func", fn)  # noqa: B010 - the attribute numba's dispatchers carry
        return fn
    return cast(Fn, _numba.njit(cache=True, nogil=True)(fn))


def warm_up() -> float:
    """Compile (or load from the cache) every kernel for the types the navigators use;
    returns the seconds it took. ``python -m fusion.jit`` runs it (set-up and CI do)."""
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
    )

    t0 = time.perf_counter()
    z3, q = (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)
    strapdown.biased_step_kernel(
        0.4, 1.8, 1e3, 0.0, 0.0, 0.0, q, z3, z3, z3, z3, z3, z3, 0.005,
        6.4e6, 6.4e6, 9.8, 0.4, 0.4, 0.9, 7.3e-5,
    )  # fmt: skip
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
    H, R = np.zeros((3, error_model.N_STATES)), np.eye(3)
    H, PHt, S, _ = kalman.innovation(P, H, R, np.zeros(3), F, 0.1)
    kalman.joseph(P, PHt, S, H, R, np.zeros(3))
    stewart_imu.body_attitude_sigmas_deg(P, eye3, eye3)
    ins_filter.position_sigmas(P, 6.4e6, 6.4e6)
    ins_filter.block_nis(S, np.zeros(3), np.array([[0, 3]], dtype=np.int64))
    r3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    rotation.quat_mult_t(q, q)
    rotation.mat_from_quat_t(q)
    cabin_estimate.rotate(q, z3)
    cabin_estimate.cabin_point(q, q, q, z3, z3, z3, z3)
    stewart_output.body_pose(q, z3, z3, r3, r3, z3, z3, False, r3)
    joints = np.array([[1.0, 0.1 * k, 0.0] for k in range(6)])
    joints.flags.writeable = False  # as StewartParams.b and .p
    legs = stewart.leg_lengths(joints, joints, np.array([0.0, 0.0, 1.0]), eye3)
    stewart.newton_kernel(joints, joints, legs, np.array([0.0, 0.0, 1.0]), eye3, 1e-11, 2)
    a2 = np.zeros((2, 3))
    measurements.velocity_rows(eye3, np.zeros(3), 0.4, np.zeros(3), np.zeros(3), 0.0, 0.0)
    measurements.antenna_rows(a2, a2, a2 + 0.01, eye3, eye3, np.zeros(3), eye3, 2, 0.01)
    return time.perf_counter() - t0


if __name__ == "__main__":
    print(f"fusion kernels ready in {warm_up():.1f} s (compiled: {COMPILED})")
