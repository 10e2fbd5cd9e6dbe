"""Each sensor's byte stream over a time window: truth -> error model -> wire format.

A window [ta, tb) of one sensor becomes a ``Chunk``: the host times (receive time, or send
time of a driver's request) and the exact bytes, encoded with the adapters' own encoders.
The capture writer (``emit``) asks for the whole run at once; the live streamer asks for
consecutive windows (the sample grids are global, so windows join without a seam).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from adapters.actuators import encode_actuators
from adapters.geocom import GeoComReply, encode_request, parse_reply, parse_request
from adapters.geocom_driver import GeoComPolicy, Pause
from adapters.kvh import encode_frame
from adapters.nmea import encode_gga, encode_gst, encode_rmc
from adapters.wxt import encode_wxt
from api_schema.config import (
    ActuatorSensor,
    GnssSensor,
    ImuSensor,
    TotalStationSensor,
    WeatherSensor,
)
from fusion.atmosphere import ppm_tm30
from fusion.ts_measurements import station_frame
from simulator import attitude as att
from simulator import sensors
from simulator.feed_support import FeedSupportTruth
from simulator.inertial import EarthF, imu_increments
from simulator.instrument import Instrument, StationGeometry

Array = NDArray[np.float64]


@dataclass
class Chunk:
    stream: str
    t: list[float] = field(default_factory=list)
    data: list[bytes] = field(default_factory=list)
    dirs: list[str] | None = None  # None: all "rx"

    def add(self, t: float, data: bytes, direction: str = "rx") -> None:
        self.t.append(t)
        self.data.append(data)
        if direction != "rx" or self.dirs is not None:
            if self.dirs is None:
                self.dirs = ["rx"] * (len(self.t) - 1)
            self.dirs.append(direction)


def rng_for(seed: int, *labels: object) -> np.random.Generator:
    key = "/".join(str(x) for x in labels).encode()
    return np.random.default_rng([seed, *key])


def _grid(t0: float, rate: float, ta: float, tb: float) -> tuple[int, Array]:
    """Global sample grid t0 + k / rate restricted to [ta, tb): first k and the times."""
    k0 = max(0, math.ceil((ta - t0) * rate - 1e-3))
    k1 = max(k0, math.ceil((tb - t0) * rate - 1e-3))
    return k0, t0 + np.arange(k0, k1) / rate


@dataclass(frozen=True)
class Window:
    """What a sensor's chunk is made over: the ``truth``, the run's ``seed``, the window
    [``ta``, ``tb``) and whether the sensors err (``errors``; False: exact readings).
    ``carry``: a dict kept across consecutive windows (live streaming), where each sensor
    leaves the state its errors go on from (biases, correlated errors); None: one window."""

    truth: FeedSupportTruth
    seed: int
    ta: float
    tb: float
    errors: bool = True
    carry: dict[str, Any] | None = None

    def carried(self, name: str) -> Any:
        """What sensor ``name`` left in ``carry`` (None: nothing, or one window)."""
        return None if self.carry is None else self.carry.get(name)

    def keep(self, name: str, state: object) -> None:
        """Leave sensor ``name``'s state in ``carry`` for the next window."""
        if self.carry is not None:
            self.carry[name] = state

    def grid(self, rate: float) -> tuple[int, Array]:
        """The global sample grid of a sensor at ``rate`` in the window (see ``_grid``)."""
        return _grid(self.truth.t_begin, rate, self.ta, self.tb)


def _sampled(w: Window, rate_hz: float, p: dict[str, Any]) -> tuple[int, Array, dict[str, Any]]:
    """A sensor's first global sample index, its sample times in the window and its table
    with its own rate."""
    k0, t = w.grid(float(rate_hz))
    return k0, t, dict(p, rate_hz=float(rate_hz))


