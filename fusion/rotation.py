"""Attitude algebra: quaternions (w, x, y, z), rotation matrices, rotation vectors, 3-1-2 angles.

A quaternion q_ab and the matrix mat_ab both take vectors in b to a: vec_a = q ⊗ vec_b ⊗ q*.
``mat_from_ypr(yaw, pitch, roll) = Rz(yaw) @ Rx(pitch) @ Ry(roll)`` (DESIGN §2). Functions
take and return numpy arrays; the ``*_t`` variants work on tuples of floats for the
per-sample code where a numpy call costs more than the arithmetic.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from fusion.jit import kernel

Array = NDArray[np.float64]
QuatT = tuple[float, float, float, float]
Vec3T = tuple[float, float, float]


def skew(v: Array | Vec3T) -> Array:
    """Cross-product matrix: skew(a) @ b == a x b."""
    x, y, z = float(v[0]), float(v[1]), float(v[2])
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def rot_x(a: float) -> Array:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> Array:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> Array:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def mat_from_ypr(yaw: float, pitch: float, roll: float) -> Array:
    """Rz(yaw) @ Rx(pitch) @ Ry(roll), angles in rad."""
    return rot_z(yaw) @ rot_x(pitch) @ rot_y(roll)


def ypr_from_mat(mat: Array) -> tuple[float, float, float]:
    """Inverse of ``mat_from_ypr``: yaw in (-pi, pi], pitch in [-pi/2, pi/2], roll in (-pi, pi].

    At pitch = +-90 deg only yaw -/+ roll is defined; roll is then set to 0.
    """
    m = np.asarray(mat, dtype=float)
    sp = max(-1.0, min(1.0, float(m[2, 1])))
    pitch = math.asin(sp)
    cp = math.hypot(float(m[0, 1]), float(m[1, 1]))
    if cp > 1e-9:
        yaw = math.atan2(-float(m[0, 1]), float(m[1, 1]))
        roll = math.atan2(-float(m[2, 0]), float(m[2, 2]))
    else:
        yaw = math.atan2(float(m[1, 0]), float(m[0, 0]))
        roll = 0.0
    return yaw, pitch, roll


def quat_mult(p: Array, q: Array) -> Array:
    """Hamilton product p ⊗ q."""
    a = (float(p[0]), float(p[1]), float(p[2]), float(p[3]))
    b = (float(q[0]), float(q[1]), float(q[2]), float(q[3]))
    return np.array(quat_mult_t(a, b))


@kernel
def quat_mult_t(p: QuatT, q: QuatT) -> QuatT:
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return (
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    )


def quat_normalize(q: Array) -> Array:
    q = np.asarray(q, dtype=float)
    n = float(np.linalg.norm(q))
    out = q / n
    return out if out[0] >= 0.0 else -out


def quat_from_rotvec(rv: Array | Vec3T) -> Array:
    return np.array(quat_from_rotvec_t((float(rv[0]), float(rv[1]), float(rv[2]))))


def quat_from_rotvec_t(rv: Vec3T) -> QuatT:
    x, y, z = rv
    a2 = x * x + y * y + z * z
    if a2 < 1e-12:
        # series to 4th order: cos(a/2), sin(a/2)/a
        c = 1.0 - a2 / 8.0 + a2 * a2 / 384.0
        s = 0.5 - a2 / 48.0 + a2 * a2 / 3840.0
    else:
        a = math.sqrt(a2)
        c = math.cos(0.5 * a)
        s = math.sin(0.5 * a) / a
    return (c, s * x, s * y, s * z)


def rotvec_from_quat(q: Array) -> Array:
    q = quat_normalize(q)
    v = q[1:]
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        return 2.0 * v
    angle = 2.0 * math.atan2(s, float(q[0]))
    return v * (angle / s)


def mat_from_quat(q: Array | QuatT) -> Array:
    w, x, y, z = (float(c) for c in q)
    n = w * w + x * x + y * y + z * z
    s = 2.0 / n
    return np.array(
        [
            [1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)],
            [s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)],
            [s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)],
        ]
    )


@kernel
def mat_from_quat_t(q: QuatT) -> tuple[Vec3T, Vec3T, Vec3T]:
    w, x, y, z = q
    return (
        (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)),
        (2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)),
        (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)),
    )


def quat_from_mat(mat: Array) -> Array:
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's method)."""
    m = np.asarray(mat, dtype=float)
    tr = float(m[0, 0] + m[1, 1] + m[2, 2])
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    return quat_normalize(np.array(q, dtype=float))


def mat_from_rotvec(rv: Array | Vec3T) -> Array:
    return mat_from_quat(quat_from_rotvec(rv))


def rotvec_from_mat(mat: Array) -> Array:
    return rotvec_from_quat(quat_from_mat(mat))


def quat_from_ypr(yaw: float, pitch: float, roll: float) -> Array:
    return quat_from_mat(mat_from_ypr(yaw, pitch, roll))


def ypr_from_quat(q: Array | QuatT) -> tuple[float, float, float]:
    return ypr_from_mat(mat_from_quat(q))


def orthonormalize(mat: Array) -> Array:
    """Nearest rotation matrix (SVD)."""
    u, _, vt = np.linalg.svd(np.asarray(mat, dtype=float))
    r: Array = u @ vt
    if np.linalg.det(r) < 0.0:
        u[:, -1] = -u[:, -1]
        r = u @ vt
    return r
