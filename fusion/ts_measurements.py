"""Total-station observations as measurements: station frames, predicted Hz/V/range, Jacobians.

Each instrument is levelled on its own local vertical (the ellipsoid normal at the station,
not F's z axis: 200 m away the two differ by ~0.002 deg, 7 arcsec, far above the 0.5 arcsec
angle noise). Its frame t has z up along that normal and y along the azimuth
``hz_zero_azimuth`` (clockwise from north), so ``Hz`` is clockwise from the station's zero
direction and ``V`` is the zenith angle:

    vec_t = (sin V sin Hz, sin V cos Hz, cos V) * slope,
    mat_Ft = mat_Fn(station) @ Rz(-hz_zero_azimuth).

``TsPrediction`` gives, for a prism position in F, the predicted (Hz, V, slope) and their
Jacobian with respect to the prism position in F; the navigator chains that onto its filter
state through the prism lever arm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusion.atmosphere import corrected_distance
from fusion.earth import FastFrame
from fusion.error_model import DP, N_STATES, PHI
from fusion.jit import kernel
from fusion.measurements import Measurement, NominalState
from fusion.rotation import rot_z
from fusion.trilateration import distance_sigma_m

Array = NDArray[np.float64]
# the kernel's columns of the error state (fusion.error_model)
assert (PHI.start, DP.start) == (0, 6)
ARCSEC = math.pi / (180.0 * 3600.0)


@dataclass(frozen=True)
class Station:
    """A total station: centre and levelled frame in F, the prism it tracks, its noise."""

    name: str
    pos_F: Array
    mat_Ft: Array
    prism: str
    sigma_angle_rad: float = 0.5 * ARCSEC
    sigma_dist_mm: float = 0.5
    sigma_dist_ppm: float = 1.0
    sigma_time_s: float = 0.0

    def sigma_dist_m(self, slope_m: float) -> float:
        return distance_sigma_m(slope_m, self.sigma_dist_mm, self.sigma_dist_ppm)


def station_frame(frame: FastFrame, pos_F: Array, hz_zero_azimuth_rad: float) -> Array:
    """mat_Ft of an instrument at ``pos_F`` levelled on its ellipsoid normal."""
    lat, lon, _ = frame.F_to_geodetic(np.asarray(pos_F, dtype=float))
    return np.asarray(frame.mat_Fn(lat, lon) @ rot_z(-hz_zero_azimuth_rad), dtype=float)


def make_station(
    frame: FastFrame,
    name: str,
    pos_F: tuple[float, float, float] | Array,
    hz_zero_azimuth_deg: float,
    prism: str,
    sigma_angle_arcsec: float = 0.5,
    sigma_dist_mm: float = 0.5,
    sigma_dist_ppm: float = 1.0,
    sigma_time_s: float = 0.0,
) -> Station:
    p = np.asarray(pos_F, dtype=float)
    return Station(
        name,
        p,
        station_frame(frame, p, math.radians(hz_zero_azimuth_deg)),
        prism,
        sigma_angle_arcsec * ARCSEC,
        sigma_dist_mm,
        sigma_dist_ppm,
        sigma_time_s,
    )


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class TsPrediction:
    """Predicted (Hz, V, slope) of a prism and d(Hz, V, slope)/d(pos_F of the prism), 3x3."""

    hz: float
    v: float
    slope: float
    jac_F: Array


def predict(station: Station, prism_F: Array) -> TsPrediction:
    x, y, z = (station.mat_Ft.T @ (np.asarray(prism_F, float) - station.pos_F)).tolist()
    hz, v, d, jac_t = polar(x, y, z)
    return TsPrediction(hz, v, d, jac_t @ station.mat_Ft.T)


@kernel
def polar(x: float, y: float, z: float) -> tuple[float, float, float, Array]:
    """(Hz, V, slope) of a point (x, y, z) in a station's levelled frame t, and their
    Jacobian with respect to it (3x3)."""
    rho2 = x * x + y * y
    rho = math.sqrt(rho2)
    d2 = rho2 + z * z
    d = math.sqrt(d2)
    hz = math.atan2(x, y) % (2.0 * math.pi)
    v = math.atan2(rho, z)
    jac_t = np.empty((3, 3))
    jac_t[0, 0], jac_t[0, 1], jac_t[0, 2] = y / rho2, -x / rho2, 0.0
    jac_t[1, 0], jac_t[1, 1], jac_t[1, 2] = z * x / (rho * d2), z * y / (rho * d2), -rho / d2
    jac_t[2, 0], jac_t[2, 1], jac_t[2, 2] = x / d, y / d, z / d
    return hz, v, d, jac_t


def observe(station: Station, prism_F: Array) -> tuple[float, float, float]:
    """The noise-free (Hz, V, slope) an instrument reads for a prism (for simulators)."""
    p = predict(station, prism_F)
    return p.hz, p.v, p.slope


def position_from_observation(
    station: Station, hz_rad: float, v_rad: float, slope_m: float
) -> Array:
    """Prism position in F from one observation (the polar fix without its covariance)."""
    sv = math.sin(v_rad)
    u = np.array([sv * math.sin(hz_rad), sv * math.cos(hz_rad), math.cos(v_rad)])
    return np.asarray(station.pos_F + slope_m * (station.mat_Ft @ u), dtype=float)


@dataclass(frozen=True)
class TsResidual:
    """Innovation z = measured - predicted, H = dz/d(prism_F), R for the chosen components."""

    z: Array
    H_F: Array
    R: Array
    slope_true_m: float


def corrected_slope(reported_m: float, ppm_set: float, ppm_atm: float | None) -> float:
    """A reported slope distance corrected for the atmosphere's ``ppm_atm``; None: for the
    instrument's own ppm only (the caller then widens the distance noise)."""
    if ppm_atm is None:
        return reported_m / (1.0 + ppm_set * 1e-6)
    return corrected_distance(reported_m, ppm_set, ppm_atm)


