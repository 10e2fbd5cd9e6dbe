"""Live mode: every sensor of a configuration streaming in real time over loopback.

``run_live(scenario, cfg, stop)`` sends what the sensors would send, when they would send it:
UDP datagrams to each ``udp://`` sensor's address (IMU frames, NMEA sentences, WXT
messages, actuator JSON) and, for each ``tcp://`` total station, a GeoCOM instrument server
listening on that address that answers the driver's requests as an instrument would
(``simulator.instrument``). Data carry wall-clock times (NMEA UTC, actuator ``t``); the sky is
the scenario's (the paper's source as on 2020-02-25), shifted to now.

It runs until ``stop`` is set: the scenario's tracking is extended to ``track_s`` and then
the run loops: the telescope changes source back to the scenario's start of track (a
180 s slew that leaves the current track smoothly) and tracks again; the noise processes
are continuous across the seam.

Silencing a sensor (for tests and demos), two ways:

- in-process: ``control = LiveControl(); control.silence("gnss3")`` ... ``control.resume(...)``;
- from outside (``python -m simulator.live ... --control-file PATH``): the file lists the
  names of silenced sensors, one a line; it is re-read every 0.2 s (missing file: none).

A silenced UDP sensor sends nothing; a silenced total station keeps its connection open but
answers no request (the driver times out), as an instrument that lost power would.
``speed`` > 1 paces the stream faster than real time (times inside the data then run fast
too, so only consumers dating by those times make sense of it).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import copy
import logging
import math
import socket
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

from adapters.geocom import parse_request
from api_schema.config import FeedNavConfig, TotalStationSensor
from simulator import streams
from simulator.emit import sensor_chunks
from simulator.feed_support import FeedSupportTruth
from simulator.scenario import Scenario

log = logging.getLogger("feednav.simulator.live")

WINDOW_S = 2.0
LEAD_S = 4.0


class LiveControl:
    """Which sensors are silenced; optionally mirrored from a file (one name a line)."""

    def __init__(self, control_file: str | Path | None = None) -> None:
        self.control_file = Path(control_file) if control_file else None
        self._set: set[str] = set()
        self._file_set: set[str] = set()
        self._read_at = -math.inf

    def silence(self, *names: str) -> None:
        self._set.update(names)

    def resume(self, *names: str) -> None:
        self._set.difference_update(names)

    def silenced(self) -> set[str]:
        if self.control_file is not None and time.monotonic() - self._read_at > 0.2:
            self._read_at = time.monotonic()
            try:
                text = self.control_file.read_text()
            except OSError:
                text = ""
            self._file_set = {ln.strip() for ln in text.splitlines() if ln.strip()}
        return self._set | self._file_set

    def is_silent(self, name: str) -> bool:
        return name in self.silenced()


def _iso(t: float) -> str:
    return datetime.fromtimestamp(t, UTC).isoformat().replace("+00:00", "")


class Segments:
    """Truth for consecutive live segments: the first is the scenario started now, the
    next ones change source back to the scenario's track start and track again."""

    def __init__(
        self, scn: Scenario, cfg: FeedNavConfig, seed: int, t0: float, track_s: float
    ) -> None:
        self.base, self.cfg, self.seed, self.track_s = scn, cfg, seed, track_s
        self.t_ref = t0
        ch = float(scn.data["phases"]["changing_s"])
        d = copy.deepcopy(scn.data)
        start = t0 + float(d["phases"]["align_s"])
        d["source"]["start_utc"] = _iso(start)
        d["source"]["duration_s"] = ch + track_s
        d["source"]["sky_offset_s"] = scn.t_start - start
        self.segs: list[FeedSupportTruth] = [self._build(d)]
        self.changing_s = ch

    def _build(self, d: dict[str, Any]) -> FeedSupportTruth:
        return FeedSupportTruth(Scenario(self.base.name, d), self.cfg, self.seed, t_ref=self.t_ref)

    def next_segment(self) -> FeedSupportTruth:
        prev = self.segs[-1]
        start = prev.t_end
        d = copy.deepcopy(self.base.data)
        d["phases"]["align_s"] = 0.0
        d["source"]["start_utc"] = _iso(start)
        d["source"]["duration_s"] = self.changing_s + self.track_s
        d["source"]["sky_offset_s"] = self.base.t_start - start
        d["slew"]["from_sky_offset_s"] = prev.sky_offset_s
        seg = self._build(d)
        self.segs.append(seg)
        del self.segs[:-2]
        return seg

    def at(self, t: float) -> FeedSupportTruth:
        for seg in reversed(self.segs):
            if seg.t_begin <= t:
                return seg
        return self.segs[0]


def _udp_target(transport: str) -> tuple[str, int] | None:
    u = urlparse(transport)
    if u.scheme != "udp" or u.hostname is None or u.port is None:
        return None
    return u.hostname, u.port


class _Clock:
    """Simulation time <-> wall time (monotonic pacing, wall-clock labels)."""

    def __init__(self, t_sim0: float, speed: float) -> None:
        self.t_sim0, self.speed = t_sim0, speed
        self.mono0 = time.monotonic()

    def now(self) -> float:
        return self.t_sim0 + (time.monotonic() - self.mono0) * self.speed

    def wall_delay(self, t_sim: float) -> float:
        return max(0.0, (t_sim - self.now()) / self.speed)


