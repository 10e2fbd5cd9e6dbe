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
from fusion.rotation import (
    Rows,
    mat_from_quat_scaled_t,
    mat_from_rotvec,
    mat_mul_t,
    mat_vec_t,
    quat_from_mat_t,
    rotvec_from_mat,
    rows,
    ypr_from_mat_t,
)
from fusion.strapdown import Strapdown
from fusion.types import Vec3

Array = NDArray[np.float64]
Quat = tuple[float, float, float, float]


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
    rot = rows(mat_from_rotvec(-blend.att)) if active else _IDENTITY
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


@kernel
def body_pose(
    q_ni: Quat,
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
    w, x, y, z = q_ni
    mat_Fi = mat_mul_t(
        mat_Fn_t, mat_from_quat_scaled_t(q_ni, 2.0 / (w * w + x * x + y * y + z * z))
    )
    px, py, pz = pos_imu_F
    ax, ay, az = mat_vec_t(mat_Fi, origin_t)
    pos = (px + ax - blend_pos[0], py + ay - blend_pos[1], pz + az - blend_pos[2])
    vel = mat_vec_t(mat_Fn_t, vel_n)
    m = mat_mul_t(mat_Fi, si_T_t)  # mat_Fs = mat_Fi mat_si^T
    if blending:
        m = mat_mul_t(blend_rot, m)
    yaw, pitch, roll = ypr_from_mat_t(m)
    deg = (math.degrees(yaw), math.degrees(pitch), math.degrees(roll))
    return pos, vel, quat_from_mat_t(m), deg


def t3(v: Array) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))