def residual(
    station: Station,
    prism_F: Array,
    hz_rad: float,
    v_rad: float,
    slope_reported_m: float,
    ppm_set: float,
    ppm_atm: float | None,
    use_angles: bool = True,
    use_range: bool = True,
) -> TsResidual:
    """Range (atmosphere-corrected) and angle innovations of one observation.

    ``ppm_atm`` None leaves the distance uncorrected beyond the instrument's own ppm (the
    caller should then widen the distance noise).
    """
    slope = corrected_slope(slope_reported_m, ppm_set, ppm_atm)
    pred = predict(station, prism_F)
    rows: list[int] = []
    z: list[float] = []
    var: list[float] = []
    if use_angles:
        rows += [0, 1]
        z += [wrap_pi(hz_rad - pred.hz), v_rad - pred.v]
        var += [station.sigma_angle_rad**2, station.sigma_angle_rad**2]
    if use_range:
        rows.append(2)
        z.append(slope - pred.slope)
        var.append(station.sigma_dist_m(slope) ** 2)
    return TsResidual(np.array(z), pred.jac_F[rows, :], np.diag(var), slope)


def pose_from_points(body: Array, world: Array) -> tuple[Array, Array] | None:
    """(pos, mat) with world = pos + mat @ body for three or more points (Kabsch, SVD)."""
    bc, wc = body.mean(axis=0), world.mean(axis=0)
    u, sv, vt = np.linalg.svd((world - wc).T @ (body - bc))
    if len(body) < 3 or sv[1] < 1e-3 * sv[0]:
        return None
    dfix = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(u @ vt)))])
    mat = u @ dfix @ vt
    return np.asarray(wc - mat @ bc, dtype=float), np.asarray(mat, dtype=float)


