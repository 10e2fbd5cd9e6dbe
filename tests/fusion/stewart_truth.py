"""A compact synthetic truth for the Stewart navigator tests (not a test module).

Cabin: slow drift (tracking, ~10 mm/s) plus a 0.15 Hz cable sway; A-B rotator: slowly
varying tilt; Stewart: a small compensating motion about home. The Stewart pose is their
composition through ``fusion.stewart``; the IMU increments come from the exact kinematics
(earth-fixed F frame, normal gravity along the ellipsoid normal, Earth rate), integrated by
Simpson's rule; sensors get white noise of the data-sheet size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from api_schema.config import TotalStationSensor
from api_schema.defaults import default_config, default_sensors
from fusion.atmosphere import reported_distance
from fusion.earth import OMEGA_IE, FastFrame, gravity
from fusion.rotation import mat_from_rotvec, quat_from_mat, ypr_from_mat
from fusion.stewart import (
    ABRotatorParams,
    StewartParams,
    ab_transform,
    inverse_kinematics,
)
from fusion.stewart_config import StationConfig, StewartNavigatorConfig
from fusion.ts_measurements import Station, make_station, observe
from fusion.types import (
    ActuatorSample,
    ImuSample,
    Mode,
    NavEstimate,
    TsObservation,
    WeatherSample,
)

Array = NDArray[np.float64]
ARCSEC = math.pi / 180 / 3600
FRAME = FastFrame()
# the plant's reference layout, from its one home (api_schema.defaults)
PRISMS: dict[str, tuple[float, float, float]] = dict(default_config().geometry.prisms_s_m)
IMU_LEVER_S = np.array([0.3, 0.0, 0.1])
T0 = 1.582616e9  # 2020-02-25 07:33 UTC


def reference_stations() -> tuple[StationConfig, ...]:
    """The reference total stations (api_schema.defaults) with fusion's data-sheet noise."""
    return tuple(
        StationConfig(s.name, s.station_F_m, s.hz_zero_azimuth_deg, s.prism)
        for s in default_sensors()
        if isinstance(s, TotalStationSensor)
    )


def reference_config(**kw: Any) -> StewartNavigatorConfig:
    """A StewartNavigatorConfig on the reference stations and prisms; ``kw`` overrides."""
    kw.setdefault("stations", reference_stations())
    kw.setdefault("prisms_s", dict(PRISMS))
    return StewartNavigatorConfig(**kw)


def stations() -> list[Station]:
    return [
        make_station(FRAME, s.name, s.pos_F, s.hz_zero_azimuth_deg, s.prism)
        for s in reference_stations()
    ]


