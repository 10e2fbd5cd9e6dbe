"""The cabin navigator's estimates: the cabin reference point from the IMU state.

``CabinState`` is the snapshot of one estimate time (``CabinNavigator._tick``);
``CabinPoseBuilder.estimate`` turns it into a ``NavEstimate`` in scalar code (the hot path),
``CabinPoseBuilder.pose`` does the same from a smoothed state in numpy. ``correlated_floors``
is the part of the published sigmas that the time-correlated GNSS error leaves after averaging
over the antennas in use.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np
from numpy.typing import NDArray

from fusion import earth
from fusion.alignment import sigma_ypr
from fusion.jit import kernel
from fusion.rotation import (
    QuatT,
    Vec3T,
    mat_from_quat,
    mat_from_quat_t,
    mat_vec_t,
    quat_from_mat,
    quat_mult_t,
    ypr_from_mat,
    ypr_from_mat_t,
)
from fusion.types import Mode, NavEstimate

Array = NDArray[np.float64]
DEG = math.pi / 180.0

# (t, mode, lat, lon, h, ve, vn, vu, q_ni, omega_Ii_i, q_Fn, sigma_pos, sigma_att, sources,
#  last accepted antenna time): an estimate time's state, see CabinNavigator._tick
CabinState = tuple[
    float,
    Mode,
    float,
    float,
    float,
    float,
    float,
    float,
    QuatT,
    tuple[float, float, float],
    QuatT,
    tuple[float, float, float],
    tuple[float, float, float],
    tuple[str, ...],
    float | None,
]


def correlated_floors(
    antennas_c: Mapping[str, tuple[float, float, float]],
    names: Iterable[str],
    sigma_enu_m: tuple[float, float, float],
) -> tuple[Array, Array]:
    """Position (E, N, U, m) and attitude (yaw, pitch, roll, rad) floors of the antennas
    ``names`` (those not in ``antennas_c`` are ignored) from their correlated error."""
    sig = np.asarray(sigma_enu_m, dtype=float)
    pts = np.array([antennas_c[n] for n in names if n in antennas_c])
    if len(pts) == 0:
        return (np.zeros(3), np.zeros(3))
    n = len(pts)
    d = pts - pts.mean(0)
    sx, sy = float(np.sum(d[:, 0] ** 2)), float(np.sum(d[:, 1] ** 2))
    # an angle the antennas in use do not span is not measured by them: it gets no floor
    # from their correlated error (its sigma is the filter's own); an "unobservable" floor
    # here turned a coasting cabin invalid whenever the antennas timed out one by one and
    # the last one alone set the floors
    none = 0.0
    att = np.array(
        [
            sig[0] / math.sqrt(sx + sy) if sx + sy > 1e-6 else none,
            sig[2] / math.sqrt(sy) if sy > 1e-6 else none,
            sig[2] / math.sqrt(sx) if sx > 1e-6 else none,
        ]
    )
    return (sig / math.sqrt(n), np.minimum(att, math.pi))


class CabinPoseBuilder:
    """Estimates of the cabin reference point of one body from its IMU's navigation state."""

    def __init__(
        self,
        frame: earth.FastFrame,
        mat_ic: Array,
        origin_i: tuple[float, float, float],
        body: str,
    ) -> None:
        """``mat_ic`` takes the cabin frame c to the IMU sensor frame i; the cabin point is
        at ``origin_i`` from the IMU, in i."""
        self.frame = frame
        self.body = body
        self.origin_i = origin_i
        self._mat_ic = mat_ic
        self._q_ic: QuatT = tuple(float(x) for x in quat_from_mat(mat_ic))  # type: ignore[assignment]

    def estimate(self, snap: CabinState) -> NavEstimate:
        """The estimate of a state ``CabinNavigator._tick`` returned (pure)."""
        t, mode, lat, lon, h, ve, vn, vu, q_ni, omega, q_Fn, sig_pos, sig_att, src, last = snap
        pos, vel, q_Fc, ypr_deg = cabin_point(
            q_Fn,
            q_ni,
            self._q_ic,
            self.origin_i,
            self.frame.geodetic_to_F_t(lat, lon, h),
            omega,
            (ve, vn, vu),
        )
        return NavEstimate(
            t=t,
            body=self.body,
            pos_F=pos,
            vel_F=vel,
            quat_FB=q_Fc,
            ypr_deg=ypr_deg,
            sigma_pos_m=sig_pos,
            sigma_att_deg=sig_att,
            mode=mode,
            sources=src,
            aiding_age_s=None if last is None else t - last,
        )

    def pose(
        self,
        t: float,
        lat: float,
        lon: float,
        h: float,
        vel_n: Array,
        q_ni: Array,
        P: Array,
        floors: tuple[Array, Array],
    ) -> NavEstimate:
        """A NavEstimate of the cabin point from an IMU state and its covariance, the sigmas
        raised by ``floors`` (``correlated_floors``); numpy, not the hot path."""
        C_ni = mat_from_quat(q_ni)
        m_Fn = self.frame.mat_Fn(lat, lon)
        C_Fi = m_Fn @ C_ni
        C_Fc = C_Fi @ self._mat_ic
        pos = self.frame.geodetic_to_F(lat, lon, h) + C_Fi @ np.array(self.origin_i)
        vel = m_Fn @ vel_n
        q = quat_from_mat(C_Fc)
        ypr = np.degrees(ypr_from_mat(C_Fc))
        rm, rn = earth.radii(lat)
        d = np.diag(P)
        sp = np.sqrt(
            np.maximum([d[7] * ((rn + h) * math.cos(lat)) ** 2, d[6] * (rm + h) ** 2, d[8]], 0)
        )
        sa = np.degrees(sigma_ypr(P[0:3, 0:3], C_ni @ self._mat_ic))
        fp, fa = floors
        sp = np.sqrt(sp**2 + fp**2)
        sa = np.sqrt(sa**2 + np.degrees(fa) ** 2)
        return NavEstimate(
            t=t,
            body=self.body,
            pos_F=(float(pos[0]), float(pos[1]), float(pos[2])),
            vel_F=(float(vel[0]), float(vel[1]), float(vel[2])),
            quat_FB=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
            ypr_deg=(float(ypr[0]), float(ypr[1]), float(ypr[2])),
            sigma_pos_m=(float(sp[0]), float(sp[1]), float(sp[2])),
            sigma_att_deg=(float(sa[0]), float(sa[1]), float(sa[2])),
            mode=Mode.GNSS_INS,
            sources=(),
        )


