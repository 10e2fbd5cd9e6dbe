"""Measurement models: small pieces that return (z, H, R) or None for the 15-state filter.

A model is any object with ``name: str`` and ``evaluate(state: NominalState) ->
Measurement | None``. ``state`` is the filter's nominal state *at the measurement's own time*
(``InsFilter.update`` back-dates it from its history). The residual convention is
z = h(nominal) - measured = H dx + v with v ~ N(0, R), dx the error state of
``fusion.error_model``. A measurement may consist of blocks (for example one antenna each);
the filter gates every block on its own chi-square and applies the accepted ones together.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from fusion import earth
from fusion.earth import OMEGA_IE
from fusion.error_model import DP, DV, N_STATES, PHI
from fusion.jit import kernel
from fusion.rotation import skew

Array = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class InsState:
    """The SINS position (geodetic, rad and m), velocity (ENU, m/s) and attitude at ``t``:
    ``quat_ni`` takes the IMU sensor frame i to local ENU n."""

    t: float
    lat: float
    lon: float
    h: float
    vel_n: Array
    quat_ni: Array


@dataclass(frozen=True, slots=True)
class NominalState(InsState):
    """The SINS nominal state handed to measurement models.

    ``mat_ni`` is ``quat_ni`` as a matrix; ``omega_Ii_i`` is the latest bias-corrected
    angular rate (rad/s) for lever-arm velocities.
    """

    mat_ni: Array
    gyro_bias: Array
    accel_bias: Array
    omega_Ii_i: Array

    def pos_ecef(self) -> Array:
        return earth.geodetic_to_ecef(self.lat, self.lon, self.h)

    def mat_en(self) -> Array:
        return earth.mat_en(self.lat, self.lon)

    def mat_pos_m(self) -> Array:
        """d(ENU metres)/d(dL, dlambda, dh): position-error rows of H."""
        rm, rn = earth.radii(self.lat)
        return np.array(
            [
                [0.0, (rn + self.h) * math.cos(self.lat), 0.0],
                [rm + self.h, 0.0, 0.0],
                [0.0, 0.0, 1.0],
            ]
        )


@dataclass(frozen=True, slots=True)
class Measurement:
    """Residual z (m,), Jacobian H (m, 15), noise R (m, m) and the named blocks of rows."""

    z: Array
    H: Array
    R: Array
    blocks: tuple[tuple[str, int, int], ...] = ()

    def block_list(self) -> tuple[tuple[str, int, int], ...]:
        return self.blocks if self.blocks else (("all", 0, len(self.z)),)


class MeasurementModel(Protocol):
    name: str

    def evaluate(self, state: NominalState) -> Measurement | None: ...


def _point_enu_residual(
    state: NominalState, lever_i: Array, meas_ecef: Array
) -> tuple[Array, Array]:
    """Residual (ENU m) of a body point against an ECEF measurement, and its 3x15 H."""
    men = state.mat_en()
    arm_n = state.mat_ni @ lever_i
    pred = state.pos_ecef() + men @ arm_n
    z = men.T @ (pred - meas_ecef)
    H = np.zeros((3, N_STATES))
    H[:, PHI] = skew(arm_n)
    H[:, DP] = state.mat_pos_m()
    return z, H


@dataclass
class AntennaPositions:
    """GNSS antenna positions of one epoch, each with its lever arm in the sensor frame i.

    ``fixes``: antenna name -> (lat, lon, h, sigma_enu (3,) in m). ``levers_i``: name -> lever
    arm from the IMU to the antenna phase centre in i, m.
    """

    fixes: Mapping[str, tuple[float, float, float, Array | tuple[float, float, float]]]
    levers_i: dict[str, Array]
    name: str = "gnss"
    velocity: GnssVelocity | None = None  # appended as two more rows (one block)
    # each antenna's time-correlated error as Gauss-Markov filter states (InsFilter's
    # augmented states): name -> (index of its E state, its nominal value E, N, U in m). The
    # fix is corrected by the nominal value and H gets +I there (error = nominal - true).
    gm: Mapping[str, tuple[int, Array]] | None = None
    n_states: int = N_STATES

    def evaluate(self, state: NominalState) -> Measurement | None:
        names = [n for n in self.fixes if n in self.levers_i]
        if not names:
            return None
        fixes = [self.fixes[n] for n in names]
        v = self.velocity
        extra = 0 if v is None else 2
        z, H, R = antenna_rows(
            np.array([f[:3] for f in fixes]),
            np.array([self.levers_i[n] for n in names]),
            np.array([f[3] for f in fixes], dtype=np.float64).reshape(-1, 3),
            state.mat_ni,
            state.mat_en(),
            np.array(earth.geodetic_to_ecef_t(state.lat, state.lon, state.h)),
            state.mat_pos_m(),
            extra,
            0.0 if v is None else v.sigma,
        )
        k = len(names)
        blocks = tuple([(n, 3 * i, 3 * i + 3) for i, n in enumerate(names)])
        if v is not None:
            z[3 * k :], H[3 * k :] = v.rows(state)
            blocks = (*blocks, (v.name, 3 * k, 3 * k + 2))
        gm = self.gm
        if gm:
            Hn = np.zeros((H.shape[0], self.n_states))
            Hn[:, :N_STATES] = H
            for i, n in enumerate(names):
                got = gm.get(n)
                if got is not None:
                    j, value = got
                    z[3 * i : 3 * i + 3] += value
                    Hn[3 * i, j] = Hn[3 * i + 1, j + 1] = Hn[3 * i + 2, j + 2] = 1.0
            H = Hn
        return Measurement(z=z, H=H, R=R, blocks=blocks)


@kernel
def antenna_rows(
    geo: Array,
    lev: Array,
    sig: Array,
    C: Array,
    men: Array,
    r_imu: Array,
    mat_pos: Array,
    extra: int,
    extra_sigma: float,
) -> tuple[Array, Array, Array]:
    """Residuals (3k + extra,), H (3k + extra, 15) and the diagonal R of k antenna fixes; the
    ``extra`` rows at the end are zero in z and H, for the caller to fill, with 1-sigma
    ``extra_sigma`` in R.

    ``geo``: (k, 3) measured latitude, longitude (rad), height (m); ``lev``: (k, 3) lever arms
    in i; ``sig``: (k, 3) the fixes' 1-sigma E, N, U (m); ``C``: C_i^n; ``men``:
    ``earth.mat_en``; ``r_imu``: the IMU's ECEF position; ``mat_pos``:
    ``NominalState.mat_pos_m``. Each antenna's rows are z = C_e^n^T (r_imu - r_meas) + C_i^n
    lever, H = [skew(arm) 0 mat_pos 0 0].
    """
    k = geo.shape[0]
    arms = lev @ C.T  # (k, 3) in n
    sl, cl = np.sin(geo[:, 0]), np.cos(geo[:, 0])
    rn = earth.A / np.sqrt(1.0 - earth.E2 * sl * sl)
    meas = np.empty((k, 3))
    meas[:, 0] = (rn + geo[:, 2]) * cl * np.cos(geo[:, 1])
    meas[:, 1] = (rn + geo[:, 2]) * cl * np.sin(geo[:, 1])
    meas[:, 2] = (rn * (1.0 - earth.E2) + geo[:, 2]) * sl
    zk = (r_imu.reshape((1, 3)) - meas) @ men + arms
    z = np.zeros(3 * k + extra)
    z[: 3 * k] = zk.ravel()
    H = np.zeros((3 * k + extra, N_STATES))
    for i in range(k):
        ax, ay, az = arms[i, 0], arms[i, 1], arms[i, 2]
        r = 3 * i
        H[r, 1], H[r, 2] = -az, ay  # skew(arm) rows
        H[r + 1, 0], H[r + 1, 2] = az, -ax
        H[r + 2, 0], H[r + 2, 1] = -ay, ax
        H[r : r + 3, 6:9] = mat_pos
    var = np.full(3 * k + extra, extra_sigma * extra_sigma)
    var[: 3 * k] = (sig * sig).ravel()
    return z, H, np.diag(var)


@dataclass
class GnssVelocity:
    """Horizontal velocity (east, north) of an antenna, m/s, with its lever arm in i."""

    vel_en: tuple[float, float]
    lever_i: Array
    sigma: float
    name: str = "gnss_vel"

    def evaluate(self, state: NominalState) -> Measurement | None:
        z, H = self.rows(state)
        return Measurement(z=z, H=H, R=np.eye(2) * self.sigma**2, blocks=((self.name, 0, 2),))

    def rows(self, state: NominalState) -> tuple[Array, Array]:
        """Residual (2,) and H (2, 15): V_EN + C (omega_ni x lever) - measured."""
        return velocity_rows(
            state.mat_ni,
            np.asarray(state.omega_Ii_i, dtype=np.float64),
            state.lat,
            np.asarray(self.lever_i, dtype=np.float64),
            np.asarray(state.vel_n, dtype=np.float64),
            float(self.vel_en[0]),
            float(self.vel_en[1]),
        )


@kernel
def velocity_rows(
    C: Array, omega_Ii_i: Array, lat: float, lever_i: Array, vel_n: Array, ve: float, vn: float
) -> tuple[Array, Array]:
    """``GnssVelocity.rows``: the east and north residuals of an antenna's velocity (V_E, V_N
    measured ``ve``, ``vn``) and their H rows, for C = C_i^n and the IMU rate omega_Ii^i."""
    w_Ie = OMEGA_IE
    cl, sl = math.cos(lat), math.sin(lat)
    # omega_ni^i = omega_Ii^i - C^T omega_Ie^n (transport rate neglected at cabin speeds)
    wx = omega_Ii_i[0] - C[1, 0] * (w_Ie * cl) - C[2, 0] * (w_Ie * sl)
    wy = omega_Ii_i[1] - C[1, 1] * (w_Ie * cl) - C[2, 1] * (w_Ie * sl)
    wz = omega_Ii_i[2] - C[1, 2] * (w_Ie * cl) - C[2, 2] * (w_Ie * sl)
    lx, ly, lz = lever_i[0], lever_i[1], lever_i[2]
    cx, cy, cz = wy * lz - wz * ly, wz * lx - wx * lz, wx * ly - wy * lx
    ax = C[0, 0] * cx + C[0, 1] * cy + C[0, 2] * cz
    ay = C[1, 0] * cx + C[1, 1] * cy + C[1, 2] * cz
    az = C[2, 0] * cx + C[2, 1] * cy + C[2, 2] * cz
    z = np.empty(2)
    z[0] = vel_n[0] + ax - ve
    z[1] = vel_n[1] + ay - vn
    H = np.zeros((2, N_STATES))
    H[0, 3] = 1.0
    H[1, 4] = 1.0
    # skew(arm) rows E, N
    H[0, 1], H[0, 2] = -az, ay
    H[1, 0], H[1, 2] = az, -ax
    return z, H


@dataclass
class _BodyPoint:
    """A point of the body (lever arm ``lever_i`` in i) measured in ECEF (``pos_ecef``)."""

    lever_i: Array
    pos_ecef: Array

    def point_rows(self, state: NominalState) -> tuple[Array, Array]:
        """The point's residual (ENU m) and its 3x15 H."""
        return _point_enu_residual(state, self.lever_i, self.pos_ecef)


