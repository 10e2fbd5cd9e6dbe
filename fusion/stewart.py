"""The kinematic chain cabin -> A-B rotator -> Stewart base -> Stewart platform s.

Frames: c (cabin body), ``base`` (the Stewart base, fixed to the A-B rotator's moving part)
and s (the moving platform). The A-B rotator turns about the cabin x axis by A, then about
the rotated y axis by B, at a pivot given in c:
``mat_c_base = Rx(A) @ Ry(B)``, ``pos_c_base = pivot_c + mat_c_base @ base_offset``.
Leg i runs from base joint ``b_i`` (base frame) to platform joint ``p_i`` (s frame):
``l_i = |pos_base_s + mat_base_s @ p_i - b_i|``.

Errors: a pose error is (dpos, phi) with ``pos_true = pos + dpos`` and
``mat_true = exp(phi x) @ mat`` (phi resolved in the pose's parent frame); covariances are
6x6 in that order. Forward kinematics is Newton-Raphson on (dpos, phi) with the analytic
Jacobian row ``[u_i, (mat p_i) x u_i]`` (u_i the unit leg vector in base).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fusion.jit import kernel
from fusion.rotation import rot_x, rot_y

Array = NDArray[np.float64]


def _skew(v: Array) -> Array:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


@kernel
def rot_exp(phi: Array) -> Array:
    """Rotation matrix of a rotation vector (Rodrigues)."""
    a = math.sqrt(float(np.sum(phi * phi)))
    k = np.zeros((3, 3))
    k[0, 1], k[0, 2] = -phi[2], phi[1]
    k[1, 0], k[1, 2] = phi[2], -phi[0]
    k[2, 0], k[2, 1] = -phi[1], phi[0]
    if a < 1e-8:
        return np.eye(3) + k + 0.5 * (k @ k)
    return np.eye(3) + math.sin(a) / a * k + (1.0 - math.cos(a)) / (a * a) * (k @ k)


def inclination_rad(mat: Array) -> float:
    """Angle between a frame's z axis and its parent's z axis."""
    return math.acos(max(-1.0, min(1.0, float(mat[2, 2]))))


@dataclass(frozen=True)
class ABRotatorParams:
    """A about c's x axis, then B about the rotated y axis, at ``pivot_c``."""

    pivot_c: tuple[float, float, float] = (0.0, 0.0, -1.0)
    base_offset: tuple[float, float, float] = (0.0, 0.0, -0.5)
    a_limit_rad: float = math.radians(40.0)
    b_limit_rad: float = math.radians(40.0)


def _ring(radius: float, angles_deg: tuple[float, ...]) -> tuple[tuple[float, float, float], ...]:
    return tuple(
        (radius * math.cos(math.radians(a)), radius * math.sin(math.radians(a)), 0.0)
        for a in angles_deg
    )


@dataclass(frozen=True)
class StewartParams:
    """Joint coordinates (base joints in base, platform joints in s), limits, home pose."""

    base_joints: tuple[tuple[float, float, float], ...] = field(
        default_factory=lambda: _ring(2.5, (15.0, 105.0, 135.0, 225.0, 255.0, 345.0))
    )
    platform_joints: tuple[tuple[float, float, float], ...] = field(
        default_factory=lambda: _ring(1.5, (45.0, 75.0, 165.0, 195.0, 285.0, 315.0))
    )
    home_s_in_base: tuple[float, float, float] = (0.0, 0.0, -2.1803)
    leg_min_m: float = 2.0
    leg_max_m: float = 3.2
    max_inclination_rad: float = math.radians(30.0)
    max_condition: float = 1e4

    @functools.cached_property
    def b(self) -> Array:
        """Base joints, 6x3 (read-only: built once)."""
        a = np.asarray(self.base_joints, dtype=float)
        a.flags.writeable = False
        return a

    @functools.cached_property
    def p(self) -> Array:
        """Platform joints, 6x3 (read-only: built once)."""
        a = np.asarray(self.platform_joints, dtype=float)
        a.flags.writeable = False
        return a