@kernel
def cabin_point(
    q_Fn: QuatT,
    q_ni: QuatT,
    q_ic: QuatT,
    origin_i: Vec3T,
    pos_imu_F: Vec3T,
    omega_Ii_i: Vec3T,
    vel_n: Vec3T,
) -> tuple[Vec3T, Vec3T, QuatT, Vec3T]:
    """Position, velocity (F), q_Fc (w >= 0) and yaw/pitch/roll (deg) of the cabin point
    ``origin_i`` (in the IMU frame i) from the IMU's position in F, q_ni, V^n and rate."""
    q_Fi = quat_mult_t(q_Fn, q_ni)
    q_Fc = quat_mult_t(q_Fi, q_ic)
    c = mat_from_quat_t(q_Fi)
    (c00, c01, c02), (c10, c11, c12), (c20, c21, c22) = c
    ox, oy, oz = origin_i
    px, py, pz = pos_imu_F
    pos = (  # not px + mat_vec_t(c, origin_i): this order of the sums is the published one
        px + c00 * ox + c01 * oy + c02 * oz,
        py + c10 * ox + c11 * oy + c12 * oz,
        pz + c20 * ox + c21 * oy + c22 * oz,
    )
    # velocity of the cabin point: V^n (rotated to F) + omega x arm
    wx, wy, wz = omega_Ii_i
    rx, ry, rz = mat_vec_t(c, (wy * oz - wz * oy, wz * ox - wx * oz, wx * oy - wy * ox))
    vr = rotate(q_Fn, vel_n)
    vel = (vr[0] + rx, vr[1] + ry, vr[2] + rz)
    yaw, pitch, roll = ypr_from_mat_t(mat_from_quat_t(q_Fc))
    w, x, y, z = q_Fc
    if w < 0.0:
        q_Fc = (-w, -x, -y, -z)
    return pos, vel, q_Fc, (yaw / DEG, pitch / DEG, roll / DEG)


@kernel
def rotate(q: QuatT, v: tuple[float, float, float]) -> tuple[float, float, float]:
    """``v`` rotated by the unit quaternion ``q`` (scalar code)."""
    w, x, y, z = q
    vx, vy, vz = v
    # t = 2 q_vec x v ; v' = v + w t + q_vec x t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )
