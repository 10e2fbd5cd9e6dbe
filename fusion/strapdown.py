"""Strapdown update from increments (paper eqs. 4-6, 13-14), in scalar Python for speed.

Per IMU interval h with delta angle dθ_k and delta velocity dv_k (sensor frame i):

* coning, one-plus-previous-sample form: φ_k = dθ_k + (1/12) dθ_{k-1} × dθ_k. On classical
  coning of half-angle a and rate Ω its residual drift is a² Ω⁵ h⁴ / 60 (the uncorrected sum
  drifts a² Ω³ h² / 12);
* sculling and rotation compensation: dv_i = dv_k + ½ dθ_k × dv_k
  + (1/12)(dθ_{k-1} × dv_k + dv_{k-1} × dθ_k);
* velocity: dV^n = [I - ½ (ζ×)] C_i^n dv_i + (g^n - (2 ω_Ie^n + ω_en^n) × V^n) h,
  ζ = ω_in^n h (n-frame rotation over the interval);
* attitude: q_ni ← q(-ζ) ⊗ q_ni ⊗ q(φ_k);
* position: L̇ = V_N/(R_M+h), λ̇ = V_E sec L/(R_N+h), ḣ = V_U with the interval's mean velocity.

The Earth quantities (radii, gravity) are cached and refreshed when the position moves by more
than about 6 cm in latitude or 5 cm in height.
"""

from __future__ import annotations

import math

from fusion import earth
from fusion.jit import kernel
from fusion.rotation import QuatT, Vec3T, mat_from_quat_t, mat_vec_t, quat_mult_t, quat_unit_t

_OM = earth.OMEGA_IE

# (latitude, longitude, height, V_E, V_N, V_U): the kernels' position and velocity
NavT = tuple[float, float, float, float, float, float]
# (R_M + h, R_N + h, gravity, tan L, sin L, cos L, Earth rate) at the cached position
EarthT = tuple[float, float, float, float, float, float, float]
# (t, lat, lon, h, V_E, V_N, V_U, qw, qx, qy, qz): a state as ``fusion.history`` keeps it
HistEntryT = tuple[float, float, float, float, float, float, float, float, float, float, float]


class Strapdown:
    """Nominal SINS state (mutable scalars) and its update from one pair of increments."""

    __slots__ = (
        "_cache_h",
        "_cache_lat",
        "_earth",
        "_om",
        "dth_prev",
        "dv_prev",
        "h",
        "lat",
        "lon",
        "q",
        "t",
        "ve",
        "vn",
        "vu",
    )

    def __init__(
        self,
        t: float,
        lat: float,
        lon: float,
        h: float,
        vel_n: Vec3T,
        q_ni: QuatT,
        earth_rate: float = _OM,
    ) -> None:
        self._om = earth_rate
        self.t = t
        self.lat, self.lon, self.h = lat, lon, h
        self.ve, self.vn, self.vu = vel_n
        self.q = q_ni
        self.dth_prev: Vec3T | None = None
        self.dv_prev: Vec3T = (0.0, 0.0, 0.0)
        self._cache_lat = math.inf
        self._cache_h = math.inf
        self._refresh()

    def _refresh(self) -> None:
        lat, h = self.lat, self.h
        rm, rn = earth.radii(lat)
        sL, cL = math.sin(lat), math.cos(lat)
        self._earth: EarthT = (rm + h, rn + h, earth.gravity(lat, h), sL / cL, sL, cL, self._om)
        self._cache_lat, self._cache_h = lat, h

    def step(self, dth: Vec3T, dv: Vec3T, dt: float) -> Vec3T:
        """Advance by one interval of length ``dt``; returns the specific-force increment in n.

        ``dth`` and ``dv`` must already be corrected for the estimated biases.
        """
        return self.step_biased(dth, dv, _ZERO3, _ZERO3, dt)[1]

    def step_biased(
        self, dth: Vec3T, dv: Vec3T, gyro_bias: Vec3T, accel_bias: Vec3T, dt: float
    ) -> tuple[Vec3T, Vec3T]:
        """``step`` with the increments less ``bias * dt`` first (rad/s, m/s^2 in i); returns
        the corrected angle increment and the specific-force increment in n."""
        dth_c, f, _ = self.advance(self.t + dt, dth, dv, gyro_bias, accel_bias, dt)
        return dth_c, f

    def advance(
        self, t: float, dth: Vec3T, dv: Vec3T, gyro_bias: Vec3T, accel_bias: Vec3T, dt: float
    ) -> tuple[Vec3T, Vec3T, HistEntryT]:
        """One interval of length ``dt`` from the increments less ``bias * dt``, ending at ``t``
        (the sample's own time, set rather than summed); returns the corrected angle
        increment, the specific-force increment in n and the new state as a history entry
        ``(t, lat, lon, h, V_E, V_N, V_U, qw, qx, qy, qz)`` (``fusion.history.Entry``)."""
        lat, h = self.lat, self.h
        if abs(lat - self._cache_lat) > 1e-8 or abs(h - self._cache_h) > 0.05:
            self._refresh()
        p = self.dth_prev
        nav, q, f, dth_c, dv_c = step_kernel(
            (lat, self.lon, h, self.ve, self.vn, self.vu),
            self.q,
            _ZERO3 if p is None else p,
            _ZERO3 if p is None else self.dv_prev,
            dth,
            dv,
            gyro_bias,
            accel_bias,
            dt,
            self._earth,
        )
        self.lat, self.lon, self.h, self.ve, self.vn, self.vu = nav
        self.q = q
        self.dth_prev = dth_c
        self.dv_prev = dv_c
        self.t = t
        return dth_c, f, (t, *nav, *q)


