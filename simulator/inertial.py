"""Error-free IMU increments from a truth trajectory.

An IMU at lever arm ``l`` (body frame) with rotation ``mat_Bi`` on its body measures, in its
own frame i, the angular rate relative to inertial space and the specific force:

    omega_Ii^i = omega_FB^B + mat_BF Omega_F             (F is fixed to the Earth)
    f^i        = mat_BF (a_F + 2 Omega_F x v_F - g_F)    (of the IMU's point)

with g the WGS84 normal gravity (Somigliana, height term) along the ellipsoid normal at the
point. Increments are Simpson integrals of these exact rates over each sample interval, so
a strapdown integration of them returns the truth to within its own algorithm error.

Simpson's rule sees a sinusoid of frequency f over an interval h with the gain
x (2 + cos x) / (3 sin x), x = pi f h (1 + x^4 / 180): exact enough for the slow motion
(3e-10 at 1 Hz and 200 Hz) but 0.2 % high at 50 Hz. A trajectory's ``vibration`` terms
(structural vibration, 5-50 Hz) are therefore integrated analytically: their part in the
increments that is linear in them (the angular rate, the acceleration of the reference point
and the lever arm's tangential acceleration) is replaced by its exact integral, resolved at
the interval's midpoint. What remains (products of the arcsecond vibration angles with the
other terms, Simpson on the slow motion) is a few 1e-12 rad and 1e-9 m/s per increment
(against 2e-9 rad and 3e-6 m/s by Simpson alone for the field scenario's vibration), about
what the times themselves allow: POSIX seconds in float64 are rounded to 2.4e-7 s.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from fusion import earth
from simulator import attitude as att
from simulator.feed_support import BodyState, Trajectory

Array = NDArray[np.float64]


class EarthF:
    """Vectorised Earth quantities resolved in F."""

    def __init__(self, origin_ecef: tuple[float, float, float]) -> None:
        self.frame = earth.FastFrame(origin_ecef)
        self.mat_Fe = self.frame.mat_Fe
        self.omega_F = self.mat_Fe @ np.array([0.0, 0.0, earth.OMEGA_IE])

    def geodetic(self, pos_F: Array) -> tuple[Array, Array, Array]:
        r = self.frame.F_to_ecef(pos_F)
        x, y, z = r[..., 0], r[..., 1], r[..., 2]
        lon = np.arctan2(y, x)
        p = np.hypot(x, y)
        th = np.arctan2(z * earth.A, p * earth.B)
        lat = np.arctan2(
            z + earth.EP2 * earth.B * np.sin(th) ** 3, p - earth.E2 * earth.A * np.cos(th) ** 3
        )
        for _ in range(3):
            sl = np.sin(lat)
            rn = earth.A / np.sqrt(1.0 - earth.E2 * sl * sl)
            h = p / np.cos(lat) - rn
            lat = np.arctan2(z, p * (1.0 - earth.E2 * rn / (rn + h)))
        sl = np.sin(lat)
        rn = earth.A / np.sqrt(1.0 - earth.E2 * sl * sl)
        h = p / np.cos(lat) - rn
        return lat, lon, h

    def gravity_F(self, pos_F: Array) -> Array:
        """Normal gravity vector (N, 3) in F at points in F."""
        lat, lon, h = self.geodetic(pos_F)
        s2 = np.sin(lat) ** 2
        g0 = earth.GAMMA_E * (1.0 + earth.SOMIGLIANA_K * s2) / np.sqrt(1.0 - earth.E2 * s2)
        g = g0 * (
            1.0
            - 2.0 / earth.A * (1.0 + earth.FLATTENING + earth._M - 2.0 * earth.FLATTENING * s2) * h
            + 3.0 * h * h / (earth.A * earth.A)
        )
        up_e = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], -1)
        return np.asarray(-g[:, None] * (up_e @ self.mat_Fe.T), dtype=float)

    def mat_Fn(self, pos_F: Array) -> Array:
        """Local ENU -> F at points (N, 3)."""
        lat, lon, _ = self.geodetic(pos_F)
        sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
        z = np.zeros_like(lat)
        m_en = np.stack([-so, -sl * co, cl * co, co, -sl * so, cl * so, z, cl, sl], -1).reshape(
            (*lat.shape, 3, 3)
        )
        return np.asarray(self.mat_Fe @ m_en, dtype=float)


def _rates(
    traj: Trajectory,
    t: Array,
    mat_Bi: Array,
    lever_B: Array,
    earth_F: EarthF,
    vib: list[Array] | None = None,
) -> tuple[Array, Array, BodyState]:
    st = traj.state(t, vib)
    mat = st.mat
    w = att.body_rate(st.ypr, st.ypr_d)
    wd = att.body_rate_dot(st.ypr, st.ypr_d, st.ypr_dd)
    lever = np.broadcast_to(lever_B, w.shape)
    r_i = st.pos + np.einsum("nij,nj->ni", mat, lever)
    v_i = st.vel + np.einsum("nij,nj->ni", mat, np.cross(w, lever))
    a_B = np.cross(wd, lever) + np.cross(w, np.cross(w, lever))
    a_i = st.acc + np.einsum("nij,nj->ni", mat, a_B)
    om = earth_F.omega_F
    f_F = a_i + 2.0 * np.cross(np.broadcast_to(om, v_i.shape), v_i) - earth_F.gravity_F(r_i)
    w_IB = w + np.einsum("nji,j->ni", mat, om)
    f_B = np.einsum("nji,nj->ni", mat, f_F)
    return w_IB @ mat_Bi, f_B @ mat_Bi, st  # mat_iB @ x == x @ mat_Bi


def _vibration_correction(
    vib: list[Array], h: Array, st_mid: BodyState, mat_Bi: Array, lever_B: Array
) -> tuple[Array, Array]:
    """Exact minus Simpson integral of the vibration's linear part over each interval
    (``vib``: the vibration and its two derivatives at the edges and midpoints, interleaved;
    ``h``: the intervals / 6)."""
    v0, v1, v2 = vib
    e0, m, e1 = slice(0, -1, 2), slice(1, None, 2), slice(2, None, 2)
    d1 = (v0[e1] - v0[e0]) - h * (v1[e0] + 4.0 * v1[m] + v1[e1])  # exact - Simpson
    d2 = (v1[e1] - v1[e0]) - h * (v2[e0] + 4.0 * v2[m] + v2[e1])
    ypr, mat = st_mid.ypr, st_mid.mat
    # omega = E(ypr) ypr_d is linear in ypr_d (and so is its derivative in ypr_dd, less
    # products with the slow rates)
    dth_B = att.body_rate(ypr, d1[:, 3:])
    lever = np.broadcast_to(lever_B, dth_B.shape)
    dv_B = np.einsum("nji,nj->ni", mat, d2[:, :3]) + np.cross(att.body_rate(ypr, d2[:, 3:]), lever)
    return dth_B @ mat_Bi, dv_B @ mat_Bi


def imu_increments(
    traj: Trajectory,
    t_edges: Array,
    mat_Bi: Array,
    lever_B: Array,
    earth_F: EarthF,
    chunk: int = 20000,
    exact_vibration: bool = True,
) -> tuple[Array, Array]:
    """Exact (Simpson) delta angles and delta velocities over [t_edges[k], t_edges[k+1]],
    the trajectory's vibration integrated analytically (``exact_vibration=False``: by
    Simpson too, for comparison)."""
    n = t_edges.size - 1
    dth = np.empty((n, 3))
    dv = np.empty((n, 3))
    for i in range(0, n, chunk):
        e = t_edges[i : min(n, i + chunk) + 1]
        mid = 0.5 * (e[:-1] + e[1:])
        tt = np.empty(2 * e.size - 1)
        tt[0::2], tt[1::2] = e, mid
        exact = bool(traj.vibration) and exact_vibration
        vib = traj.vibration_eval(tt) if exact else None
        w, f, st = _rates(traj, tt, mat_Bi, lever_B, earth_F, vib)
        h = np.diff(e)[:, None] / 6.0
        dth[i : i + e.size - 1] = h * (w[0:-1:2] + 4.0 * w[1::2] + w[2::2])
        dv[i : i + e.size - 1] = h * (f[0:-1:2] + 4.0 * f[1::2] + f[2::2])
        if vib is not None:
            st_mid = BodyState(
                mid,
                st.pos[1::2],
                st.vel[1::2],
                st.acc[1::2],
                st.ypr[1::2],
                st.ypr_d[1::2],
                st.ypr_dd[1::2],
            )
            cth, cv = _vibration_correction(vib, h, st_mid, mat_Bi, lever_B)
            dth[i : i + e.size - 1] += cth
            dv[i : i + e.size - 1] += cv
    return dth, dv