def _reordered(
    w: Window,
    name: str,
    k0: int,
    p: dict[str, Any],
    t_rx: Array,
    sent: NDArray[np.bool_],
    period: float,
    **spread: float,
) -> tuple[Array, bool]:
    """UDP: now and then a record arrives after its successor (``reorder_prob``, see
    ``sensors.reorder_late``; ``spread``: its ``span`` and ``margin``). The receive times and
    whether any record is late (its chunk is sorted by time then)."""
    prob = float(p.get("reorder_prob", 0.0))
    if not (w.errors and prob > 0.0):
        return t_rx, False
    rng = rng_for(w.seed, name, k0, "reorder")
    t_rx, late = sensors.reorder_late(rng, t_rx, sent, prob, period, **spread)
    return t_rx, bool(late.any())


def imu_chunk(w: Window, s: ImuSensor, p: dict[str, Any]) -> Chunk:
    truth = w.truth
    k0, t_end, pp = _sampled(w, s.rate_hz, p)
    if t_end.size == 0:
        return Chunk(s.name)
    rate = float(s.rate_hz)
    body = truth.cabin if s.body == "cabin" else truth.stewart
    edges = np.concatenate([[t_end[0] - 1.0 / rate], t_end])
    mat_Bi = att.mat_from_ypr(np.radians(np.asarray(s.mounting.rotation_deg, dtype=float)))
    lever = np.asarray(s.mounting.lever_arm_m, dtype=float)
    dth, dv = imu_increments(body, edges, mat_Bi, lever, EarthF(truth.origin_ecef))
    rng = rng_for(w.seed, s.name, k0)
    m = sensors.imu_model(rng, t_end, dth, dv, pp, w.errors, w.carried(s.name))
    w.keep(s.name, m.carry)
    temp = int(p.get("temp_c", 25))
    g, a, keep = m.dtheta.tolist(), m.dvel.tolist(), m.keep
    # a datagram now and then arrives after its successor (1-2 periods late)
    t_rx, late = _reordered(w, s.name, k0, p, m.t_rx, keep, 1.0 / rate)
    out = Chunk(s.name)
    for i in range(t_end.size):
        if keep[i]:
            out.t.append(float(t_rx[i]))
            out.data.append(encode_frame(g[i], a[i], k0 + i, temp_c=temp))
    if late:
        _sort_by_time(out)
    return out


def _sort_by_time(c: Chunk) -> None:
    """Put a chunk's records in receive order (stable: ties keep their order)."""
    order = sorted(range(len(c.t)), key=c.t.__getitem__)
    c.t = [c.t[i] for i in order]
    c.data = [c.data[i] for i in order]
    if c.dirs is not None:
        c.dirs = [c.dirs[i] for i in order]


