"""Attitude algebra: quaternions (w, x, y, z), rotation matrices, rotation vectors, 3-1-2 angles.

A quaternion q_ab and the matrix mat_ab both take vectors in b to a: vec_a = q ⊗ vec_b ⊗ q*.
``mat_from_ypr(yaw, pitch, roll) = Rz(yaw) @ Rx(pitch) @ Ry(roll)`` (DESIGN §2). Functions
take and return numpy arrays; the ``*_t`` variants work on tuples of floats (a matrix as its
three rows, ``Rows``) for the per-sample code where a numpy call costs more than the
arithmetic. The ``*_t`` kernels are the one written-out copy of each product: the other
kernels of ``fusion`` call them (numba compiles them into the caller), and the numpy
functions here call them too where that keeps their arithmetic. numba's cache keys a kernel
on its own file only: after an edit of a kernel here, remove ``fusion/__pycache__/*.nb[ic]``
(or touch its callers' files), or a caller keeps its cached copy of the old one.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from fusion.jit import kernel

Array = NDArray[np.float64]
QuatT = tuple[float, float, float, float]
Vec3T = tuple[float, float, float]
Rows = tuple[Vec3T, Vec3T, Vec3T]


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
    return ypr_from_mat_t(rows(mat))


def rows(mat: Array) -> Rows:
    """A 3x3 matrix as the rows the ``*_t`` kernels take."""
    (a, b, c), (d, e, f), (g, h, i) = np.asarray(mat, dtype=np.float64).tolist()
    return ((a, b, c), (d, e, f), (g, h, i))


def quat_mult(p: Array, q: Array) -> Array:
    """Hamilton product p ⊗ q."""
    a = (float(p[0]), float(p[1]), float(p[2]), float(p[3]))
    b = (float(q[0]), float(q[1]), float(q[2]), float(q[3]))
    return np.array(quat_mult_t(a, b))


@kernel
def quat_mult_t(p: QuatT, q: QuatT) -> QuatT:
    """Hamilton product p ⊗ q on tuples."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return (
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    )


@kernel
def quat_unit_t(q: QuatT) -> QuatT:
    """q / |q| (the sign kept)."""
    w, x, y, z = q
    inv = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    return (w * inv, x * inv, y * inv, z * inv)


@kernel
def quat_rotate_small_t(phi: Vec3T, q: QuatT) -> QuatT:
    """q(φ) ⊗ q made unit, q(φ) = (1, φ/2): q turned by the small rotation vector φ (rad)
    of the frame on its left (the filter's attitude correction in n)."""
    return quat_unit_t(quat_mult_t((1.0, 0.5 * phi[0], 0.5 * phi[1], 0.5 * phi[2]), q))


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
    """The rotation matrix of any nonzero quaternion (scaled by 2 / |q|^2)."""
    w, x, y, z = (float(c) for c in q)
    return np.array(mat_from_quat_scaled_t((w, x, y, z), 2.0 / (w * w + x * x + y * y + z * z)))


@kernel
def mat_from_quat_t(q: QuatT) -> Rows:
    """The rows of the matrix of a unit quaternion (one kept unit, as the strapdown's)."""
    return mat_from_quat_scaled_t(q, 2.0)


@kernel
def mat_from_quat_scaled_t(q: QuatT, s: float) -> Rows:
    """The rows of the matrix of q with the scale ``s`` = 2 / |q|^2 (``s`` = 2 for a unit q:
    the same to rounding, one division less)."""
    w, x, y, z = q
    return (
        (1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)),
        (s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)),
        (s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)),
    )


@kernel
def mat_mul_t(a: Rows, b: Rows) -> Rows:
    """a @ b on rows."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = b
    return (
        (
            a00 * b00 + a01 * b10 + a02 * b20,
            a00 * b01 + a01 * b11 + a02 * b21,
            a00 * b02 + a01 * b12 + a02 * b22,
        ),
        (
            a10 * b00 + a11 * b10 + a12 * b20,
            a10 * b01 + a11 * b11 + a12 * b21,
            a10 * b02 + a11 * b12 + a12 * b22,
        ),
        (
            a20 * b00 + a21 * b10 + a22 * b20,
            a20 * b01 + a21 * b11 + a22 * b21,
            a20 * b02 + a21 * b12 + a22 * b22,
        ),
    )


@kernel
def mat_vec_t(a: Rows, v: Vec3T) -> Vec3T:
    """a @ v on rows."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    x, y, z = v
    return (
        a00 * x + a01 * y + a02 * z,
        a10 * x + a11 * y + a12 * z,
        a20 * x + a21 * y + a22 * z,
    )


def quat_from_mat(mat: Array) -> Array:
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's method)."""
    return np.array(quat_from_mat_t(rows(mat)))


@kernel
def quat_from_mat_t(m: Rows) -> QuatT:
    """``quat_from_mat`` on rows."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0.0:
        n = -n
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


@kernel
def ypr_from_mat_t(m: Rows) -> Vec3T:
    """``ypr_from_mat`` on rows (rad)."""
    (m00, m01, _), (m10, m11, _), (m20, m21, m22) = m
    pitch = math.asin(max(-1.0, min(1.0, m21)))
    if math.hypot(m01, m11) > 1e-9:
        yaw = math.atan2(-m01, m11)
        roll = math.atan2(-m20, m22)
    else:
        yaw = math.atan2(m10, m00)
        roll = 0.0
    return (yaw, pitch, roll)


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