# ---------------------------------------------------------------------------------------------
# A-B rotator


def ab_transform(params: ABRotatorParams, a: float, b: float) -> tuple[Array, Array]:
    """(pos_c_base, mat_c_base) for rotator angles A, B (rad)."""
    mat = rot_x(a) @ rot_y(b)
    pos = np.asarray(params.pivot_c, dtype=float) + mat @ np.asarray(params.base_offset, float)
    return pos, mat


def ab_from_mat(mat_c_base: Array) -> tuple[float, float]:
    """The A, B angles of a base orientation Rx(A) Ry(B) (the rotator's inverse)."""
    b = math.asin(max(-1.0, min(1.0, float(mat_c_base[0, 2]))))
    a = math.atan2(float(mat_c_base[2, 1]), float(mat_c_base[1, 1]))
    return a, b


def ab_jacobian(params: ABRotatorParams, a: float, b: float, pos_c_point: Array) -> Array:
    """6x2 derivative of (dpos of a point rigidly below the rotator, psi) w.r.t. (A, B), in c.

    ``pos_c_point`` is the point's current position in c; psi the rotation (in c).
    """
    axis_a = np.array([1.0, 0.0, 0.0])
    axis_b = rot_x(a) @ np.array([0.0, 1.0, 0.0])
    arm = pos_c_point - np.asarray(params.pivot_c, dtype=float)
    jac = np.zeros((6, 2))
    jac[0:3, 0] = np.cross(axis_a, arm)
    jac[0:3, 1] = np.cross(axis_b, arm)
    jac[3:6, 0] = axis_a
    jac[3:6, 1] = axis_b
    return jac


# ---------------------------------------------------------------------------------------------
# Stewart inverse and forward kinematics


def inverse_kinematics(params: StewartParams, pos_base_s: Array, mat_base_s: Array) -> Array:
    """The six leg lengths (m) of a platform pose in the base frame."""
    return leg_lengths(params.b, params.p, _f64(pos_base_s), _f64(mat_base_s))


def _f64(a: Array) -> Array:
    return np.ascontiguousarray(a, dtype=np.float64)


@kernel
def leg_lengths(b: Array, p: Array, pos: Array, mat: Array) -> Array:
    """``inverse_kinematics`` on the joint arrays (base joints ``b``, platform joints ``p``)."""
    legs = pos.reshape((1, 3)) + p @ mat.T - b
    out: Array = np.sqrt((legs * legs).sum(axis=1))
    return out


@kernel
def leg_jacobian_kernel(b: Array, p: Array, pos: Array, mat: Array) -> Array:
    """6x6 d(legs)/d(dpos, phi) at a pose (rows [u_i, (mat p_i) x u_i]), on the joint arrays."""
    arm = p @ mat.T
    legs = pos.reshape((1, 3)) + arm - b
    u = legs / np.sqrt((legs * legs).sum(axis=1)).reshape((-1, 1))
    jac = np.empty((6, 6))
    jac[:, 0:3] = u
    # arm x u, row by row
    a0, a1, a2 = arm[:, 0], arm[:, 1], arm[:, 2]
    u0, u1, u2 = u[:, 0], u[:, 1], u[:, 2]
    jac[:, 3] = a1 * u2 - a2 * u1
    jac[:, 4] = a2 * u0 - a0 * u2
    jac[:, 5] = a0 * u1 - a1 * u0
    return jac


@dataclass(frozen=True)
class FkResult:
    """A forward-kinematics solution: pose of s in base, its covariance and how it went."""

    pos_base_s: Array
    mat_base_s: Array
    cov: Array
    iterations: int
    residual_m: float
    condition: float
    ok: bool
    reason: str = ""


def _check_pose(params: StewartParams, pos: Array, mat: Array, cond: float) -> str:
    home = np.asarray(params.home_s_in_base, dtype=float)
    if float(np.dot(pos, home)) <= 0.0:
        return "wrong assembly mode (platform on the far side of the base)"
    if inclination_rad(mat) > params.max_inclination_rad * 1.5 + math.radians(5.0):
        return "wrong assembly mode (inclination out of the workspace)"
    if not math.isfinite(cond) or cond > params.max_condition:
        return "near-singular pose"
    return ""