@dataclass
class TsObservationModel:
    """One station's observation of its prism as a filter measurement (``fusion.measurements``).

    Blocks ``<station>.angles`` (Hz, V) and ``<station>.range`` (atmosphere-corrected slope
    distance), each gated on its own. ``lever_i`` is the prism from the IMU in the sensor frame.
    ``ppm_atm`` None (no weather) widens the range noise by ``ppm_sigma`` ppm;
    the station's ``sigma_time_s`` (reply latency jitter) smears a moving prism into R.
    """

    frame: FastFrame
    station: Station
    lever_i: Array
    hz_rad: float
    v_rad: float
    slope_reported_m: float
    ppm_set: float
    ppm_atm: float | None
    ppm_sigma: float = 0.0
    sigma_scale: float = 1.0
    use_angles: bool = True
    use_range: bool = True
    name: str = "ts"
    sigma_time_s: float | None = None
    # set by evaluate: measured - predicted and the rate of each row (per s, along the IMU's
    # velocity), for the timing calibration (``fusion.ts_timing``)
    resid: Array | None = None
    rates: Array | None = None
    # the filter's state of this observation's dating error (its column, in a filter of
    # n_cols states; None: no such state): predicted - measured = -rate x its error
    time_col: int | None = None
    n_cols: int = N_STATES

    def evaluate(self, state: NominalState) -> Measurement | None:
        use_a, use_r = self.use_angles, self.use_range
        if not (use_a or use_r):
            return None
        st = self.station
        slope = corrected_slope(self.slope_reported_m, self.ppm_set, self.ppm_atm)
        s_t = st.sigma_time_s if self.sigma_time_s is None else self.sigma_time_s
        frame = self.frame
        resid, H, R, rates = ts_rows(
            state.pos_ecef(),
            state.mat_en(),
            state.mat_ni,
            self.lever_i,
            frame.origin_ecef,
            frame.mat_eF,
            st.pos_F,
            st.mat_Ft,
            (self.hz_rad, self.v_rad, slope),
            state.vel_n,
            state.mat_pos_m(),
            (
                st.sigma_angle_rad**2,
                st.sigma_dist_m(slope) ** 2,
                self.sigma_scale**2,
                s_t,
                (self.ppm_sigma * 1e-6 * slope) ** 2,
            ),
            use_a,
            use_r,
            self.n_cols,
            -1 if self.time_col is None else self.time_col,
        )
        self.resid = resid
        self.rates = rates
        blocks: list[tuple[str, int, int]] = []
        if use_a:
            blocks.append((self.name + ".angles", 0, 2))
        if use_r:
            k = len(resid) - 1
            blocks.append((self.name + ".range", k, k + 1))
        # residual convention of the filter: z = h(nominal) - measured
        return Measurement(z=-resid, H=H, R=R, blocks=tuple(blocks))


