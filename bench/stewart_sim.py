"""Stewart navigator on the simulator's truth and sensor models, in process (no wire, no cabin KF).

The simulator's Stewart IMU, total stations (measurement clock, noise, atmosphere, fog), weather
station and encoders feed ``fusion.stewart_navigator`` directly; the cabin's NavEstimate is the
simulator's true cabin pose plus a Gauss-Markov + white error of a chosen size (the cabin
navigator's accuracy is an input here). Prints RMS per phase against the truth.

    .venv/bin/python bench/stewart_sim.py --scenario paper --cabin-pos-mm 5
    .venv/bin/python bench/stewart_sim.py --scenario fog
"""

from __future__ import annotations

import argparse
import dataclasses
import heapq
import json
import math
import time
from typing import Any

import numpy as np

from api_schema.config import ImuSensor, TotalStationSensor
from fusion.rotation import mat_from_quat, mat_from_rotvec, quat_from_mat, ypr_from_mat
from fusion.types import ActuatorSample, ImuSample, Mode, NavEstimate, TsObservation, WeatherSample
from service.navconfig import stewart_config
from simulator import attitude as att
from simulator import sensors, streams
from simulator.emit import scenario_config
from simulator.feed_support import FeedSupportTruth
from simulator.inertial import EarthF, imu_increments
from simulator.scenario import Scenario


def published_cabin(path: str) -> list[NavEstimate]:
    """The cabin poses a replay published (``published.jsonl``), as NavEstimates."""
    out = []
    with open(path) as f:
        for line in f:
            d = json.loads(line)
            if d.get("body") != "cabin":
                continue
            p, v, q, a = d["position"], d["velocity"], d["quaternion"], d["attitude"]
            sp, sa = d["sigma_position"], d["sigma_attitude"]
            out.append(
                NavEstimate(
                    t=d["t"],
                    body="cabin",
                    pos_F=(p["x"], p["y"], p["z"]),
                    vel_F=(v["x"], v["y"], v["z"]),
                    quat_FB=(q["w"], q["x"], q["y"], q["z"]),
                    ypr_deg=(a["yaw"], a["pitch"], a["roll"]),
                    sigma_pos_m=(sp["x"], sp["y"], sp["z"]),
                    sigma_att_deg=(sa["yaw"], sa["pitch"], sa["roll"]),
                    mode=Mode(d["mode"]),
                )
            )
    return out


