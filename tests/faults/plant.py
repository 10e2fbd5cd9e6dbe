"""A static plant on loopback: every sensor of a FeedNavConfig, in its real wire format.

The feed cabin hangs still at the focal point of a source at the zenith, the A-B rotator at
zero and the Stewart legs at home, so the truth of both bodies is known exactly and never
moves: a fault test can check the published pose against it to the millimetre. The bytes
come from the adapters' own encoders (KVH frames, NMEA GGA+GST+RMC, WXT, actuator JSON) and
a GeoCOM instrument server that answers the driver's dialogue from the station geometry.

Sensor time is the host's: IMU frames are sent at their rate, NMEA epochs are tagged with
the UTC of the 20 Hz grid they belong to. Every stream goes through ``Plant.send`` where a
test can make it silent, corrupt it, split it, flood it or shift its tags; ``sent`` counts
the frames the plant put on the wire (good ones in ``sent``, deliberately bad ones in
``bad``), so a test can compare them with what the service says it received.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import socket
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from adapters.actuators import encode_actuators
from adapters.geocom import encode_reply, parse_request
from adapters.kvh import encode_frame
from adapters.nmea import encode_gga, encode_gst, encode_rmc
from adapters.wxt import encode_wxt
from api_schema.config import (
    ActuatorSensor,
    FeedNavConfig,
    GnssSensor,
    ImuSensor,
    TotalStationSensor,
    WeatherSensor,
)
from fusion.atmosphere import ppm_tm30
from fusion.earth import FastFrame
from fusion.rotation import mat_from_ypr
from fusion.stewart import inverse_kinematics
from fusion.ts_measurements import make_station, observe
from service.navconfig import stewart_config
from simulator.inertial import EarthF

Vec = tuple[float, float, float]
GEOID_SEP_M = -30.0


class PtyPort:
    """A serial device that can vanish: a pseudo-terminal behind a stable symlink.

    ``unplug()`` closes the master side (the reader sees the line hang up) and removes the
    link; ``plug()`` opens a new pseudo-terminal and points the link at it.
    """

    def __init__(self, link: Path) -> None:
        self.link = link
        self.master: int | None = None
        self.lock = threading.Lock()
        self.plug()

    @property
    def url(self) -> str:
        return f"serial://{self.link}?baud=115200"

    def plug(self) -> None:
        with self.lock:
            master, slave = os.openpty()
            tty.setraw(slave)
            os.set_blocking(master, False)
            tmp = self.link.with_name(self.link.name + ".new")
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            tmp.symlink_to(os.ttyname(slave))
            os.replace(tmp, self.link)
            os.close(slave)  # the device node stays while the master is open
            self.master = master

    def unplug(self) -> None:
        with self.lock:
            if self.master is not None:
                os.close(self.master)
                self.master = None
            with contextlib.suppress(FileNotFoundError):
                self.link.unlink()

    def write(self, data: bytes) -> None:
        with self.lock:
            if self.master is None:
                return
            with contextlib.suppress(BlockingIOError, OSError):
                os.write(self.master, data)

    def close(self) -> None:
        self.unplug()


def udp_target(transport: str) -> tuple[str, int]:
    host, _, port = transport.split("://", 1)[1].partition(":")
    return host, int(port)


@dataclass
class Truth:
    pos_c: np.ndarray
    mat_Fc: np.ndarray
    pos_s: np.ndarray
    mat_Fs: np.ndarray
    legs: np.ndarray


def static_truth(cfg: FeedNavConfig, yaw_deg: float = 20.0) -> Truth:
    """Cabin and platform when the source is at the zenith, rotator at 0, legs at home."""
    scfg = stewart_config(cfg)
    st = scfg.stewart
    ab = scfg.ab
    r_f = cfg.geometry.reflector_radius_m - cfg.geometry.focal_length_m
    pos_s = np.array([0.0, 0.0, -r_f])
    mat = mat_from_ypr(math.radians(yaw_deg), 0.0, 0.0)
    home = np.asarray(st.home_s_in_base, dtype=float)
    pos_c_s = np.asarray(ab.pivot_c) + np.asarray(ab.base_offset) + home
    pos_c = pos_s - mat @ pos_c_s
    legs = inverse_kinematics(st, home, np.eye(3))
    return Truth(pos_c, mat, pos_s, mat.copy(), np.asarray(legs, dtype=float))


@dataclass
class StationBehaviour:
    """How a plant's total station answers (a test switches these while it runs)."""

    error_rc: int | None = None  # answer every 2108 with this RC (e.g. 1285: no distance)
    error_every: int = 0  # ... or only every n-th 2108
    out_of_order: bool = False  # answer 2108 with the previous TrId first
    wrong_trid: bool = False  # answer 2108 with a TrId never asked for
    garbage: bool = False  # a line of junk before each reply
    bad_crc: bool = False  # (crc sensors) a wrong CRC on each 2108 reply
    prism: str | None = None  # measure this prism instead of the configured one
    drop_after: int | None = None  # close the connection after this many 2108 replies
    reply_delay_s: float = 0.15
    stats: dict[str, int] = field(default_factory=dict)

    def count(self, key: str) -> None:
        self.stats[key] = self.stats.get(key, 0) + 1