def forward_kinematics(
    params: StewartParams,
    legs_m: Array,
    warm_pos: Array | None = None,
    warm_mat: Array | None = None,
    tol_m: float = 1e-11,
    max_iter: int = 20,
    leg_sigma_m: float = 1e-3,
) -> FkResult:
    """Platform pose from the six leg lengths by Newton-Raphson, warm-started.

    Without a warm start (or when the warm start leads to a rejected pose) it starts from
    home. The result is refused (``ok`` False, never raised) for legs outside their limits,
    no convergence, a near-singular Jacobian, or a pose in the wrong assembly mode.
    """
    legs = np.asarray(legs_m, dtype=float)
    home_pos = np.asarray(params.home_s_in_base, dtype=float)
    bad = FkResult(home_pos, np.eye(3), np.full((6, 6), np.nan), 0, math.inf, math.inf, False)
    if legs.shape != (6,) or not np.all(np.isfinite(legs)):
        return _replace(bad, reason="legs not six finite numbers")
    if np.any(legs < params.leg_min_m - 1e-6) or np.any(legs > params.leg_max_m + 1e-6):
        return _replace(bad, reason="leg length out of its stroke")
    starts: list[tuple[Array, Array]] = []
    if warm_pos is not None and warm_mat is not None:
        starts.append((np.asarray(warm_pos, float), np.asarray(warm_mat, float)))
    starts.append((home_pos, np.eye(3)))
    last = bad
    for pos0, mat0 in starts:
        res = _newton(params, legs, pos0, mat0, tol_m, max_iter)
        if res is None:
            last = _replace(bad, reason="no convergence")
            continue
        pos, mat, it, resid, jac = res
        cond = float(np.linalg.cond(jac))
        reason = _check_pose(params, pos, mat, cond)
        if reason:
            last = FkResult(pos, mat, bad.cov, it, resid, cond, False, reason)
            continue
        jinv = np.linalg.inv(jac)
        cov = leg_sigma_m**2 * (jinv @ jinv.T)
        return FkResult(pos, mat, cov, it, resid, cond, True)
    return last


def _replace(r: FkResult, reason: str) -> FkResult:
    return FkResult(
        r.pos_base_s, r.mat_base_s, r.cov, r.iterations, r.residual_m, r.condition, r.ok, reason
    )


def _newton(
    params: StewartParams, legs: Array, pos: Array, mat: Array, tol: float, max_iter: int
) -> tuple[Array, Array, int, float, Array] | None:
    ok, pos, mat, it, resid, jac = newton_kernel(
        params.b, params.p, _f64(legs), _f64(pos), _f64(mat), tol, max_iter
    )
    return (pos, mat, it, resid, jac) if ok else None


@kernel
def newton_kernel(
    b: Array, p: Array, legs: Array, pos: Array, mat: Array, tol: float, max_iter: int
) -> tuple[bool, Array, Array, int, float, Array]:
    """Newton-Raphson on the leg lengths from (``pos``, ``mat``): (converged, pose,
    iterations, largest leg residual, Jacobian at the solution)."""
    pos = pos.copy()
    mat = mat.copy()
    jac = np.zeros((6, 6))
    resid = math.inf
    for it in range(max_iter + 1):
        f = leg_lengths(b, p, pos, mat) - legs
        resid = np.max(np.abs(f))
        jac = leg_jacobian_kernel(b, p, pos, mat)
        if resid < tol:
            return True, pos, mat, it, resid, jac
        if it == max_iter:
            break
        if not np.all(np.isfinite(jac)) or abs(np.linalg.det(jac)) < 1e-300:
            return False, pos, mat, it, resid, jac
        dx = np.linalg.solve(jac, -f)
        step = np.sqrt(np.sum(dx * dx))
        if not math.isfinite(step):
            return False, pos, mat, it, resid, jac
        if step > 0.5:  # damp wild steps far from the solution
            dx *= 0.5 / step
        pos = pos + dx[0:3]
        mat = rot_exp(np.ascontiguousarray(dx[3:6])) @ mat
        u, _, vt = np.linalg.svd(mat)  # keep it orthonormal
        mat = u @ vt
    return False, pos, mat, max_iter, resid, jac