def events(
    truth: FeedSupportTruth,
    cfg: Any,
    seed: int,
    cab_pos_m: float,
    cab_att_deg: float,
    cab_tau_s: float,
    cabin: list[NavEstimate] | None = None,
) -> list[tuple[float, int, object]]:
    scn = truth.scn
    d = scn.data
    ta, tb = truth.t_begin, truth.t_end
    ev: list[tuple[float, int, object]] = []
    k = 0
    imu = next(s for s in cfg.sensors if isinstance(s, ImuSensor) and s.body == "stewart")
    rate = float(imu.rate_hz)
    k0, t_end = streams._grid(ta, rate, ta, tb)
    edges = np.concatenate([[t_end[0] - 1.0 / rate], t_end])
    mat_Bi = att.mat_from_ypr(np.radians(np.asarray(imu.mounting.rotation_deg, dtype=float)))
    dth, dv = imu_increments(
        truth.stewart,
        edges,
        mat_Bi,
        np.asarray(imu.mounting.lever_arm_m, dtype=float),
        EarthF(truth.origin_ecef),
    )
    m = sensors.imu_model(
        streams.rng_for(seed, imu.name, k0), t_end, dth, dv, dict(d["imu"], rate_hz=rate), True
    )
    g, a = m.dtheta.tolist(), m.dvel.tolist()
    last = -1
    for i in range(t_end.size):
        if not m.keep[i]:
            continue
        gap = i - last - 1
        last = i
        s = ImuSample(
            float(t_end[i]),
            1.0 / rate,
            tuple(g[i]),
            tuple(a[i]),  # type: ignore[arg-type]
            seq=(k0 + i) % 128,
            gap=gap,
            sensor=imu.name,
        )
        ev.append((float(m.t_rx[i]), k, s))
        k += 1
    pts = d["ts"]
    for s in cfg.sensors:
        if not isinstance(s, TotalStationSensor):
            continue
        inst = streams.make_instrument(truth, s, pts, seed, ta)
        while True:
            t_m, t_ready = inst.clock.next()
            if t_ready >= tb:
                break
            if inst.lost(t_m):
                continue
            hz, v, dist = inst.measure(t_m)
            t_rx = t_ready + 0.001
            ev.append(
                (
                    t_rx,
                    k,
                    TsObservation(
                        t_rx - s.instrument_delay_s, s.name, hz, v, dist, inst.ppm_set, 0, t_rx
                    ),
                )
            )
            k += 1
    tw = np.arange(math.ceil(ta), tb, 1.0)
    temp, pres, hum = truth.weather(tw)
    nz = sensors.weather_noise(np.random.default_rng(seed + 1), tw.size, d["weather_sensor"], True)
    for i in range(tw.size):
        ev.append(
            (
                float(tw[i]) + 0.01,
                k,
                WeatherSample(
                    float(tw[i]),
                    float(temp[i] + nz[i, 0]),
                    float(pres[i] + nz[i, 1]),
                    float(hum[i] + nz[i, 2]),
                ),
            )
        )
        k += 1
    pa = d["actuators"]
    tact = ta + np.arange(0, int((tb - ta) * float(pa["rate_hz"]))) / float(pa["rate_hz"])
    ch = truth.chain(tact)
    n_ab, n_legs = sensors.encoder_noise(np.random.default_rng(seed + 2), tact.size, pa, True)
    ab = ch["ab"] + n_ab
    legs = ch["legs"] + n_legs
    for i in range(tact.size):
        ev.append(
            (
                float(tact[i]) + 0.002,
                k,
                ActuatorSample(
                    float(tact[i]),
                    (float(ab[i, 0]), float(ab[i, 1])),
                    tuple(float(x) for x in legs[i]),
                ),
            )
        )  # type: ignore[arg-type]
        k += 1
    if cabin is not None:
        for e in cabin:
            ev.append((e.t + 0.001, k, e))
            k += 1
        return ev
    # the cabin navigator's output: truth + slow Gauss-Markov (3/4 of the variance) + white
    tc = ta + np.arange(0, int((tb - ta) * 50.0)) / 50.0
    pos, ypr = truth.cabin.pose(tc)
    st = truth.cabin.state(tc)
    mats = att.mat_from_ypr(ypr)
    rng = np.random.default_rng(seed + 3)
    phi = math.exp(-0.02 / cab_tau_s)
    q = math.sqrt(1 - phi * phi)
    sp, sa = cab_pos_m * math.sqrt(0.75), math.radians(cab_att_deg) * math.sqrt(0.75)
    wp, wa = cab_pos_m * 0.5, math.radians(cab_att_deg) * 0.5
    slow_p = rng.normal(size=3) * sp
    slow_a = rng.normal(size=3) * sa
    for i in range(tc.size):
        slow_p = phi * slow_p + q * sp * rng.normal(size=3)
        slow_a = phi * slow_a + q * sa * rng.normal(size=3)
        mm = mat_from_rotvec(slow_a + wa * rng.normal(size=3)) @ mats[i]
        qq = quat_from_mat(mm)
        p_est = pos[i] + slow_p + wp * rng.normal(size=3)
        e = NavEstimate(
            t=float(tc[i]),
            body="cabin",
            pos_F=tuple(float(x) for x in p_est),  # type: ignore[arg-type]
            vel_F=tuple(float(x) for x in st.vel[i]),  # type: ignore[arg-type]
            quat_FB=tuple(float(x) for x in qq),  # type: ignore[arg-type]
            ypr_deg=tuple(math.degrees(x) for x in ypr_from_mat(mm)),  # type: ignore[arg-type]
            sigma_pos_m=(cab_pos_m,) * 3,
            sigma_att_deg=(cab_att_deg,) * 3,
            mode=Mode.GNSS_INS,
        )
        ev.append((float(tc[i]) + 0.005, k, e))
        k += 1
    return ev


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cabin-pos-mm", type=float, default=5.0)
    ap.add_argument("--cabin-att-deg", type=float, default=0.02)
    ap.add_argument("--cabin-tau-s", type=float, default=60.0)
    ap.add_argument("--cabin-published", help="cabin poses from a replay's published.jsonl")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        help="StewartNavigatorConfig field=value (float), e.g. cabin_error_tau_s=300",
    )
    args = ap.parse_args()
    from fusion.stewart_navigator import StewartNavigator

    scn = Scenario.load(args.scenario)
    cfg = scenario_config(scn)
    truth = FeedSupportTruth(scn, cfg, args.seed)
    t0 = time.perf_counter()
    cab = published_cabin(args.cabin_published) if args.cabin_published else None
    ev = events(
        truth, cfg, args.seed, args.cabin_pos_mm * 1e-3, args.cabin_att_deg, args.cabin_tau_s, cab
    )
    heapq.heapify(ev)
    t1 = time.perf_counter()
    over = {k: float(v) for k, v in (kv.split("=", 1) for kv in args.set)}
    nav = StewartNavigator(dataclasses.replace(stewart_config(cfg), **over))  # type: ignore[arg-type]
    out: list[NavEstimate] = []
    n = 0
    while ev:
        _, _, o = heapq.heappop(ev)
        if isinstance(o, ImuSample):
            e = nav.feed_imu(o)
            n += 1
            if e is not None and n % 10 == 0:
                out.append(e)
        elif isinstance(o, TsObservation):
            nav.feed_ts(o)
        elif isinstance(o, WeatherSample):
            nav.feed_weather(o)
        elif isinstance(o, ActuatorSample):
            nav.feed_actuators(o)
        elif isinstance(o, NavEstimate):
            nav.feed_cabin(o)
    t2 = time.perf_counter()
    t = np.array([e.t for e in out])
    pos, ypr = truth.stewart.pose(t)
    mats = att.mat_from_ypr(ypr)
    ep = np.array([e.pos_F for e in out]) - pos
    ea = np.empty((t.size, 3))
    for i, e in enumerate(out):
        y1 = np.array(ypr_from_mat(mat_from_quat(np.array(e.quat_FB))))
        y0 = np.array(ypr_from_mat(mats[i]))
        ea[i] = np.degrees((y1 - y0 + math.pi) % (2 * math.pi) - math.pi)
    modes = np.array([str(e.mode) for e in out])
    print(
        f"{args.scenario}: {n} IMU samples, events {t1 - t0:.1f} s, navigator {t2 - t1:.1f} s "
        f"({1e6 * (t2 - t1) / max(n, 1):.0f} us per IMU sample incl. aiding)"
    )
    print(
        f"cabin error model: {args.cabin_pos_mm} mm, {args.cabin_att_deg} deg per axis, "
        f"tau {args.cabin_tau_s} s"
        if cab is None
        else f"cabin poses from {args.cabin_published}; overrides {over}"
    )
    for ph in scn.phases():
        sel = (t >= ph.start) & (t < ph.end)
        if not sel.any():
            continue
        rp = np.sqrt(np.mean(ep[sel] ** 2, axis=0)) * 1e3
        ra = np.sqrt(np.mean(ea[sel] ** 2, axis=0))
        mv, cnt = np.unique(modes[sel], return_counts=True)
        print(
            f"  {ph.name:9s} RMS X Y Z mm {rp[0]:6.2f} {rp[1]:6.2f} {rp[2]:6.2f}   "
            f"yaw pitch roll deg {ra[0]:.4f} {ra[1]:.4f} {ra[2]:.4f}   modes "
            + ", ".join(f"{m_}:{c}" for m_, c in zip(mv, cnt, strict=True))
        )
    step = np.linalg.norm(np.diff(ep, axis=0), axis=1) * 1e3
    ch = np.where(modes[1:] != modes[:-1])[0]
    for i in ch:
        near = np.abs(t[1:] - t[i + 1]) < 10.0
        print(
            f"  switch {modes[i]} -> {modes[i + 1]} at {t[i + 1] - scn.t_start:7.1f} s: "
            f"largest step within 10 s {step[near].max():.3f} mm"
        )
    st = nav.status()
    print(
        "  counters:",
        {
            k_: (c.used, c.rejected_gate, c.refused_quality, c.too_old)
            for k_, c in st.counters.items()
        },
    )
    print("  detail:", st.detail, "nis", st.nis_mean)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
