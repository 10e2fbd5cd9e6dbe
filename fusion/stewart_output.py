"""The Stewart navigator's published pose: the filter's body pose less the blend, in scalar code.

For ``blend_window_s`` after any change of aiding the filter's corrections reach the published
pose smoothly: ``PoseBlend`` holds the part of the corrections not yet published (position in
F, attitude as a rotation vector in F) and lets it decay with ``blend_tau_s``;
``published_pose`` is the pose of the body origin from the nominal state less that part, at
output rate (50 Hz), in scalar code compiled by ``fusion.jit``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from fusion.earth import FastFrame
from fusion.jit import kernel
from fusion.rotation import mat_from_rotvec, rotvec_from_mat
from fusion.strapdown import Strapdown
from fusion.types import Vec3

Array = NDArray[np.float64]
Quat = tuple[float, float, float, float]
Rows = tuple[Vec3, Vec3, Vec3]


class PoseBlend:
    """The filter's corrections not yet in the published pose (zero when not blending)."""

    def __init__(self, window_s: float, tau_s: float) -> None:
        self.window_s = window_s
        self.tau_s = tau_s
        self.until = -math.inf  # corrections applied before this are blended
        self.pos = np.zeros(3)
        self.att = np.zeros(3)
        self.active = False

    def start(self, t: float) -> None:
        """Blend the corrections of the next ``window_s`` after ``t``."""
        self.until = max(self.until, t + self.window_s)

    def add(self, before: tuple[Array, Array, Array], after: tuple[Array, Array, Array]) -> None:
        """Hold back one correction: the (pos_F, mat_Fs, vel_F) of the body before and after."""
        self.active = True
        self.pos += after[0] - before[0]
        self.att += rotvec_from_mat(after[1] @ before[1].T)

    def decay(self, dt: float) -> None:
        """Let ``dt`` seconds of the held corrections through."""
        if not self.active:
            return
        k = math.exp(-dt / self.tau_s)
        self.pos *= k
        self.att *= k
        bp, ba = self.pos.tolist(), self.att.tolist()
        if max(abs(bp[0]), abs(bp[1]), abs(bp[2])) < 1e-7 and (
            max(abs(ba[0]), abs(ba[1]), abs(ba[2])) < 1e-9
        ):
            self.zero()
            self.active = False

    def zero(self) -> None:
        self.pos[:] = 0.0
        self.att[:] = 0.0


def published_pose(
    sd: Strapdown,
    frame: FastFrame,
    mat_Fn_t: Rows,
    si_T_t: Rows,
    origin_t: Vec3,
    blend: PoseBlend,
) -> tuple[Vec3, Vec3, Quat, Vec3]:
    """(pos_F, vel_F, quat_Fs, yaw-pitch-roll in degrees) of the body origin ``origin_t`` (in
    the sensor frame) from the nominal state ``sd``, less ``blend``; ``mat_Fn_t`` is mat_Fn
    at ``sd``'s position and ``si_T_t`` mat_si^T, both as rows."""
    bp = blend.pos.tolist()
    active = blend.active
    rot = _rows_of(mat_from_rotvec(-blend.att)) if active else _IDENTITY
    return body_pose(
        sd.q,
        frame.geodetic_to_F_t(sd.lat, sd.lon, sd.h),
        (sd.ve, sd.vn, sd.vu),
        mat_Fn_t,
        si_T_t,
        origin_t,
        (bp[0], bp[1], bp[2]),
        active,
        rot,
    )


_IDENTITY: Rows = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def _rows_of(m: Array) -> Rows:
    (a, b, c), (d, e, f), (g, h, i) = m.tolist()
    return ((a, b, c), (d, e, f), (g, h, i))