@dataclass
class PointPosition(_BodyPoint):
    """Position of a point of the body measured in ECEF with a 3x3 ENU covariance (for
    example a total-station prism)."""

    cov_enu: Array
    name: str = "point"

    def evaluate(self, state: NominalState) -> Measurement | None:
        z, H = self.point_rows(state)
        return Measurement(z=z, H=H, R=self.cov_enu, blocks=((self.name, 0, 3),))


@dataclass
class PoseMeasurement(_BodyPoint):
    """A full pose: a body point's ECEF position and the sensor attitude mat_ni.

    ``mat_ni_meas`` is the measured C_i^n at that point; ``cov`` is 6x6 over (ENU position m,
    attitude misalignment rad in n).
    """

    mat_ni_meas: Array
    cov: Array
    name: str = "pose"

    def evaluate(self, state: NominalState) -> Measurement | None:
        zp, Hp = self.point_rows(state)
        # C_meas = (I + phi x) C_nom  ->  phi = vee(C_meas C_nom^T - I); residual = -phi
        E = self.mat_ni_meas @ state.mat_ni.T
        phi = 0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
        Ha = np.zeros((3, N_STATES))
        Ha[:, PHI] = -np.eye(3)
        z = np.concatenate([zp, -phi])
        H = np.vstack([Hp, Ha])
        return Measurement(
            z=z, H=H, R=self.cov, blocks=((self.name + ".pos", 0, 3), (self.name + ".att", 3, 6))
        )