_ZERO3: Vec3T = (0.0, 0.0, 0.0)


@kernel
def step_kernel(
    nav: NavT,
    q: QuatT,
    dth_prev: Vec3T,
    dv_prev: Vec3T,
    dth: Vec3T,
    dv: Vec3T,
    bg: Vec3T,
    ba: Vec3T,
    dt: float,
    terms: EarthT,
) -> tuple[NavT, QuatT, Vec3T, Vec3T, Vec3T]:
    """One strapdown interval (the module docstring's equations) on tuples of floats, from
    the increments less the biases ``bg``, ``ba`` times ``dt``.

    Returns the new position and velocity, q_ni, the specific-force increment in n and the
    corrected increments (the next interval's ``dth_prev``, ``dv_prev``: zero on the first).
    """
    ax, ay, az = dth[0] - bg[0] * dt, dth[1] - bg[1] * dt, dth[2] - bg[2] * dt
    bx, by, bz = dv[0] - ba[0] * dt, dv[1] - ba[1] * dt, dv[2] - ba[2] * dt
    lat, lon, h, ve, vn, vu = nav
    rmh, rnh, g, tL, sL, cL, om = terms
    # rates in n
    wie_n, wie_u = om * cL, om * sL
    wen_e, wen_n, wen_u = -vn / rmh, ve / rnh, ve * tL / rnh
    zx, zy, zz = wen_e * dt, (wie_n + wen_n) * dt, (wie_u + wen_u) * dt
    px, py, pz = dth_prev
    ux, uy, uz = dv_prev
    # coning (one-plus-previous) rotation vector
    c12 = 1.0 / 12.0
    phx = ax + c12 * (py * az - pz * ay)
    phy = ay + c12 * (pz * ax - px * az)
    phz = az + c12 * (px * ay - py * ax)
    # rotation compensation + sculling
    sx = bx + 0.5 * (ay * bz - az * by) + c12 * (py * bz - pz * by + uy * az - uz * ay)
    sy = by + 0.5 * (az * bx - ax * bz) + c12 * (pz * bx - px * bz + uz * ax - ux * az)
    sz = bz + 0.5 * (ax * by - ay * bx) + c12 * (px * by - py * bx + ux * ay - uy * ax)
    # C_i^n dv_i
    fx, fy, fz = mat_vec_t(mat_from_quat_t(q), (sx, sy, sz))
    fx, fy, fz = (
        fx - 0.5 * (zy * fz - zz * fy),
        fy - 0.5 * (zz * fx - zx * fz),
        fz - 0.5 * (zx * fy - zy * fx),
    )
    # Coriolis and gravity: (2 w_Ie + w_en) x V
    wx, wy, wz = wen_e, 2.0 * wie_n + wen_n, 2.0 * wie_u + wen_u
    cx = wy * vu - wz * vn
    cy = wz * ve - wx * vu
    cz = wx * vn - wy * ve
    ve2 = ve + fx - cx * dt
    vn2 = vn + fy - cy * dt
    vu2 = vu + fz + (-g - cz) * dt
    # position with the mean velocity
    lat2 = lat + 0.5 * (vn + vn2) * dt / rmh
    lon2 = lon + 0.5 * (ve + ve2) * dt / (rnh * cL)
    h2 = h + 0.5 * (vu + vu2) * dt
    # attitude: q(-zeta) ⊗ q ⊗ q(phi)
    a2 = phx * phx + phy * phy + phz * phz
    if a2 < 1e-10:
        cb = 1.0 - a2 / 8.0
        sb = 0.5 - a2 / 48.0
    else:
        an = math.sqrt(a2)
        cb = math.cos(0.5 * an)
        sb = math.sin(0.5 * an) / an
    t = quat_mult_t(q, (cb, sb * phx, sb * phy, sb * phz))
    z2 = zx * zx + zy * zy + zz * zz
    ls = -(0.5 - z2 / 48.0)
    qn = quat_unit_t(quat_mult_t((1.0 - z2 / 8.0, ls * zx, ls * zy, ls * zz), t))
    return (lat2, lon2, h2, ve2, vn2, vu2), qn, (fx, fy, fz), (ax, ay, az), (bx, by, bz)