@kernel
def body_pose(
    q_nb: Quat,
    pos_imu_F: Vec3,
    vel_n: Vec3,
    mat_Fn_t: Rows,
    si_T_t: Rows,
    origin_t: Vec3,
    blend_pos: Vec3,
    blending: bool,
    blend_rot: Rows,
) -> tuple[Vec3, Vec3, Quat, Vec3]:
    """``published_pose`` on scalars: the IMU's position in F, V^n, the blend's position and
    (when ``blending``) the rotation that takes its attitude part back out."""
    (f00, f01, f02), (f10, f11, f12), (f20, f21, f22) = mat_Fn_t
    w, x, y, z = q_nb
    k = 2.0 / (w * w + x * x + y * y + z * z)
    n00, n01, n02 = 1.0 - k * (y * y + z * z), k * (x * y - w * z), k * (x * z + w * y)
    n10, n11, n12 = k * (x * y + w * z), 1.0 - k * (x * x + z * z), k * (y * z - w * x)
    n20, n21, n22 = k * (x * z - w * y), k * (y * z + w * x), 1.0 - k * (x * x + y * y)
    # mat_Fb = mat_Fn mat_nb
    b00 = f00 * n00 + f01 * n10 + f02 * n20
    b01 = f00 * n01 + f01 * n11 + f02 * n21
    b02 = f00 * n02 + f01 * n12 + f02 * n22
    b10 = f10 * n00 + f11 * n10 + f12 * n20
    b11 = f10 * n01 + f11 * n11 + f12 * n21
    b12 = f10 * n02 + f11 * n12 + f12 * n22
    b20 = f20 * n00 + f21 * n10 + f22 * n20
    b21 = f20 * n01 + f21 * n11 + f22 * n21
    b22 = f20 * n02 + f21 * n12 + f22 * n22
    px, py, pz = pos_imu_F
    ox, oy, oz = origin_t
    pos = (
        px + (b00 * ox + b01 * oy + b02 * oz) - blend_pos[0],
        py + (b10 * ox + b11 * oy + b12 * oz) - blend_pos[1],
        pz + (b20 * ox + b21 * oy + b22 * oz) - blend_pos[2],
    )
    ve, vn, vu = vel_n
    vel = (
        f00 * ve + f01 * vn + f02 * vu,
        f10 * ve + f11 * vn + f12 * vu,
        f20 * ve + f21 * vn + f22 * vu,
    )
    # mat_Fs = mat_Fb mat_si^T
    (s00, s01, s02), (s10, s11, s12), (s20, s21, s22) = si_T_t
    m00 = b00 * s00 + b01 * s10 + b02 * s20
    m01 = b00 * s01 + b01 * s11 + b02 * s21
    m02 = b00 * s02 + b01 * s12 + b02 * s22
    m10 = b10 * s00 + b11 * s10 + b12 * s20
    m11 = b10 * s01 + b11 * s11 + b12 * s21
    m12 = b10 * s02 + b11 * s12 + b12 * s22
    m20 = b20 * s00 + b21 * s10 + b22 * s20
    m21 = b20 * s01 + b21 * s11 + b22 * s21
    m22 = b20 * s02 + b21 * s12 + b22 * s22
    if blending:
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = blend_rot
        m00, m10, m20 = (
            r00 * m00 + r01 * m10 + r02 * m20,
            r10 * m00 + r11 * m10 + r12 * m20,
            r20 * m00 + r21 * m10 + r22 * m20,
        )
        m01, m11, m21 = (
            r00 * m01 + r01 * m11 + r02 * m21,
            r10 * m01 + r11 * m11 + r12 * m21,
            r20 * m01 + r21 * m11 + r22 * m21,
        )
        m02, m12, m22 = (
            r00 * m02 + r01 * m12 + r02 * m22,
            r10 * m02 + r11 * m12 + r12 * m22,
            r20 * m02 + r21 * m12 + r22 * m22,
        )
    q = quat_of(m00, m01, m02, m10, m11, m12, m20, m21, m22)
    # 3-1-2 angles as fusion.rotation.ypr_from_mat
    pitch = math.asin(max(-1.0, min(1.0, m21)))
    if math.hypot(m01, m11) > 1e-9:
        yaw = math.atan2(-m01, m11)
        roll = math.atan2(-m20, m22)
    else:
        yaw = math.atan2(m10, m00)
        roll = 0.0
    return pos, vel, q, (math.degrees(yaw), math.degrees(pitch), math.degrees(roll))


@kernel
def quat_of(
    m00: float,
    m01: float,
    m02: float,
    m10: float,
    m11: float,
    m12: float,
    m20: float,
    m21: float,
    m22: float,
) -> Quat:
    """fusion.rotation.quat_from_mat on scalars: Shepperd, unit, w >= 0."""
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


def rows(m: Array) -> Rows:
    return (t3(m[0]), t3(m[1]), t3(m[2]))


def t3(v: Array) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))