@dataclass
class Truth:
    ab: ABRotatorParams = field(default_factory=ABRotatorParams)
    sp: StewartParams = field(default_factory=StewartParams)
    speed: float = 1.0  # scales every motion

    # -- the three parts, vectorised over time --------------------------------------------
    def cabin(self, t: Array) -> tuple[Array, Array]:
        s = self.speed
        w = 2 * math.pi * 0.15
        pos = np.stack(
            [
                -20.0 + s * (0.008 * t + 0.03 * np.sin(w * t)),
                25.0 + s * (0.005 * t + 0.02 * np.cos(0.8 * w * t)),
                -158.0 + s * 0.004 * np.sin(0.5 * w * t),
            ],
            axis=1,
        )
        yaw = math.radians(40.0) + s * math.radians(0.05) * np.sin(0.3 * w * t)
        pitch = math.radians(4.0) + s * math.radians(0.08) * np.sin(w * t)
        roll = math.radians(-3.0) + s * math.radians(0.06) * np.cos(w * t)
        return pos, _ypr_mats(yaw, pitch, roll)

    def ab_angles(self, t: Array) -> tuple[Array, Array]:
        s = self.speed
        return (
            math.radians(6.0) + s * math.radians(0.5) * np.sin(2 * math.pi * t / 120.0),
            math.radians(-4.0) + s * math.radians(0.4) * np.cos(2 * math.pi * t / 90.0),
        )

    def internal(self, t: Array) -> tuple[Array, Array]:
        s = self.speed
        w = 2 * math.pi * 0.15
        home = np.array(self.sp.home_s_in_base)
        pos = home[None, :] + s * np.stack(
            [0.02 * np.sin(w * t + 0.4), 0.02 * np.cos(w * t), 0.01 * np.sin(0.5 * w * t)], axis=1
        )
        yaw = s * math.radians(0.5) * np.sin(0.2 * w * t)
        pitch = s * math.radians(1.0) * np.sin(w * t + 1.0)
        roll = s * math.radians(1.0) * np.cos(w * t + 0.3)
        return pos, _ypr_mats(yaw, pitch, roll)

    def stewart(self, t: Array) -> tuple[Array, Array]:
        pos_c, mat_c = self.cabin(t)
        a, b = self.ab_angles(t)
        pos_i, mat_i = self.internal(t)
        off = np.array(self.ab.base_offset)
        piv = np.array(self.ab.pivot_c)
        m_cb = _rx(a) @ _ry(b)
        p_cs = piv[None, :] + np.einsum("kij,kj->ki", m_cb, off[None, :] + pos_i)
        pos = pos_c + np.einsum("kij,kj->ki", mat_c, p_cs)
        mat = mat_c @ m_cb @ mat_i
        return pos, mat

    # -- sensors -------------------------------------------------------------------------
    def imu(self, t_end: float, rate: float = 200.0) -> tuple[list[ImuSample], Array]:
        """IMU samples on (0, t_end] and the truth times; plus the IMU's white noise."""
        dt = 1.0 / rate
        n = round(t_end * rate)
        tk = np.arange(0, 2 * n + 1) * (dt / 2)  # grid with midpoints
        h = 1e-3
        p_m, m_m = self._imu_point(tk - h)
        p_0, m_0 = self._imu_point(tk)
        p_p, m_p = self._imu_point(tk + h)
        vel = (p_p - p_m) / (2 * h)
        acc = (p_p - 2 * p_0 + p_m) / h**2
        w_Ie_F = FRAME.mat_Fe @ np.array([0.0, 0.0, OMEGA_IE])
        g_F = self._gravity_F(p_0)
        f_F = acc + 2 * np.cross(w_Ie_F[None, :], vel) - g_F
        f_i = np.einsum("kji,kj->ki", m_0, f_F)
        dm = np.einsum("kji,kjl->kil", m_m, m_p)  # m_m^T m_p, a rotation of ~1e-5 rad
        w_Fi = (
            0.5
            * np.stack(
                [dm[:, 2, 1] - dm[:, 1, 2], dm[:, 0, 2] - dm[:, 2, 0], dm[:, 1, 0] - dm[:, 0, 1]],
                axis=1,
            )
            / (2 * h)
        )
        w_i = w_Fi + np.einsum("kji,j->ki", m_0, w_Ie_F)
        rng = np.random.default_rng(11)
        arw = math.radians(0.001) / 60.0  # rad/sqrt(s)
        vrw = 10e-6 * 9.80665  # m/s/sqrt(s)
        out = []
        for i in range(n):
            a, m, b = 2 * i, 2 * i + 1, 2 * i + 2
            dth = dt / 6 * (w_i[a] + 4 * w_i[m] + w_i[b]) + arw * math.sqrt(dt) * rng.normal(size=3)
            dv = dt / 6 * (f_i[a] + 4 * f_i[m] + f_i[b]) + vrw * math.sqrt(dt) * rng.normal(size=3)
            out.append(
                ImuSample(
                    float(T0 + tk[b]),
                    dt,
                    _t3(dth),
                    _t3(dv),
                    seq=(i + 1) % 128,
                    sensor="imu_stewart",
                )
            )
        return out, tk[::2]

    def _imu_point(self, t: Array) -> tuple[Array, Array]:
        pos, mat = self.stewart(t)
        return pos + mat @ IMU_LEVER_S, mat

    @staticmethod
    def _gravity_F(pos: Array) -> Array:
        lat, lon, hgt = FRAME.F_to_geodetic(pos[0])
        g0 = FRAME.mat_Fn(lat, lon) @ np.array([0.0, 0.0, -gravity(lat, hgt)])
        lat1, lon1, h1 = FRAME.F_to_geodetic(pos[-1])
        g1 = FRAME.mat_Fn(lat1, lon1) @ np.array([0.0, 0.0, -gravity(lat1, h1)])
        # linear in position between the two ends: good to 1e-9 g over a few metres
        d = pos[-1] - pos[0]
        s = np.clip((pos - pos[0]) @ d / max(float(d @ d), 1e-12), 0.0, 1.0)
        return np.asarray(g0[None, :] + s[:, None] * (g1 - g0)[None, :], dtype=float)

    def ts(
        self,
        t_end: float,
        ppm_atm: float,
        ppm_set: float = 0.0,
        cycle: float = 2.4,
        seed: int = 12,
        station_list: list[Station] | None = None,
    ) -> list[TsObservation]:
        """Each station measures once a cycle, staggered over the cycle."""
        rng = np.random.default_rng(seed)
        sts = station_list or stations()
        obs = []
        times = []
        for c in range(int(t_end / cycle) + 1):
            for i in range(len(sts)):
                tm = c * cycle + (i + 0.5) * cycle / len(sts)
                if 0 < tm <= t_end:
                    times.append((tm, i))
        tarr = np.array([x[0] for x in times])
        pos, mat = self.stewart(tarr)
        for k, (tm, i) in enumerate(times):
            st = sts[i]
            prism = pos[k] + mat[k] @ np.array(PRISMS[st.prism])
            hz, v, d = observe(st, prism)
            sd = st.sigma_dist_m(d)
            obs.append(
                TsObservation(
                    t=T0 + tm,
                    station=st.name,
                    hz_rad=(hz + st.sigma_angle_rad * rng.normal()) % (2 * math.pi),
                    v_rad=v + st.sigma_angle_rad * rng.normal(),
                    slope_m=reported_distance(d, ppm_set, ppm_atm) + sd * rng.normal(),
                    ppm_set=ppm_set,
                    t_rx=T0 + tm + 0.2,
                )
            )
        return obs

    def actuators(
        self,
        t_end: float,
        rate: float = 50.0,
        seed: int = 13,
        ab_sigma: float = 0.4 * ARCSEC,
        leg_sigma: float = 0.3e-3,
    ) -> list[ActuatorSample]:
        rng = np.random.default_rng(seed)
        t = np.arange(1, int(t_end * rate) + 1) / rate
        a, b = self.ab_angles(t)
        pos_i, mat_i = self.internal(t)
        out = []
        for k in range(len(t)):
            legs = inverse_kinematics(self.sp, pos_i[k], mat_i[k]) + leg_sigma * rng.normal(size=6)
            out.append(
                ActuatorSample(
                    float(T0 + t[k]),
                    (float(a[k]) + ab_sigma * rng.normal(), float(b[k]) + ab_sigma * rng.normal()),
                    tuple(float(x) for x in legs),
                )
            )  # type: ignore[arg-type]
        return out

    def cabin_estimates(
        self,
        t_end: float,
        rate: float = 50.0,
        seed: int = 14,
        pos_white_m: float = 1.0e-3,
        pos_slow_m: float = 1.5e-3,
        att_white_deg: float = 0.005,
        att_slow_deg: float = 0.01,
        tau_s: float = 120.0,
    ) -> list[NavEstimate]:
        """The cabin navigator's output: truth + slow Gauss-Markov + white errors."""
        rng = np.random.default_rng(seed)
        t = np.arange(1, int(t_end * rate) + 1) / rate
        pos, mat = self.cabin(t)
        vel = (self.cabin(t + 1e-3)[0] - self.cabin(t - 1e-3)[0]) / 2e-3
        dt = 1.0 / rate
        phi = math.exp(-dt / tau_s)
        q = math.sqrt(1 - phi**2)
        slow_p = rng.normal(size=3) * pos_slow_m
        slow_a = rng.normal(size=3) * math.radians(att_slow_deg)
        sig_p = math.hypot(pos_white_m, pos_slow_m)
        sig_a = math.degrees(math.hypot(math.radians(att_white_deg), math.radians(att_slow_deg)))
        out = []
        for k in range(len(t)):
            slow_p = phi * slow_p + q * pos_slow_m * rng.normal(size=3)
            slow_a = phi * slow_a + q * math.radians(att_slow_deg) * rng.normal(size=3)
            ep = slow_p + pos_white_m * rng.normal(size=3)
            ea = slow_a + math.radians(att_white_deg) * rng.normal(size=3)
            m = mat_from_rotvec(ea) @ mat[k]
            ypr = tuple(math.degrees(x) for x in ypr_from_mat(m))
            q4 = quat_from_mat(m)
            out.append(
                NavEstimate(
                    t=float(T0 + t[k]),
                    body="cabin",
                    pos_F=_t3(pos[k] + ep),
                    vel_F=_t3(vel[k]),
                    quat_FB=(float(q4[0]), float(q4[1]), float(q4[2]), float(q4[3])),
                    ypr_deg=ypr,  # type: ignore[arg-type]
                    sigma_pos_m=(sig_p, sig_p, sig_p),
                    sigma_att_deg=(sig_a, sig_a, sig_a),
                    mode=Mode.GNSS_INS,
                    sources=("gnss1",),
                    aiding_age_s=0.05,
                )
            )
        return out

    def weather(self, t_end: float) -> list[WeatherSample]:
        return [WeatherSample(T0 + k, 15.0, 890.0, 70.0) for k in range(0, int(t_end) + 1)]


def _rz(a: Array) -> Array:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack(
        [np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], axis=1
    )


def _rx(a: Array) -> Array:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack(
        [np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], axis=1
    )


def _ry(a: Array) -> Array:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack(
        [np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], axis=1
    )


def _ypr_mats(yaw: Array, pitch: Array, roll: Array) -> Array:
    return np.asarray(
        _rz(np.broadcast_to(yaw, np.shape(pitch)).copy())
        @ _rx(pitch)
        @ _ry(np.broadcast_to(roll, np.shape(pitch)).copy()),
        dtype=float,
    )


def _t3(v: Array) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


__all__ = [
    "FRAME",
    "IMU_LEVER_S",
    "PRISMS",
    "T0",
    "Truth",
    "ab_transform",
    "reference_config",
    "reference_stations",
    "stations",
]