@dataclass
class ZeroVelocity:
    """The sensor is (nearly) still: V^n = 0 with 1-sigma ``sigma`` m/s per axis."""

    sigma: float
    name: str = "zupt"

    def evaluate(self, state: NominalState) -> Measurement | None:
        H = np.zeros((3, N_STATES))
        H[:, DV] = np.eye(3)
        return Measurement(
            z=np.asarray(state.vel_n, dtype=float).copy(),
            H=H,
            R=np.eye(3) * self.sigma**2,
            blocks=((self.name, 0, 3),),
        )


@dataclass
class FixedPosition:
    """The sensor stays at a known geodetic point (alignment on a swaying base)."""

    lat: float
    lon: float
    h: float
    sigma_m: float
    name: str = "zpos"
    _ecef: Array = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._ecef = earth.geodetic_to_ecef(self.lat, self.lon, self.h)

    def evaluate(self, state: NominalState) -> Measurement | None:
        z, H = _point_enu_residual(state, np.zeros(3), self._ecef)
        return Measurement(z=z, H=H, R=np.eye(3) * self.sigma_m**2, blocks=((self.name, 0, 3),))


@dataclass
class Stacked:
    """Several models evaluated on the same state and applied as one update."""

    models: list[MeasurementModel]
    name: str = "stacked"

    def evaluate(self, state: NominalState) -> Measurement | None:
        parts = [m.evaluate(state) for m in self.models]
        got = [p for p in parts if p is not None]
        if not got:
            return None
        if len(got) == 1:
            return got[0]
        z = np.concatenate([p.z for p in got])
        H = np.vstack([p.H for p in got])
        n = len(z)
        R = np.zeros((n, n))
        blocks: list[tuple[str, int, int]] = []
        o = 0
        for p in got:
            k = len(p.z)
            R[o : o + k, o : o + k] = p.R
            blocks.extend((name, o + i0, o + i1) for name, i0, i1 in p.block_list())
            o += k
        return Measurement(z=z, H=H, R=R, blocks=tuple(blocks))