def gnss_chunk(
    w: Window, s: GnssSensor, p: dict[str, Any], silent: list[tuple[float, float]] | None = None
) -> Chunk:
    truth, seed, errors = w.truth, w.seed, w.errors
    k0, t, pp = _sampled(w, s.rate_hz, p)
    if t.size == 0:
        return Chunk(s.name)
    e = sensors.gnss_model(rng_for(seed, s.name, k0), t.size, pp, errors, w.carried(s.name))
    w.keep(s.name, e.carry)
    pos_c, ypr_c = truth.cabin.pose(t)
    st = truth.cabin.state(t)
    mat = att.mat_from_ypr(ypr_c)
    ant = np.asarray(s.antenna_c_m, dtype=float)
    omega = att.body_rate(st.ypr, st.ypr_d)
    pos = pos_c + mat @ ant
    vel = st.vel + np.einsum("nij,nj->ni", mat, np.cross(omega, ant))
    ef = EarthF(truth.origin_ecef)
    mat_Fn = ef.mat_Fn(pos)
    pos_meas = pos + np.einsum("nij,nj->ni", mat_Fn, e.err_enu)
    lat, lon, h = ef.geodetic(pos_meas)
    v_enu = np.einsum("nji,nj->ni", mat_Fn, vel)[:, :2] + e.vel_err
    speed = np.hypot(v_enu[:, 0], v_enu[:, 1])
    track = np.degrees(np.arctan2(v_enu[:, 0], v_enu[:, 1])) % 360.0
    sep = float(p["geoid_sep_m"])
    talker = str(p["talker"])
    gap = float(p["sentence_gap_s"])
    mask = sensors.in_intervals(t, silent or [])
    if errors and float(p.get("drop_prob", 0.0)) > 0:
        mask |= rng_for(seed, s.name, k0, "drop").uniform(0.0, 1.0, t.size) < float(p["drop_prob"])
    lat_d, lon_d = np.degrees(lat), np.degrees(lon)
    # an epoch now and then arrives after the next epoch's sentences (1-2 periods late, and
    # after the successor's RMC)
    period = 1.0 / float(s.rate_hz)
    t_rx, late = _reordered(
        w, s.name, k0, p, t + e.latency, ~mask, period, span=2 * gap, margin=gap
    )
    out = Chunk(s.name)
    for i in range(t.size):
        if mask[i]:
            continue
        ti = float(t[i])
        q = int(e.quality[i])
        tr = float(t_rx[i])
        out.add(
            tr,
            encode_gga(
                ti,
                float(lat_d[i]),
                float(lon_d[i]),
                float(h[i]) - sep,
                sep,
                q,
                int(p["n_sats"]),
                float(p["hdop"]),
                talker,
            ),
        )
        sg = e.sigma_enu[i]
        out.add(tr + gap, encode_gst(ti, float(sg[1]), float(sg[0]), float(sg[2]), talker))
        out.add(
            tr + 2 * gap,
            encode_rmc(
                ti,
                float(lat_d[i]),
                float(lon_d[i]),
                float(speed[i]),
                float(track[i]),
                "R" if q == 4 else "F",
                talker,
            ),
        )
    if late:
        _sort_by_time(out)
    return out


def _received(name: str, t: Array, p: dict[str, Any], data: list[bytes]) -> Chunk:
    """The readings ``data`` of the sample times ``t``, each received ``rx_delay_s`` later."""
    d = float(p["rx_delay_s"])
    return Chunk(name, [float(x) + d for x in t.tolist()], data)


def weather_chunk(w: Window, s: WeatherSensor, p: dict[str, Any]) -> Chunk:
    k0, t = w.grid(float(s.rate_hz))
    if t.size == 0:
        return Chunk(s.name)
    temp, pres, hum = w.truth.weather(t)
    noise = sensors.weather_noise(rng_for(w.seed, s.name, k0), t.size, p, w.errors)
    data = [
        encode_wxt(
            float(temp[i] + noise[i, 0]),
            float(np.clip(hum[i] + noise[i, 2], 0.0, 100.0)),
            float(pres[i] + noise[i, 1]),
        )
        for i in range(t.size)
    ]
    return _received(s.name, t, p, data)


def actuator_chunk(w: Window, s: ActuatorSensor, p: dict[str, Any]) -> Chunk:
    k0, t = w.grid(float(s.rate_hz))
    if t.size == 0:
        return Chunk(s.name)
    ch = w.truth.chain(t)
    pp = dict(p, ab_sigma_arcsec=s.ab_sigma_arcsec, leg_sigma_mm=s.leg_sigma_mm)
    n_ab, n_legs = sensors.encoder_noise(rng_for(w.seed, s.name, k0), t.size, pp, w.errors)
    ab = (ch["ab"] + n_ab).tolist()
    legs = (ch["legs"] + n_legs).tolist()
    data = [encode_actuators(ti, ab[i], legs[i]) for i, ti in enumerate(t.tolist())]
    return _received(s.name, t, p, data)


# ---------------------------------------------------------------------------- total stations


