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
from fusion.measurements import Measurement, NominalState
from fusion.rotation import rot_z, skew
from fusion.trilateration import distance_sigma_m

Array = NDArray[np.float64]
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
    rho2 = x * x + y * y
    rho = math.sqrt(rho2)
    d2 = rho2 + z * z
    d = math.sqrt(d2)
    hz = math.atan2(x, y) % (2.0 * math.pi)
    v = math.atan2(rho, z)
    jac_t = np.array(
        [
            [y / rho2, -x / rho2, 0.0],
            [z * x / (rho * d2), z * y / (rho * d2), -rho / d2],
            [x / d, y / d, z / d],
        ]
    )
    return TsPrediction(hz, v, d, jac_t @ station.mat_Ft.T)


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
    slope = (
        slope_reported_m / (1.0 + ppm_set * 1e-6)
        if ppm_atm is None
        else corrected_distance(slope_reported_m, ppm_set, ppm_atm)
    )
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
        men = state.mat_en()
        arm_n = state.mat_ni @ self.lever_i
        prism_F = self.frame.ecef_to_F(state.pos_ecef() + men @ arm_n)
        r = residual(
            self.station,
            prism_F,
            self.hz_rad,
            self.v_rad,
            self.slope_reported_m,
            self.ppm_set,
            self.ppm_atm,
            self.use_angles,
            self.use_range,
        )
        if len(r.z) == 0:
            return None
        mat_Fn = self.frame.mat_eF.T @ men
        h_prism = np.zeros((3, self.n_cols))
        h_prism[:, PHI] = mat_Fn @ skew(arm_n)
        h_prism[:, DP] = mat_Fn @ state.mat_pos_m()
        R = r.R * self.sigma_scale**2
        rates = r.H_F @ (mat_Fn @ state.vel_n)
        self.resid = r.z
        self.rates = rates
        s_t = self.station.sigma_time_s if self.sigma_time_s is None else self.sigma_time_s
        if s_t > 0.0:
            # the observation's time is known to s_t: a moving prism (up to 0.4 m/s while the
            # source changes) smears it along H_F v, the same error on every row
            smear = rates * s_t
            R = R + np.outer(smear, smear)
        blocks: list[tuple[str, int, int]] = []
        if self.use_angles:
            blocks.append((self.name + ".angles", 0, 2))
        if self.use_range:
            k = len(r.z) - 1
            R[k, k] += (self.ppm_sigma * 1e-6 * r.slope_true_m) ** 2
            blocks.append((self.name + ".range", k, k + 1))
        H = r.H_F @ h_prism
        if self.time_col is not None:
            H[:, self.time_col] = -rates
        # residual convention of the filter: z = h(nominal) - measured
        return Measurement(z=-r.z, H=H, R=R, blocks=tuple(blocks))
