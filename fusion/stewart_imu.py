"""The Stewart platform's IMU: its mounting, and the platform seen through its filter.

The filter (``fusion.ins_filter.InsFilter``) navigates the IMU sensor frame i; the navigator
publishes the body origin of the platform frame s. ``PlatformImu`` carries the mounting (the
rotation mat_si and the IMU's lever arm in s, the body origin and the prisms as lever arms from
the IMU in i) and goes between the two: a filter started on a pose of the body origin, the
body origin's pose, position and sigmas from the filter's state. ``floor_position`` raises
the filter's covariance to what another source is known to leave (E, N, U in metres).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from fusion.earth import FastFrame
from fusion.earth import radii as earth_radii
from fusion.error_model import initial_covariance
from fusion.ins_filter import InsFilter, InsFilterConfig
from fusion.jit import kernel
from fusion.rotation import mat_from_quat, mat_from_ypr, quat_from_mat
from fusion.stewart_config import StewartNavigatorConfig
from fusion.types import Vec3

Array = NDArray[np.float64]


class PlatformImu:
    """The IMU on the Stewart platform: mounting and body-origin view of its filter."""

    def __init__(self, cfg: StewartNavigatorConfig, frame: FastFrame) -> None:
        self.frame = frame
        y, p, r = (math.radians(v) for v in cfg.imu_rotation_ypr_deg)
        self.mat_si = mat_from_ypr(y, p, r)  # sensor frame i -> body s
        self.lever_s = np.asarray(cfg.imu_lever_s, dtype=float)
        # the body origin and the prisms as lever arms from the IMU, in the sensor frame
        self.origin_i = self.mat_si.T @ (-self.lever_s)
        self.prism_i = {
            k: self.mat_si.T @ (np.asarray(v, dtype=float) - self.lever_s)
            for k, v in cfg.prisms_s.items()
        }

    def start_filter(
        self,
        fcfg: InsFilterConfig,
        t: float,
        pos_F: Array,
        mat_Fs: Array,
        vel_F: Array,
        sig_att_deg: float,
        sig_pos_m: float,
        sig_vel_mps: float,
    ) -> InsFilter:
        """A filter at ``t`` on a pose of the body origin in F (1-sigma: per axis)."""
        mat_Fi = mat_Fs @ self.mat_si
        pos_imu_F = pos_F + mat_Fs @ self.lever_s
        lat, lon, h = self.frame.F_to_geodetic(pos_imu_F)
        mat_nF = self.frame.mat_Fn(lat, lon).T
        sa = math.radians(sig_att_deg)
        P0 = initial_covariance(fcfg.spec, (sa, sa, sa), sig_vel_mps, sig_pos_m, lat, h)
        return InsFilter(fcfg, t, lat, lon, h, mat_nF @ vel_F, quat_from_mat(mat_nF @ mat_Fi), P0)

    def nominal_body(self, f: InsFilter, mat_Fn: Array) -> tuple[Array, Array, Array]:
        """(pos_F, mat_Fs, vel_F) of the body origin from the filter's nominal state;
        ``mat_Fn`` at its position."""
        sd = f.sd
        mat_Fi = mat_Fn @ mat_from_quat(sd.q)
        pos_imu = np.array(self.frame.geodetic_to_F_t(sd.lat, sd.lon, sd.h))
        vel_F = mat_Fn @ np.array((sd.ve, sd.vn, sd.vu))
        return pos_imu + mat_Fi @ self.origin_i, mat_Fi @ self.mat_si.T, vel_F

    def origin_at(self, f: InsFilter, t: float, mat_Fn: Array | None) -> Array | None:
        """The body origin in F from the filter's nominal state at a (recent) time; mat_Fn
        as given, else at that state's position."""
        st = f.state_at(t)
        if st is None:
            return None
        mat_Fn = mat_Fn if mat_Fn is not None else self.frame.mat_Fn(st.lat, st.lon)
        pos_imu = np.array(self.frame.geodetic_to_F_t(st.lat, st.lon, st.h))
        return np.asarray(pos_imu + mat_Fn @ (st.mat_ni @ self.origin_i), dtype=float)

    def sigmas(
        self, f: InsFilter, var_corr: Array | None, att_var_corr: float = 0.0
    ) -> tuple[Vec3, Vec3]:
        """1-sigma position (E, N, U, m) of the IMU, widened by the variances ``var_corr``
        that are not in the filter's covariance, and attitude (yaw, pitch, roll, deg) about
        the body axes, widened on each axis by the variance ``att_var_corr`` (rad^2)."""
        sp = f.sigma_pos_m()
        if var_corr is not None:
            sp = np.sqrt(sp**2 + var_corr)
        sa = body_attitude_sigmas_deg(f.P, f.mat_ni, self.mat_si)
        if att_var_corr > 0.0:
            a = math.degrees(math.sqrt(att_var_corr))
            sa = (math.hypot(sa[0], a), math.hypot(sa[1], a), math.hypot(sa[2], a))
        return (float(sp[0]), float(sp[1]), float(sp[2])), sa


@kernel
def body_attitude_sigmas_deg(P: Array, mat_ni: Array, mat_si: Array) -> Vec3:
    """1-sigma attitude (yaw about z, pitch about x, roll about y; deg) of the body whose
    axes are C_n^s = C_i^n C_s^i^T, from the misalignment block of ``P``: the diagonal of
    C^T P_phi C."""
    var = np.zeros(3)
    p_phi = np.ascontiguousarray(P[0:3, 0:3])
    for j in range(3):
        c = mat_ni @ np.ascontiguousarray(mat_si[j, :])  # column j of C_i^n C_s^i^T
        var[j] = c @ (p_phi @ c)
    d = np.degrees(np.sqrt(np.maximum(var, 0.0)))
    return (d[2], d[0], d[1])


def floor_position(f: InsFilter, var_m2: Array, var_vel: float = 0.0, var_att: float = 0.0) -> None:
    """Raise the position variances (E, N, U in m^2) of the filter to at least ``var_m2``
    (and the velocity and attitude variances to ``var_vel``, ``var_att``)."""
    sd = f.sd
    rm, rn = earth_radii(sd.lat)
    scale = np.array([(rm + sd.h) ** 2, ((rn + sd.h) * math.cos(sd.lat)) ** 2, 1.0])
    # states 6, 7, 8 are dL, dlambda, dh; var_m2 is E, N, U
    want = np.array([var_m2[1], var_m2[0], var_m2[2]]) / scale
    add = np.zeros(f.n_states)
    add[6:9] = np.maximum(want - np.diag(f.P)[6:9], 0.0)
    add[3:6] = np.maximum(var_vel - np.diag(f.P)[3:6], 0.0)
    add[0:3] = np.maximum(var_att - np.diag(f.P)[0:3], 0.0)
    if np.any(add > 0.0):
        f.P = f.P + np.diag(add)
        f.p_version += 1