class Plant:
    """Stream every enabled sensor of ``cfg`` to the service (UDP, pty or TCP) in real time.

    Runs an asyncio loop in a thread. ``mutate[name]`` (bytes -> list of datagrams/chunks)
    intercepts a stream; ``silent`` holds streams that send nothing; ``gnss_offset[name]``
    moves an antenna (m, F); ``gnss_quality[name]`` sets its GGA quality; ``gnss_tag_shift_s``
    shifts every NMEA time tag (a step of the receivers' clock against the host's).
    """

    def __init__(self, cfg: FeedNavConfig, seed: int = 0, noise: bool = True) -> None:
        self.cfg = cfg
        self.truth = static_truth(cfg)
        self.frame = FastFrame(cfg.site.origin_ecef_m)
        self.rng = np.random.default_rng(seed)
        self.noise = noise
        self.mutate: dict[str, Callable[[bytes], list[bytes]]] = {}
        self.silent: set[str] = set()
        self.gnss_offset: dict[str, Vec] = {}
        self.gnss_quality: dict[str, int] = {}
        self.gnss_tag_shift_s = 0.0
        self.rate_factor: dict[str, float] = {}
        self.sent: dict[str, int] = {}
        self.bad: dict[str, int] = {}
        self.behaviour: dict[str, StationBehaviour] = {}
        self.serial_writers: dict[str, Callable[[bytes], None]] = {}
        self.on_sent: Callable[[str, bytes, float], None] | None = None  # (name, data, time)
        # (scheduled time, send time) of every IMU frame, when a bench asks for it
        self.imu_log: dict[str, list[tuple[float, float]]] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._stop: asyncio.Event | None = None
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        self._servers: list[asyncio.base_events.Server] = []
        self._ts_writers: dict[str, set[asyncio.StreamWriter]] = {}
        self._ts_tasks: set[asyncio.Task[Any]] = set()
        self._prepare()

    # ------------------------------------------------------------------ truth -> sensor data

    def _prepare(self) -> None:
        cfg, tr = self.cfg, self.truth
        earth = EarthF(cfg.site.origin_ecef_m)
        self.imu_inc: dict[str, tuple[np.ndarray, np.ndarray, float]] = {}
        for s in cfg.sensors:
            if isinstance(s, ImuSensor):
                mat_FB = tr.mat_Fc if s.body == "cabin" else tr.mat_Fs
                pos_B = tr.pos_c if s.body == "cabin" else tr.pos_s
                mat_Bi = mat_from_ypr(*(math.radians(a) for a in s.mounting.rotation_deg))
                mat_iF = (mat_FB @ mat_Bi).T
                pos_i = pos_B + mat_FB @ np.asarray(s.mounting.lever_arm_m)
                g_F = earth.gravity_F(pos_i[None, :])[0]
                omega = mat_iF @ earth.omega_F
                f = mat_iF @ (-g_F)
                dt = 1.0 / s.rate_hz
                self.imu_inc[s.name] = (omega * dt, f * dt, dt)
        self.antenna_F: dict[str, np.ndarray] = {}
        for s in cfg.sensors:
            if isinstance(s, GnssSensor):
                self.antenna_F[s.name] = tr.pos_c + tr.mat_Fc @ np.asarray(s.antenna_c_m)
        self.prism_F = {
            name: tr.pos_s + tr.mat_Fs @ np.asarray(p)
            for name, p in cfg.geometry.prisms_s_m.items()
        }
        self.stations = {
            s.name: make_station(self.frame, s.name, s.station_F_m, s.hz_zero_azimuth_deg, s.prism)
            for s in cfg.sensors
            if isinstance(s, TotalStationSensor)
        }
        self.weather = (15.0, 890.0, 60.0)  # temp C, pressure hPa, humidity %
        self.atm_ppm = ppm_tm30(*self.weather)

    def imu_frame(self, name: str, seq: int) -> bytes:
        dth, dv, _ = self.imu_inc[name]
        if self.noise:
            dth = dth + self.rng.normal(0.0, 2e-8, 3)
            dv = dv + self.rng.normal(0.0, 2e-6, 3)
        return encode_frame(tuple(dth.tolist()), tuple(dv.tolist()), seq % 128)  # type: ignore[arg-type]

    def nmea_epoch(self, name: str, t_tag: float) -> list[bytes]:
        p = self.antenna_F[name] + np.asarray(self.gnss_offset.get(name, (0.0, 0.0, 0.0)))
        q = self.gnss_quality.get(name, 4)
        if self.noise:
            p = p + self.rng.normal(0.0, [0.003, 0.003, 0.005])
            if q != 4:  # RTK float: decimetre noise
                p = p + self.rng.normal(0.0, [0.03, 0.03, 0.05])
        lat, lon, h = self.frame.F_to_geodetic(p)
        sig = (0.006, 0.006, 0.0085) if q == 4 else (0.15, 0.15, 0.25)
        lat_d, lon_d = math.degrees(lat), math.degrees(lon)
        return [
            encode_gga(t_tag, lat_d, lon_d, h - GEOID_SEP_M, GEOID_SEP_M, q),
            encode_gst(t_tag, sig[1], sig[0], sig[2]),
            encode_rmc(t_tag, lat_d, lon_d, 0.0, 0.0),
        ]

    def ts_values(self, name: str, prism: str | None = None) -> tuple[float, float, float]:
        st = self.stations[name]
        hz, v, d = observe(st, self.prism_F[prism or st.prism])
        d /= 1.0 + self.atm_ppm * 1e-6  # the instrument's ppm is 0: it reports uncorrected
        if self.noise:
            hz += float(self.rng.normal(0.0, 0.3 / 206265.0))
            v += float(self.rng.normal(0.0, 0.3 / 206265.0))
            d += float(self.rng.normal(0.0, 0.0003))
        return hz % (2 * math.pi), v, d

    # ------------------------------------------------------------------ sending

    def send(self, name: str, data: bytes, target: tuple[str, int] | None) -> None:
        """Put one frame of ``name`` on the wire (through the test's mutation, if any)."""
        if name in self.silent:
            return
        self.sent[name] = self.sent.get(name, 0) + 1
        mut = self.mutate.get(name)
        chunks = mut(data) if mut is not None else [data]
        for c in chunks:
            self._raw(name, c, target)

    def send_bad(self, name: str, data: bytes, n: int = 1) -> None:
        """Put a deliberately bad frame on the wire (counted in ``bad``)."""
        self.bad[name] = self.bad.get(name, 0) + n
        self._raw(name, data, self._targets.get(name))

    def _raw(self, name: str, data: bytes, target: tuple[str, int] | None) -> None:
        w = self.serial_writers.get(name)
        if w is not None:
            w(data)
            return
        if target is not None:
            with contextlib.suppress(OSError):
                self._sock.sendto(data, target)
            if self.on_sent is not None:
                self.on_sent(name, data, time.time())

    def call(self, fn: Callable[[], Any]) -> None:
        """Run ``fn`` on the plant's loop thread (thread-safe)."""
        assert self._loop is not None
        done = threading.Event()

        def run() -> None:
            try:
                fn()
            finally:
                done.set()

        self._loop.call_soon_threadsafe(run)
        done.wait(5.0)

    # ------------------------------------------------------------------ tasks

    async def _periodic(self, rate: float, name: str, tick: Callable[[int, float], None]) -> None:
        assert self._stop is not None
        t0 = time.time()
        k = 0
        cur = self.rate_factor.get(name, 1.0)
        while not self._stop.is_set():
            f = self.rate_factor.get(name, 1.0)
            now = time.time()
            if f != cur:  # a new rate: a new grid from now
                cur, t0, k = f, now, 0
            due = t0 + k / (rate * f)
            if due > now:
                await asyncio.sleep(due - now)
                continue
            if now - due > 1.0:  # the loop was starved: skip ahead, the counter says so
                t0, k = now, 0
                due = now
            tick(k, due)
            k += 1

    def _imu_task(self, s: ImuSensor) -> Any:
        target = self._targets.get(s.name)
        seq = [0]

        def tick(_: int, due: float) -> None:
            frame = self.imu_frame(s.name, seq[0])
            t_send = time.time()  # (before the send: a frame cannot leave earlier)
            self.send(s.name, frame, target)
            seq[0] += 1
            if self.imu_log is not None:
                self.imu_log.setdefault(s.name, []).append((due, t_send))

        return self._periodic(s.rate_hz, s.name, tick)

    def _gnss_task(self, s: GnssSensor) -> Any:
        target = self._targets.get(s.name)
        period = 1.0 / s.rate_hz

        def tick(_: int, due: float) -> None:
            t_tag = math.floor(due / period + 1e-6) * period + self.gnss_tag_shift_s
            for line in self.nmea_epoch(s.name, t_tag):
                self.send(s.name, line, target)

        return self._periodic(s.rate_hz, s.name, tick)

    def _weather_task(self, s: WeatherSensor) -> Any:
        target = self._targets.get(s.name)

        def tick(_: int, __: float) -> None:
            t, p, h = self.weather
            self.send(s.name, encode_wxt(t, h, p), target)

        return self._periodic(s.rate_hz, s.name, tick)

    def _actuator_task(self, s: ActuatorSensor) -> Any:
        target = self._targets.get(s.name)
        legs = self.truth.legs.tolist()

        def tick(_: int, due: float) -> None:
            self.send(s.name, encode_actuators(due, (0.0, 0.0), legs), target)

        return self._periodic(s.rate_hz, s.name, tick)

    async def _ts_client(
        self, s: TotalStationSensor, reader: asyncio.StreamReader, writer: asyncio.StreamWriter
    ) -> None:
        b = self.behaviour.setdefault(s.name, StationBehaviour())
        self._ts_writers.setdefault(s.name, set()).add(writer)
        task = asyncio.current_task()
        if task is not None:
            self._ts_tasks.add(task)
        n_mea = 0
        prev_trid: int | None = None
        try:
            while True:
                line = await reader.readline()
                if not line:
                    return
                req = parse_request(line.rstrip(b"\r\n"))
                if req is None:
                    b.count("bad_request")
                    continue
                if s.name in self.silent:
                    continue
                out: list[bytes] = []
                if req.rpc == 2108:
                    n_mea += 1
                    await asyncio.sleep(b.reply_delay_s)
                    rc = 0
                    if b.error_rc is not None and (
                        b.error_every <= 1 or n_mea % b.error_every == 0
                    ):
                        rc = b.error_rc
                    if rc == 0:
                        hz, v, d = self.ts_values(s.name, b.prism)
                        vals: tuple[object, ...] = (hz, v, d)
                    else:
                        vals = (0.0, 0.0, 0.0)
                    if b.garbage:
                        out.append(b"#@!garbage-line-from-instrument\r\n")
                        b.count("garbage")
                    if b.out_of_order and prev_trid is not None:
                        out.append(encode_reply(0, (1.0, 1.5, 100.0), trid=prev_trid, crc=s.crc))
                        b.count("out_of_order")
                    if b.wrong_trid:
                        wrong = (req.trid or 0) + 1000
                        out.append(encode_reply(0, (1.0, 1.5, 100.0), trid=wrong, crc=s.crc))
                        b.count("wrong_trid")
                    reply = encode_reply(rc, vals, trid=req.trid, crc=s.crc)
                    if b.bad_crc and s.crc:
                        reply = _break_crc(reply)
                        b.count("bad_crc")
                    out.append(reply)
                    b.count(f"rc_{rc}")
                    prev_trid = req.trid
                elif req.rpc == 6021:
                    out.append(encode_reply(0, (1,), trid=req.trid, crc=s.crc))
                else:
                    out.append(encode_reply(0, (), trid=req.trid, crc=s.crc))
                self.sent[s.name] = self.sent.get(s.name, 0) + 1
                for o in out:
                    writer.write(o)
                await writer.drain()
                if req.rpc == 2108 and b.drop_after is not None and n_mea >= b.drop_after:
                    b.drop_after = None
                    b.count("dropped_connection")
                    writer.close()
                    return
        except (ConnectionError, OSError, asyncio.CancelledError):
            return  # (a cancelled client must not re-raise into the server's callback)
        finally:
            self._ts_writers.get(s.name, set()).discard(writer)
            writer.close()
            if task is not None:
                self._ts_tasks.discard(task)

    def drop_ts(self, name: str) -> None:
        """Close every open connection of a total station (from any thread)."""

        def close() -> None:
            for w in list(self._ts_writers.get(name, ())):
                w.close()

        self.call(close)

    async def _main(self, started: threading.Event) -> None:
        self._stop = asyncio.Event()
        self._targets: dict[str, tuple[str, int] | None] = {}
        tasks = []
        for s in self.cfg.sensors:
            if not s.enabled:
                continue
            if isinstance(s, TotalStationSensor):
                host, port = udp_target(s.transport)
                srv = await asyncio.start_server(
                    lambda r, w, s=s: self._ts_client(s, r, w), host, port
                )
                self._servers.append(srv)
                continue
            self._targets[s.name] = (
                udp_target(s.transport) if s.transport.startswith("udp://") else None
            )
            if isinstance(s, ImuSensor):
                tasks.append(asyncio.create_task(self._imu_task(s)))
            elif isinstance(s, GnssSensor):
                tasks.append(asyncio.create_task(self._gnss_task(s)))
            elif isinstance(s, WeatherSensor):
                tasks.append(asyncio.create_task(self._weather_task(s)))
            elif isinstance(s, ActuatorSensor):
                tasks.append(asyncio.create_task(self._actuator_task(s)))
        started.set()
        await self._stop.wait()
        for t in tasks:
            t.cancel()
        for srv in self._servers:
            srv.close()
        for ws in self._ts_writers.values():
            for w in ws:
                w.close()
        tasks += list(self._ts_tasks)
        for t in self._ts_tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)

    def start(self) -> Plant:
        started = threading.Event()

        def run() -> None:
            loop = asyncio.new_event_loop()
            self._loop = loop
            try:
                loop.run_until_complete(self._main(started))
            finally:
                loop.close()

        self._thread = threading.Thread(target=run, name="plant", daemon=True)
        self._thread.start()
        if not started.wait(10.0):
            raise RuntimeError("plant did not start")
        return self

    def stop(self) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(10.0)
        self._sock.close()

    def __enter__(self) -> Plant:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _break_crc(reply: bytes) -> bytes:
    head, _, rest = reply.partition(b":")
    parts = head.split(b",")
    parts[-1] = str((int(parts[-1]) + 1) % 65536).encode()
    return b",".join(parts) + b":" + rest
