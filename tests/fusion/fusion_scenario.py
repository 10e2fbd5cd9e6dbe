"""A cabin scenario for the navigator tests and the bench: truth, noisy IMU, six antennas.

Table 1 IMU (seeded biases, ARW, accelerometer noise), six antennas on a 6.5 m ring, GNSS
noise 6 mm horizontal / 8.5 mm vertical 1-sigma split half white, half 60 s Gauss-Markov,
receiver latency 10-300 ms. Events are returned in arrival order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusion import earth
from fusion.cabin_config import CabinNavigatorConfig
from fusion.error_model import ImuErrorSpec
from fusion.rotation import mat_from_ypr
from fusion.types import GnssFix, ImuSample

from .fusion_truth import Motion, Truth, gauss_markov, generate

Array = NDArray[np.float64]
RING = 6.5


def antennas_c() -> dict[str, tuple[float, float, float]]:
    return {
        f"gnss{i + 1}": (
            RING * math.cos(math.radians(60 * i)),
            RING * math.sin(math.radians(60 * i)),
            1.2,
        )
        for i in range(6)
    }


@dataclass
class Scenario:
    truth: Truth
    events: list[tuple[float, object]]  # (arrival time, ImuSample | GnssFix)
    cfg: CabinNavigatorConfig


def make(
    duration: float,
    seed: int = 0,
    rate_hz: float = 200.0,
    gnss_hz: float = 20.0,
    motion: Motion | None = None,
    outage: tuple[float, float] | None = None,
    lost: tuple[str, ...] = (),
    lost_after: float = 0.0,
    latency: tuple[float, float] = (0.01, 0.3),
    float_episode: tuple[str, float, float] | None = None,
    spec: ImuErrorSpec | None = None,
    correlated: bool = True,
    fine_align_s: float = 20.0,
    gnss_velocity: bool = False,
) -> Scenario:
    rng = np.random.default_rng(seed)
    spec = spec or ImuErrorSpec()
    motion = motion or Motion()
    mat_ci = mat_from_ypr(math.radians(30.0), 0.0, 0.0)
    lever = np.array([0.5, 0.3, 0.2])
    t0 = 1.7e9
    tr = generate(motion, duration, rate_hz, mat_ci=mat_ci, lever_c=lever, t0=t0)
    n = len(tr.t)
    dt = 1.0 / rate_hz
    bg = rng.normal(0, spec.gyro_bias_init, 3)
    ba = rng.normal(0, spec.accel_bias_init, 3)
    dth = tr.dtheta + bg * dt + rng.normal(0, spec.gyro_arw * math.sqrt(dt), (n, 3))
    dv = tr.dvel + ba * dt + rng.normal(0, spec.accel_vrw * math.sqrt(dt), (n, 3))
    events: list[tuple[float, object]] = []
    jitter = rng.normal(0, 2e-4, n)
    for k in range(n):
        a, v = dth[k], dv[k]
        events.append(
            (
                float(tr.t[k]) + 0.002 + abs(jitter[k]),
                ImuSample(
                    t=float(tr.t[k]),
                    dt=dt,
                    dtheta=(a[0], a[1], a[2]),
                    dvel=(v[0], v[1], v[2]),
                    seq=k % 128,
                    sensor="imu_cabin",
                ),
            )
        )
    ants = antennas_c()
    m = int(duration * gnss_hz)
    tg = t0 + np.arange(1, m) / gnss_hz
    sig = np.array([0.006, 0.006, 0.0085])
    for name, pc in ants.items():
        pts = tr.point_F(tg - t0, np.array(pc))
        a, b = tr.point_F(tg - t0 + 1e-3, np.array(pc)), tr.point_F(tg - t0 - 1e-3, np.array(pc))
        vel = (a - b) / 2e-3 + rng.normal(0, 0.02, pts.shape)
        if correlated:
            wn = rng.normal(0, 1, (len(tg), 3)) * sig / math.sqrt(2)
            gm = np.stack(
                [gauss_markov(rng, len(tg), 1 / gnss_hz, s / math.sqrt(2), 60.0) for s in sig], 1
            )
            pts = pts + wn + gm
        else:
            pts = pts + rng.normal(0, 1, (len(tg), 3)) * sig
        lat_rng = rng.uniform(latency[0], latency[1], len(tg))
        for j, t in enumerate(tg):
            tt = t - t0
            if outage and outage[0] <= tt < outage[1]:
                continue
            if name in lost and tt >= lost_after:
                continue
            q = 4
            s_enu = (0.006, 0.006, 0.0085)
            p = pts[j]
            if (
                float_episode
                and name == float_episode[0]
                and float_episode[1] <= tt < float_episode[2]
            ):
                q = 5
                s_enu = (0.15, 0.15, 0.25)
                p = p + np.array([0.2, -0.1, 0.3])
            lat, lon, h = tr.frame.F_to_geodetic(p)
            events.append(
                (
                    float(t + lat_rng[j]),
                    GnssFix(
                        t=float(t),
                        antenna=name,
                        lat_deg=math.degrees(lat),
                        lon_deg=math.degrees(lon),
                        h_m=h,
                        quality=q,
                        sigma_enu_m=s_enu,
                        vel_en_mps=(float(vel[j, 0]), float(vel[j, 1])) if gnss_velocity else None,
                        t_rx=float(t + lat_rng[j]),
                    ),
                )
            )
    events.sort(key=lambda e: e[0])
    cfg = CabinNavigatorConfig(
        mat_ci=mat_ci,
        imu_lever_c=(0.5, 0.3, 0.2),
        imu_spec=spec,
        imu_rate_hz=rate_hz,
        antennas_c=ants,
        antenna_groups={n: ("beidou" if i % 2 == 0 else "leica") for i, n in enumerate(ants)},
        origin_ecef=tuple(float(x) for x in tr.frame.origin_ecef),  # type: ignore[arg-type]
        use_gnss_velocity=gnss_velocity,
        fine_align_s=fine_align_s,
    )
    return Scenario(tr, events, cfg)


def errors(truth: Truth, est: list) -> tuple[Array, Array, Array]:
    """Times, position errors (N,3) m and attitude errors yaw/pitch/roll (N,3) deg."""
    t = np.array([e.t for e in est])
    pos = np.array([e.pos_F for e in est])
    ypr = np.array([e.ypr_deg for e in est])
    p_true = truth.point_F(t - truth.t[0] + (truth.t[1] - truth.t[0]), np.zeros(3))
    y_true = np.degrees(truth.motion.ypr(t - truth.t[0] + (truth.t[1] - truth.t[0])))
    datt = ypr - y_true
    datt[:, 0] = (datt[:, 0] + 180) % 360 - 180
    _ = earth
    return t, pos - p_true, datt
