"""Drive a StewartNavigator through the synthetic truth in arrival order (not a test module)."""

from __future__ import annotations

import dataclasses
import heapq
import math
from dataclasses import dataclass

import numpy as np

from fusion.rotation import mat_from_quat
from fusion.stewart_navigator import StewartNavigator, StewartNavigatorConfig
from fusion.types import NavEstimate, TsObservation
from tests.fusion.stewart_truth import T0, Truth, reference_config


@dataclass
class RunResult:
    t: np.ndarray
    err_pos: np.ndarray  # (N, 3) m
    err_att_deg: np.ndarray  # (N, 3) yaw, pitch, roll
    modes: list[str]
    estimates: list[NavEstimate]
    nav: StewartNavigator


def run(
    t_end: float,
    cfg: StewartNavigatorConfig | None = None,
    ts_gap: tuple[float, float] | None = None,
    truth: Truth | None = None,
    ppm_atm: float = 38.0,
    weather: bool = True,
    ts_latency_s: float = 0.2,
    ts_filter=None,  # type: ignore[no-untyped-def]
    out_every: int = 4,
    cabin: bool = True,
    chain_gap: tuple[float, float] | None = None,
    ts_repeat: int = 0,
) -> RunResult:
    tr = truth or Truth()
    nav = StewartNavigator(cfg or reference_config())
    imu, _ = tr.imu(t_end)
    events: list[tuple[float, int, str, object]] = []
    k = 0
    for s in imu:
        events.append((s.t, k, "imu", s))
        k += 1
    for o in tr.ts(t_end, ppm_atm):
        if ts_gap is not None and ts_gap[0] <= o.t - T0 < ts_gap[1]:
            continue
        if ts_filter is not None:
            o = ts_filter(o)
            if o is None:
                continue
        assert isinstance(o, TsObservation)
        # arrival at t_rx (the truth's t + latency): a tampered t keeps its arrival time
        events.append((o.t_rx - 0.2 + ts_latency_s, k, "ts", o))
        k += 1
        for j in range(ts_repeat):  # polled again before the next measurement: a repeat
            rep = dataclasses.replace(o, angles_fresh=False, dist_fresh=False)
            events.append((o.t_rx - 0.2 + ts_latency_s + 0.01 * (j + 1), k, "ts", rep))
            k += 1
    if weather:
        for w in tr.weather(t_end):
            events.append((w.t, k, "wx", w))
            k += 1
    for a in tr.actuators(t_end):
        if chain_gap is not None and chain_gap[0] <= a.t - T0 < chain_gap[1]:
            continue
        events.append((a.t + 0.002, k, "act", a))
        k += 1
    for e in tr.cabin_estimates(t_end) if cabin else []:
        events.append((e.t + 0.01, k, "cab", e))
        k += 1
    heapq.heapify(events)
    ests: list[NavEstimate] = []
    n_imu = 0
    while events:
        _, _, kind, obj = heapq.heappop(events)
        if kind == "imu":
            est = nav.feed_imu(obj)  # type: ignore[arg-type]
            n_imu += 1
            if est is not None and n_imu % out_every == 0:
                ests.append(est)
        elif kind == "ts":
            nav.feed_ts(obj)  # type: ignore[arg-type]
        elif kind == "wx":
            nav.feed_weather(obj)  # type: ignore[arg-type]
        elif kind == "act":
            nav.feed_actuators(obj)  # type: ignore[arg-type]
        else:
            nav.feed_cabin(obj)  # type: ignore[arg-type]
    t = np.array([e.t - T0 for e in ests])
    pos, mat = tr.stewart(t)
    ep = np.array([e.pos_F for e in ests]) - pos
    ea = []
    for i, e in enumerate(ests):
        m = mat_from_quat(np.array(e.quat_FB))
        d = m @ mat[i].T  # small rotation in F: yaw ~ about z, pitch/roll about body x, y
        rv = 0.5 * np.array([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1]])
        rb = mat[i].T @ rv
        ea.append([math.degrees(rv[2]), math.degrees(rb[0]), math.degrees(rb[1])])
    return RunResult(t, ep, np.array(ea), [str(e.mode) for e in ests], ests, nav)


def rms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(np.square(x), axis=0))
