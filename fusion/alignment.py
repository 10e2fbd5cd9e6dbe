"""Initial alignment: coarse double-vector (paper eqs. 1-2), attitude from antenna baselines,
and fine alignment by the 15-state filter on a static or swaying base.

Fine alignment runs the strapdown from the coarse attitude and feeds it zero velocity and a
fixed position, each with a noise that covers the sway of the base, so the filter estimates
the misalignment (paper eq. 3: C_i^n = [I + (phi x)] C_i^n') and tracks slow tilts: the
result is the attitude *at the end* of the window, not an average over it. Yaw comes from
gyrocompassing (the Earth rate's horizontal component): its accuracy is limited by the east
gyro bias, sigma_yaw ~ eps_E / (omega_Ie cos L) (``ImuErrorSpec.gyrocompass_yaw_sigma``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fusion import earth
from fusion.error_model import ImuErrorSpec, initial_covariance
from fusion.ins_filter import InsFilter, InsFilterConfig
from fusion.measurements import FixedPosition, Stacked, ZeroVelocity
from fusion.rotation import (
    mat_from_quat,
    orthonormalize,
    quat_from_mat,
    quat_from_rotvec_t,
    quat_mult_t,
    ypr_from_mat,
)
from fusion.types import ImuSample

Array = NDArray[np.float64]


def coarse_align_double_vector(f_i: Array, w_i: Array, lat: float, h: float = 0.0) -> Array:
    """C_i^n from the mean specific force and angular rate of a still sensor (eqs. 1-2).

    Uses g^i = -f^i and omega_Ie^i = omega_Ii^i; the result is re-orthonormalised.
    """
    g = earth.gravity(lat, h)
    g_n = np.array([0.0, 0.0, -g])
    w_n = earth.earth_rate_n(lat)
    g_i = -np.asarray(f_i, dtype=float)
    w_i = np.asarray(w_i, dtype=float)
    Mn = np.vstack([g_n, w_n, np.cross(g_n, w_n)])
    Mi = np.vstack([g_i, w_i, np.cross(g_i, w_i)])
    return orthonormalize(np.linalg.solve(Mn, Mi))


def attitude_from_baselines(
    vec_n: Sequence[Array], vec_i: Sequence[Array], weights: Sequence[float] | None = None
) -> Array:
    """Wahba's problem by SVD: the C_i^n minimising sum w |vec_n - C vec_i|^2.

    With three or more non-collinear antennas this gives yaw, pitch and roll at once (the
    multi-antenna attitude of the paper).
    """
    w = np.ones(len(vec_n)) if weights is None else np.asarray(weights, dtype=float)
    B = np.zeros((3, 3))
    for wi, a, b in zip(w, vec_n, vec_i, strict=True):
        B += wi * np.outer(a, b)
    u, _, vt = np.linalg.svd(B)
    d = np.sign(np.linalg.det(u) * np.linalg.det(vt))
    out: Array = u @ np.diag([1.0, 1.0, d]) @ vt
    return out


def coarse_align_inertial(
    dtheta: Array, dvel: Array, dt: float, lat: float, h: float = 0.0, n_vectors: int = 20
) -> Array:
    """C_i^n at the start of a window on a swaying base, by gravity in the inertial frame.

    The body attitude relative to its own start (i0, frozen in inertial space) is integrated
    from the gyros; the specific force integrated in i0 must equal -g integrated in the
    start navigation frame n0 (which the Earth rate turns); Wahba's problem over
    ``n_vectors`` instants of the window gives C_i0^n0 = C_i^n(start). Integration averages
    the sway out where a mean of the raw specific force would not (Gu et al. 2008, cited by
    the seed paper).
    """
    n = len(dtheta)
    g = earth.gravity(lat, h)
    q = (1.0, 0.0, 0.0, 0.0)
    vx = vy = vz = 0.0
    stride = max(n // n_vectors, 1)
    vb: list[Array] = []
    tk: list[float] = []
    th = dtheta.tolist()
    dv = dvel.tolist()
    for k in range(n):
        a = th[k]
        v = dv[k]
        # specific-force increment with rotation compensation, rotated by q(k-1)
        sx = v[0] + 0.5 * (a[1] * v[2] - a[2] * v[1])
        sy = v[1] + 0.5 * (a[2] * v[0] - a[0] * v[2])
        sz = v[2] + 0.5 * (a[0] * v[1] - a[1] * v[0])
        qw, qx, qy, qz = q
        vx += (
            (1 - 2 * (qy * qy + qz * qz)) * sx
            + 2 * (qx * qy - qw * qz) * sy
            + 2 * (qx * qz + qw * qy) * sz
        )
        vy += (
            2 * (qx * qy + qw * qz) * sx
            + (1 - 2 * (qx * qx + qz * qz)) * sy
            + 2 * (qy * qz - qw * qx) * sz
        )
        vz += (
            2 * (qx * qz - qw * qy) * sx
            + 2 * (qy * qz + qw * qx) * sy
            + (1 - 2 * (qx * qx + qy * qy)) * sz
        )
        q = quat_mult_t(q, quat_from_rotvec_t((a[0], a[1], a[2])))
        if (k + 1) % stride == 0 or k == n - 1:
            vb.append(np.array([vx, vy, vz]))
            tk.append((k + 1) * dt)
    # the same integral in n0: f^n = (0, 0, g) turned by the Earth rate about its axis
    axis = np.array([0.0, math.cos(lat), math.sin(lat)])
    f_n = np.array([0.0, 0.0, g])
    par = axis * float(axis @ f_n)
    perp = f_n - par
    cr = np.cross(axis, f_n)
    vn: list[Array] = []
    w = earth.OMEGA_IE
    for t in tk:
        # integral over [0, t] of R(axis, w tau) f_n
        vn.append(par * t + perp * (math.sin(w * t) / w) + cr * ((1.0 - math.cos(w * t)) / w))
    weights = [1.0 / max(float(np.linalg.norm(x)), 1e-9) ** 2 for x in vn]
    return attitude_from_baselines(vn, vb, weights)


def pose_from_antennas(
    fixes: Mapping[str, tuple[float, float, float, tuple[float, float, float], object]],
    levers_i: Mapping[str, Array],
) -> tuple[Array, float, float, float, tuple[float, float, float] | None] | None:
    """C_i^n and the sensor's geodetic position from three or more antennas of one epoch.

    ``fixes``: name -> (lat, lon, h, sigma ENU, velocity EN or None); ``levers_i``: antenna
    lever arms in i. Wahba's problem on the baselines from the (sigma-weighted) centroid, so a
    float antenna barely counts. Returns (C_ni, lat, lon, h, mean horizontal velocity as
    (ve, vn, 0) or None), or None when fewer than three antennas or a degenerate geometry.
    """
    names = [n for n in fixes if n in levers_i]
    if len(names) < 3:
        return None
    w = np.array([1.0 / max(fixes[n][3][0] * fixes[n][3][1], 1e-12) for n in names])
    w = w / w.sum()
    ecef = np.array([earth.geodetic_to_ecef(*fixes[n][:3]) for n in names])
    cen = w @ ecef
    clat, clon, _ = earth.ecef_to_geodetic(cen)
    men = earth.mat_en(clat, clon)
    vec_n = (ecef - cen) @ men
    lev = np.array([levers_i[n] for n in names])
    lc = w @ lev
    vec_i = lev - lc
    if np.linalg.matrix_rank(vec_i, tol=0.1) < 2:
        return None
    C = attitude_from_baselines(list(vec_n), list(vec_i), list(w))
    lat, lon, h = earth.ecef_to_geodetic(cen - men @ (C @ lc))
    vels = [v for n in names if isinstance(v := fixes[n][4], tuple)]
    vel = None
    if vels:
        vel = (sum(v[0] for v in vels) / len(vels), sum(v[1] for v in vels) / len(vels), 0.0)
    return C, lat, lon, h, vel


@dataclass(frozen=True, slots=True)
class AlignmentResult:
    t: float
    mat_ni: Array
    ypr: tuple[float, float, float]  # rad
    sigma_ypr: tuple[float, float, float]  # rad
    gyro_bias: Array
    accel_bias: Array
    P: Array


def sigma_ypr(P_phi: Array, mat_ni: Array) -> tuple[float, float, float]:
    """1-sigma of yaw, pitch, roll from the misalignment covariance (small tilts)."""
    Pi = mat_ni.T @ P_phi @ mat_ni
    return (
        math.sqrt(max(float(P_phi[2, 2]), 0.0)),
        math.sqrt(max(float(Pi[0, 0]), 0.0)),
        math.sqrt(max(float(Pi[1, 1]), 0.0)),
    )


@dataclass(frozen=True, slots=True)
class FineAlignConfig:
    spec: ImuErrorSpec = field(default_factory=ImuErrorSpec)
    coarse: str = "inertial"  # or "double_vector" (eqs. 1-2 on the first coarse_s)
    coarse_s: float = 60.0
    update_interval_s: float = 0.2
    zupt_sigma: float = 0.01
    position_sigma_m: float = 0.05
    sigma_tilt0: float = math.radians(0.5)
    sigma_yaw0: float = math.radians(3.0)


def align(
    t: Array,
    dtheta: Array,
    dvel: Array,
    lat: float,
    lon: float,
    h: float,
    start: float,
    end: float,
    cfg: FineAlignConfig | None = None,
    progress: Callable[[float, float], None] | None = None,
) -> AlignmentResult:
    """Align from increments (t (N,) sample end times, dtheta/dvel (N, 3) in i) in [start, end].

    Coarse double-vector alignment on the first ``coarse_s`` of the window, then the fine
    filter over the whole window; returns the attitude at ``end``.
    """
    cfg = cfg or FineAlignConfig()
    t = np.asarray(t, dtype=float)
    i0 = int(np.searchsorted(t, start, side="right"))
    i1 = int(np.searchsorted(t, end, side="right"))
    if i1 - i0 < 10:
        raise ValueError("alignment window holds fewer than 10 samples")
    dt_nom = float(np.median(np.diff(t[max(i0 - 1, 0) : i1])))
    if cfg.coarse == "double_vector":
        ic = int(np.searchsorted(t, min(start + cfg.coarse_s, end), side="right"))
        ic = max(ic, i0 + 10)
        T = dt_nom * (ic - i0)
        C0 = coarse_align_double_vector(dvel[i0:ic].sum(0) / T, dtheta[i0:ic].sum(0) / T, lat, h)
    else:
        C0 = coarse_align_inertial(dtheta[i0:i1], dvel[i0:i1], dt_nom, lat, h)
    spec = cfg.spec
    P0 = initial_covariance(
        spec, (cfg.sigma_tilt0, cfg.sigma_tilt0, cfg.sigma_yaw0), 0.01, cfg.position_sigma_m, lat, h
    )
    filt = InsFilter(
        InsFilterConfig(
            spec=spec, cov_interval_s=max(cfg.update_interval_s, dt_nom), history_s=0.0
        ),
        float(t[i0] - dt_nom),
        lat,
        lon,
        h,
        (0.0, 0.0, 0.0),
        quat_from_mat(C0),
        P0,
    )
    still = Stacked(
        [ZeroVelocity(cfg.zupt_sigma), FixedPosition(lat, lon, h, cfg.position_sigma_m)]
    )
    next_upd = float(t[i0]) + cfg.update_interval_s
    prev_t = float(t[i0] - dt_nom)
    dth_l = dtheta[i0:i1].tolist()
    dv_l = dvel[i0:i1].tolist()
    t_l = t[i0:i1].tolist()
    n = len(t_l)
    for k in range(n):
        tk = t_l[k]
        dt = tk - prev_t
        prev_t = tk
        a, v = dth_l[k], dv_l[k]
        filt.propagate(ImuSample(t=tk, dt=dt, dtheta=(a[0], a[1], a[2]), dvel=(v[0], v[1], v[2])))
        if tk >= next_upd:
            next_upd += cfg.update_interval_s
            filt.update(tk, still)
        if progress is not None and k % 5000 == 0:
            progress(float(k), float(n))
    filt.flush()
    C = mat_from_quat(filt.quat_ni)
    if progress is not None:
        progress(float(n), float(n))
    return AlignmentResult(
        t=float(t_l[-1]),
        mat_ni=C,
        ypr=ypr_from_mat(C),
        sigma_ypr=sigma_ypr(filt.P[0:3, 0:3], C),
        gyro_bias=filt.gyro_bias.copy(),
        accel_bias=filt.accel_bias.copy(),
        P=filt.P.copy(),
    )
