"""Vectorised 3-1-2 attitude algebra for trajectories (N samples at a time).

``mat_from_ypr`` is DESIGN §2's mat_FB = Rz(yaw) Rx(pitch) Ry(roll); ``body_rate`` and
``body_rate_dot`` give omega (and its derivative) of the body relative to its parent,
resolved in the body, from the angles and their first two time derivatives.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def rot_x(a: Array) -> Array:
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([o, z, z, z, c, -s, z, s, c], axis=-1).reshape((*a.shape, 3, 3))


def rot_y(a: Array) -> Array:
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([c, z, s, z, o, z, -s, z, c], axis=-1).reshape((*a.shape, 3, 3))


def rot_z(a: Array) -> Array:
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([c, -s, z, s, c, z, z, z, o], axis=-1).reshape((*a.shape, 3, 3))


def mat_from_ypr(ypr: Array) -> Array:
    """(..., 3) yaw, pitch, roll (rad) -> (..., 3, 3) mat = Rz(yaw) Rx(pitch) Ry(roll)."""
    ypr = np.asarray(ypr, dtype=float)
    return rot_z(ypr[..., 0]) @ rot_x(ypr[..., 1]) @ rot_y(ypr[..., 2])


def ypr_from_mat(mat: Array) -> Array:
    """Inverse of ``mat_from_ypr`` (pitch in [-90, 90] deg)."""
    m = np.asarray(mat, dtype=float)
    pitch = np.arcsin(np.clip(m[..., 2, 1], -1.0, 1.0))
    yaw = np.arctan2(-m[..., 0, 1], m[..., 1, 1])
    roll = np.arctan2(-m[..., 2, 0], m[..., 2, 2])
    return np.stack([yaw, pitch, roll], axis=-1)


def tilt_ypr(axis: Array, yaw: float) -> Array:
    """Angles of the frame with the given yaw whose z axis is ``axis`` (unit, (..., 3))."""
    v = np.asarray(axis, dtype=float)
    c, s = np.cos(-yaw), np.sin(-yaw)
    vx = c * v[..., 0] - s * v[..., 1]
    vy = s * v[..., 0] + c * v[..., 1]
    roll = np.arcsin(np.clip(vx, -1.0, 1.0))
    pitch = np.arctan2(-vy, v[..., 2])
    return np.stack([np.full_like(roll, yaw), pitch, roll], axis=-1)


def body_rate(ypr: Array, ypr_d: Array) -> Array:
    """omega of mat_from_ypr(ypr(t)) in the body frame (mat^T dmat/dt = [omega x])."""
    _, th, ph = ypr[..., 0], ypr[..., 1], ypr[..., 2]
    dps, dth, dph = ypr_d[..., 0], ypr_d[..., 1], ypr_d[..., 2]
    sth, cth, sph, cph = np.sin(th), np.cos(th), np.sin(ph), np.cos(ph)
    return np.stack(
        [cph * dth - sph * cth * dps, dph + sth * dps, sph * dth + cph * cth * dps], axis=-1
    )


def body_rate_dot(ypr: Array, ypr_d: Array, ypr_dd: Array) -> Array:
    """Time derivative of ``body_rate``."""
    th, ph = ypr[..., 1], ypr[..., 2]
    dps, dth, dph = ypr_d[..., 0], ypr_d[..., 1], ypr_d[..., 2]
    aps, ath, aph = ypr_dd[..., 0], ypr_dd[..., 1], ypr_dd[..., 2]
    sth, cth, sph, cph = np.sin(th), np.cos(th), np.sin(ph), np.cos(ph)
    w1 = (
        -sph * dph * dth
        + cph * ath
        - (cph * dph * cth * dps - sph * sth * dth * dps + sph * cth * aps)
    )
    w2 = aph + cth * dth * dps + sth * aps
    w3 = (
        cph * dph * dth
        + sph * ath
        + (-sph * dph * cth * dps - cph * sth * dth * dps + cph * cth * aps)
    )
    return np.stack([w1, w2, w3], axis=-1)


def rotvec_to_mat(phi: Array) -> Array:
    """Rodrigues: (..., 3) rotation vectors to (..., 3, 3) matrices."""
    phi = np.asarray(phi, dtype=float)
    a = np.linalg.norm(phi, axis=-1)[..., None, None]
    k = skew(phi)
    small = a < 1e-8
    a_safe = np.where(small, 1.0, a)
    s = np.where(small, 1.0 - a * a / 6.0, np.sin(a_safe) / a_safe)
    c = np.where(small, 0.5 - a * a / 24.0, (1.0 - np.cos(a_safe)) / (a_safe * a_safe))
    eye = np.broadcast_to(np.eye(3), k.shape)
    return np.asarray(eye + s * k + c * (k @ k), dtype=float)


def mat_to_rotvec(m: Array) -> Array:
    """Rotation vector of a rotation matrix (angles below pi)."""
    m = np.asarray(m, dtype=float)
    tr = np.clip((np.trace(m, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    ang = np.arccos(tr)
    v = np.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]],
        axis=-1,
    )
    sa = np.sin(ang)
    scale = np.where(sa < 1e-9, 0.5, ang / (2.0 * np.where(sa < 1e-9, 1.0, sa)))
    return np.asarray(v * scale[..., None], dtype=float)


def skew(v: Array) -> Array:
    v = np.asarray(v, dtype=float)
    z = np.zeros_like(v[..., 0])
    return np.stack(
        [z, -v[..., 2], v[..., 1], v[..., 2], z, -v[..., 0], -v[..., 1], v[..., 0], z], axis=-1
    ).reshape((*v.shape[:-1], 3, 3))