# ---------------------------------------------------------------------------------------------
# The whole chain


@dataclass(frozen=True)
class ChainPose:
    """The Stewart pose in F from the chain, with its 6x6 covariance (dpos_F, phi_F)."""

    pos_F: Array
    mat_Fs: Array
    cov: Array
    pos_c_s: Array
    mat_cs: Array
    fk: FkResult


def chain_pose(
    ab: ABRotatorParams,
    stewart: StewartParams,
    pos_F_c: Array,
    mat_Fc: Array,
    ab_rad: tuple[float, float],
    legs_m: Array,
    cov_cabin: Array | None = None,
    ab_sigma_rad: float = math.radians(0.4 / 3600.0),
    leg_sigma_m: float = 1e-3,
    warm: FkResult | None = None,
) -> ChainPose | None:
    """cabin pose o A-B rotator o Stewart forward kinematics, with propagated covariance.

    ``cov_cabin`` is the cabin pose's 6x6 covariance (dpos_F, phi_F); None means exact.
    Returns None when the forward kinematics refuses the legs.
    """
    fk = forward_kinematics(
        stewart,
        np.asarray(legs_m, dtype=float),
        None if warm is None else warm.pos_base_s,
        None if warm is None else warm.mat_base_s,
        leg_sigma_m=leg_sigma_m,
    )
    if not fk.ok:
        return None
    a, b = ab_rad
    pos_c_base, mat_c_base = ab_transform(ab, a, b)
    pos_cs = pos_c_base + mat_c_base @ fk.pos_base_s
    mat_cs = mat_c_base @ fk.mat_base_s
    pos_F = pos_F_c + mat_Fc @ pos_cs
    mat_Fs = mat_Fc @ mat_cs
    # internal error (dpos_c, psi_c) from the rotator angles and the Stewart pose
    j_ab = ab_jacobian(ab, a, b, pos_cs)
    cov_int = ab_sigma_rad**2 * (j_ab @ j_ab.T)
    rot6_c_base = np.zeros((6, 6))
    rot6_c_base[0:3, 0:3] = mat_c_base
    rot6_c_base[3:6, 3:6] = mat_c_base
    cov_int += rot6_c_base @ fk.cov @ rot6_c_base.T
    rot6 = np.zeros((6, 6))
    rot6[0:3, 0:3] = mat_Fc
    rot6[3:6, 3:6] = mat_Fc
    cov = rot6 @ cov_int @ rot6.T
    if cov_cabin is not None:
        g = np.eye(6)
        g[0:3, 3:6] = -_skew(mat_Fc @ pos_cs)
        cov = cov + g @ cov_cabin @ g.T
    return ChainPose(pos_F, mat_Fs, 0.5 * (cov + cov.T), pos_cs, mat_cs, fk)


def legs_for_pose(
    ab: ABRotatorParams,
    stewart: StewartParams,
    pos_F_c: Array,
    mat_Fc: Array,
    ab_rad: tuple[float, float],
    pos_F_s: Array,
    mat_Fs: Array,
) -> Array:
    """The leg lengths that put the platform at a pose in F (for a simulator or a planner)."""
    pos_c_base, mat_c_base = ab_transform(ab, *ab_rad)
    pos_c_s = mat_Fc.T @ (pos_F_s - pos_F_c)
    mat_cs = mat_Fc.T @ mat_Fs
    pos_base_s = mat_c_base.T @ (pos_c_s - pos_c_base)
    mat_base_s = mat_c_base.T @ mat_cs
    return inverse_kinematics(stewart, pos_base_s, mat_base_s)