@kernel
def ts_rows(
    r_imu: Array,
    men: Array,
    C: Array,
    lever: Array,
    origin: Array,
    mat_eF: Array,
    st_pos: Array,
    st_Ft: Array,
    meas: tuple[float, float, float],
    vel_n: Array,
    mat_pos: Array,
    noise: tuple[float, float, float, float, float],
    use_angles: bool,
    use_range: bool,
    n_cols: int,
    time_col: int,
) -> tuple[Array, Array, Array, Array]:
    """(measured - predicted, H, R, rates) of one observation's rows: the angles (Hz, V)
    and/or the corrected slope distance ``meas[2]`` of a prism at ``lever`` (in i) from the
    IMU at ECEF ``r_imu`` with attitude ``C`` (C_i^n) and ENU frame ``men``; H over
    ``n_cols`` states (PHI, DP and, at ``time_col`` >= 0, the dating state's -rate). ``noise``:
    angle variance, distance variance, a scale of both (squared), the dating's 1-sigma (a
    moving prism smeared along each row's rate) and the ppm variance of the distance (m^2).
    The numpy functions above (``predict``, ``residual``) are the reference it is tested
    against."""
    # the prism in F, then in the station's levelled frame t
    arm = np.empty(3)
    pF = np.empty(3)
    for i in range(3):
        arm[i] = C[i, 0] * lever[0] + C[i, 1] * lever[1] + C[i, 2] * lever[2]
    pe = np.empty(3)
    for i in range(3):
        pe[i] = r_imu[i] + (men[i, 0] * arm[0] + men[i, 1] * arm[1] + men[i, 2] * arm[2])
    for j in range(3):
        pF[j] = (
            (pe[0] - origin[0]) * mat_eF[0, j]
            + (pe[1] - origin[1]) * mat_eF[1, j]
            + (pe[2] - origin[2]) * mat_eF[2, j]
        )
    dF = pF - st_pos
    x = st_Ft[0, 0] * dF[0] + st_Ft[1, 0] * dF[1] + st_Ft[2, 0] * dF[2]
    y = st_Ft[0, 1] * dF[0] + st_Ft[1, 1] * dF[1] + st_Ft[2, 1] * dF[2]
    z = st_Ft[0, 2] * dF[0] + st_Ft[1, 2] * dF[1] + st_Ft[2, 2] * dF[2]
    hz, v, d, jac_t = polar(x, y, z)
    n_rows = (2 if use_angles else 0) + (1 if use_range else 0)
    rows = np.empty(n_rows, dtype=np.int64)
    resid = np.empty(n_rows)
    var = np.empty(n_rows)
    k = 0
    if use_angles:
        a = meas[0] - hz + math.pi
        resid[0] = a % (2.0 * math.pi) - math.pi
        resid[1] = meas[1] - v
        rows[0], rows[1] = 0, 1
        var[0] = var[1] = noise[0]
        k = 2
    if use_range:
        resid[k] = meas[2] - d
        rows[k] = 2
        var[k] = noise[1]
    # d(Hz, V, slope)/d(prism_F) = jac_t mat_Ft^T, of the rows used
    H_F = np.empty((n_rows, 3))
    for i in range(n_rows):
        r = rows[i]
        for j in range(3):
            H_F[i, j] = (
                jac_t[r, 0] * st_Ft[j, 0] + jac_t[r, 1] * st_Ft[j, 1] + jac_t[r, 2] * st_Ft[j, 2]
            )
    # d(prism_F)/d(attitude error, position error, velocity): mat_Fn skew(arm), mat_Fn mat_pos
    mat_Fn = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            mat_Fn[i, j] = (
                mat_eF[0, i] * men[0, j] + mat_eF[1, i] * men[1, j] + mat_eF[2, i] * men[2, j]
            )
    sk = np.zeros((3, 3))
    sk[0, 1], sk[0, 2], sk[1, 0] = -arm[2], arm[1], arm[2]
    sk[1, 2], sk[2, 0], sk[2, 1] = -arm[0], -arm[1], arm[0]
    g_att = np.empty((3, 3))
    g_pos = np.empty((3, 3))
    g_vel = np.empty(3)
    for i in range(3):
        for j in range(3):
            g_att[i, j] = (
                mat_Fn[i, 0] * sk[0, j] + mat_Fn[i, 1] * sk[1, j] + mat_Fn[i, 2] * sk[2, j]
            )
            g_pos[i, j] = (
                mat_Fn[i, 0] * mat_pos[0, j]
                + mat_Fn[i, 1] * mat_pos[1, j]
                + mat_Fn[i, 2] * mat_pos[2, j]
            )
        g_vel[i] = mat_Fn[i, 0] * vel_n[0] + mat_Fn[i, 1] * vel_n[1] + mat_Fn[i, 2] * vel_n[2]
    H = np.zeros((n_rows, n_cols))
    rates = np.empty(n_rows)
    for i in range(n_rows):
        for j in range(3):
            H[i, j] = H_F[i, 0] * g_att[0, j] + H_F[i, 1] * g_att[1, j] + H_F[i, 2] * g_att[2, j]
            H[i, 6 + j] = (
                H_F[i, 0] * g_pos[0, j] + H_F[i, 1] * g_pos[1, j] + H_F[i, 2] * g_pos[2, j]
            )
        rates[i] = H_F[i, 0] * g_vel[0] + H_F[i, 1] * g_vel[1] + H_F[i, 2] * g_vel[2]
        if time_col >= 0:
            H[i, time_col] = -rates[i]
    R = np.zeros((n_rows, n_rows))
    s_t = noise[3]
    for i in range(n_rows):
        R[i, i] = var[i] * noise[2]
    if s_t > 0.0:
        for i in range(n_rows):
            for j in range(n_rows):
                R[i, j] += (rates[i] * s_t) * (rates[j] * s_t)
    if use_range:
        R[n_rows - 1, n_rows - 1] += noise[4]
    return resid, H, R, rates