def make_instrument(
    truth: FeedSupportTruth,
    s: TotalStationSensor,
    p: dict[str, Any],
    seed: int,
    t0: float,
    errors: bool = True,
    truth_at: Callable[[float], FeedSupportTruth] | None = None,
) -> Instrument:
    """The instrument of station ``s`` looking at ``truth`` (or at ``truth_at(t)``)."""
    ef = EarthF(truth.origin_ecef)
    pos = np.asarray(s.station_F_m, dtype=float)
    geom = StationGeometry(pos, station_frame(ef.frame, pos, math.radians(s.hz_zero_azimuth_deg)))
    prism = np.asarray(truth.cfg.geometry.prisms_s_m[s.prism], dtype=float)
    lost_iv = truth.scn.rel(p.get("lost", []))

    def prism_at(t: float) -> Array:
        tr = truth if truth_at is None else truth_at(t)
        pos_s, ypr_s = tr.stewart.pose(np.array([t]))
        return np.asarray(pos_s + att.mat_from_ypr(ypr_s) @ prism, dtype=float)

    def atm(t: float) -> float:
        tr = truth if truth_at is None else truth_at(t)
        return float(tr.atm_ppm(np.array([t]))[0])

    def lost(t: float) -> bool:
        return bool(sensors.in_intervals(np.array([t]), lost_iv)[0])

    pp = dict(
        p,
        angle_sigma_arcsec=s.angle_sigma_arcsec,
        distance_sigma_mm=s.distance_sigma_mm,
        distance_sigma_ppm=s.distance_sigma_ppm,
    )
    return Instrument(
        s.name, geom, prism_at, atm, lost, pp, rng_for(seed, s.name, "ts"), t0, s.crc, errors
    )


def ts_dialogue(
    w: Window, s: TotalStationSensor, p: dict[str, Any], link_s: float = 0.0005
) -> Chunk:
    """The dialogue of adapters.geocom_driver.GeoComDriver with an instrument, as a capture
    has it: the driver's own policy (``GeoComPolicy``) on simulated time."""
    truth, ta, tb = w.truth, w.ta, w.tb
    inst = make_instrument(truth, s, p, w.seed, ta, w.errors)
    out = Chunk(s.name)
    state = {"t": ta, "trid": 0}
    timeout = float(s.reply_timeout_s)
    turnaround = float(p["turnaround_s"])

    def call(rpc: int, params: tuple[object, ...]) -> GeoComReply | None:
        state["trid"] = state["trid"] % 32767 + 1
        data = encode_request(rpc, params, int(state["trid"]), s.crc)
        t_tx = float(state["t"])
        out.add(t_tx, data, "tx")
        req = parse_request(data)
        assert req is not None
        t_rep, rep, _ = inst.handle(req, t_tx + link_s)
        t_rx = t_rep + link_s
        if t_rx - t_tx > timeout:
            if t_rx < tb:
                out.add(t_rx, rep, "rx")  # arrives late; the driver has given up on it
            state["t"] = t_tx + timeout + turnaround
            return None
        out.add(t_rx, rep, "rx")
        state["t"] = t_rx + turnaround
        return parse_reply(rep)

    def wanted_ppm() -> float:
        temp, pres, hum = truth.weather(np.array([state["t"]]))
        return round(float(ppm_tm30(float(temp[0]), float(pres[0]), float(hum[0]))), 1)

    policy = GeoComPolicy(
        ppm_mode=str(s.ppm_mode),
        ppm_source=wanted_ppm,
        wait_ms=int(p["wait_ms"]),
        lock_status_every=int(p["lock_status_every"]),
        poll_rate_hz=float(s.poll_rate_hz),
        poll_interval_s=float(s.poll_interval_s),
        measure_rpc=str(s.measure_rpc),
        clock=lambda: float(state["t"]),
    )
    steps = policy.steps()
    step = next(steps)
    while state["t"] < tb:
        if isinstance(step, Pause):
            state["t"] = float(state["t"]) + step.seconds
            step = steps.send(None)
        else:
            step = steps.send(call(step.rpc, step.params))
    # drop what falls after the window (the last reply may be late)
    keep = [i for i, t in enumerate(out.t) if t < tb]
    out.t = [out.t[i] for i in keep]
    out.data = [out.data[i] for i in keep]
    if out.dirs is not None:
        out.dirs = [out.dirs[i] for i in keep]
    return out