async def _instrument_server(
    s: TotalStationSensor,
    segs: Segments,
    p: dict[str, Any],
    seed: int,
    clock: _Clock,
    control: LiveControl,
    stop: asyncio.Event,
    handlers: set[asyncio.Task[Any]],
) -> asyncio.Server:
    u = urlparse(s.transport)
    # the instrument follows whichever segment is current
    inst = streams.make_instrument(segs.at(clock.now()), s, p, seed, clock.now(), truth_at=segs.at)

    async def serve(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        if task is not None:
            handlers.add(task)
        try:
            while not stop.is_set():
                line = await reader.readline()
                if not line:
                    break
                t = clock.now()
                req = parse_request(line.strip(b"\r\n") + b"\r\n")
                if req is None or control.is_silent(s.name):
                    continue
                t_rep, rep, _ = inst.handle(req, t)
                await asyncio.sleep(clock.wall_delay(t_rep))
                if control.is_silent(s.name):
                    continue
                writer.write(rep)
                await writer.drain()
        except (ConnectionError, OSError, asyncio.CancelledError):
            pass
        finally:
            if task is not None:
                handlers.discard(task)
            writer.close()
            with contextlib.suppress(Exception):
                await writer.wait_closed()

    return await asyncio.start_server(serve, u.hostname or "127.0.0.1", u.port)


async def run_live(
    scenario: str,
    cfg: FeedNavConfig,
    stop: asyncio.Event,
    seed: int = 0,
    speed: float = 1.0,
    control: LiveControl | None = None,
    track_s: float = 3600.0,
    on_send: Callable[[str, float, bytes], None] | None = None,
) -> None:
    """Stream every enabled sensor of ``cfg`` in real time until ``stop`` is set."""
    scn = Scenario.load(scenario)
    control = control or LiveControl()
    t0 = time.time()
    clock = _Clock(t0, speed)
    segs = await asyncio.to_thread(Segments, scn, cfg, seed, t0, track_s)
    handlers: set[asyncio.Task[Any]] = set()
    servers = []
    for s in cfg.sensors:
        if s.enabled and isinstance(s, TotalStationSensor) and s.transport.startswith("tcp://"):
            servers.append(
                await _instrument_server(
                    s, segs, scn.data["ts"], seed, clock, control, stop, handlers
                )
            )
    udp: dict[str, tuple[str, int]] = {}
    for s in cfg.sensors:
        tgt = _udp_target(s.transport) if s.enabled else None
        if tgt is not None:
            udp[s.name] = tgt
        elif s.enabled and not isinstance(s, TotalStationSensor):
            log.warning("simulator.live: %s: transport %s not streamed", s.name, s.transport)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setblocking(False)

    carry: dict[str, Any] = {}  # the sensors' errors go on from window to window

    def window(ta: float, tb: float) -> list[tuple[float, str, bytes]]:
        seg = segs.at(ta)
        if tb > seg.t_end:
            tb = seg.t_end
        chunks = sensor_chunks(seg, cfg, seed, ta, tb, True, with_ts=False, carry=carry)
        items = [
            (t, c.stream, d)
            for c in chunks
            if c.stream in udp
            for t, d in zip(c.t, c.data, strict=True)
        ]
        items.sort(key=lambda x: x[0])
        if tb >= seg.t_end - 1e-9:
            segs.next_segment()
        return items

    try:
        ta = clock.now()  # the sample grids are global: start with what is due now
        pending: asyncio.Task[list[tuple[float, str, bytes]]] | None = None
        items: list[tuple[float, str, bytes]] = []
        k = 0
        while not stop.is_set():
            if pending is None and (not items or items[-1][0] - clock.now() < LEAD_S):
                seg = segs.at(ta)
                tb = min(ta + WINDOW_S, seg.t_end)
                pending = asyncio.create_task(asyncio.to_thread(window, ta, tb))
                ta = tb
            if pending is not None and pending.done():
                # in receive order across windows too (a datagram reordered or late at the end
                # of one window may be due after the next window's first): a stable merge
                items = sorted(items[k:] + pending.result(), key=lambda x: x[0])
                k = 0
                pending = None
            now = clock.now()
            silenced = control.silenced()
            while k < len(items) and items[k][0] <= now:
                _, name, data = items[k]
                k += 1
                if name in silenced:
                    continue
                with contextlib.suppress(BlockingIOError, OSError):
                    sock.sendto(data, udp[name])
                if on_send is not None:
                    on_send(name, now, data)
            nxt = items[k][0] if k < len(items) else now + 0.01
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), min(0.01, clock.wall_delay(nxt)) or 0.0005)
    finally:
        sock.close()
        for srv in servers:
            srv.close()
        for h in list(handlers):
            h.cancel()
        for h in list(handlers):
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await h
        for srv in servers:
            with contextlib.suppress(Exception):
                await srv.wait_closed()
        if pending is not None:
            with contextlib.suppress(Exception):
                await pending


def _load_cfg(path: str | None) -> FeedNavConfig:
    if path is None:
        from simulator.emit import scenario_config

        return scenario_config(Scenario.load("paper"))
    import tomllib

    p = Path(path)
    data = p.read_text()
    if p.suffix == ".json":
        import json

        return FeedNavConfig.model_validate(json.loads(data))
    return FeedNavConfig.model_validate(tomllib.loads(data))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m simulator.live", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--scenario", default="paper")
    ap.add_argument(
        "--config",
        help="FeedNav configuration (TOML or JSON); default: the "
        "reference layout on 127.0.0.1:9101..",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--track-s", type=float, default=3600.0)
    ap.add_argument("--control-file", help="file listing silenced sensors, one a line")
    ap.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds")
    args = ap.parse_args(argv)
    cfg = _load_cfg(args.config)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")

    async def go() -> None:
        import signal

        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError):
                loop.add_signal_handler(sig, stop.set)
        if args.duration > 0:
            loop.call_later(args.duration, stop.set)
        await run_live(
            args.scenario,
            cfg,
            stop,
            args.seed,
            args.speed,
            LiveControl(args.control_file),
            args.track_s,
        )

    asyncio.run(go())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
