"""SensorSupervisor on real links: pty hang-up and reopen, TCP reconnect, UDP, GeoCOM, fds."""

from __future__ import annotations

import asyncio
import contextlib
import gc
import os
import random
import socket
import tty
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from adapters.geocom_driver import GeoComDriver
from adapters.kvh import KvhDecoder, encode_frame
from adapters.nmea import NmeaDecoder, encode_gga
from adapters.supervisor import SensorSupervisor
from fusion.types import GnssFix, ImuSample

from .geocom_instrument import TinyInstrument

T = 1582645930.0


def _fds() -> int:
    gc.collect()
    return len(os.listdir("/proc/self/fd"))


async def _until(cond: Callable[[], bool], timeout: float = 10.0) -> None:
    async with asyncio.timeout(timeout):
        while not cond():
            await asyncio.sleep(0.01)


def _free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


class Pty:
    """A pseudo-terminal whose slave is reachable through a stable symlink (like udev's)."""

    def __init__(self, link: Path) -> None:
        self.link = link
        self.master, slave = os.openpty()
        tty.setraw(slave)
        name = os.ttyname(slave)
        os.close(slave)
        tmp = link.with_suffix(".new")
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(name)
        tmp.replace(link)

    def close(self) -> None:
        os.close(self.master)


async def test_serial_survives_other_end_closing_and_reopening(tmp_path: Path) -> None:
    fds0 = _fds()
    dev = tmp_path / "gnss1"
    pty = Pty(dev)
    fixes: list[GnssFix] = []
    chunks: list[tuple[float, str, bytes]] = []
    sup = SensorSupervisor(
        "gnss1",
        f"serial://{dev}?baud=115200",
        NmeaDecoder("gnss1"),
        fixes.extend,
        lambda t, d, b: chunks.append((t, d, b)),
        20.0,
        backoff_initial_s=0.05,
        backoff_max_s=0.2,
    )
    await sup.start()
    await asyncio.wait_for(sup.connected_event.wait(), 5)
    k = 0

    def send(n: int) -> None:
        nonlocal k
        for _ in range(n):
            os.write(pty.master, encode_gga(T + 0.05 * k, 25.6, 106.8, 1000.0, -30.0, 4))
            k += 1

    send(5)
    await _until(lambda: len(fixes) >= 4)
    assert sup.snapshot().state == "connected"
    pty.close()  # the device goes away: the slave hangs up
    await _until(lambda: sup.snapshot().state != "connected")
    await _until(lambda: sup.snapshot().connect_failures >= 2)  # it keeps trying (pty gone)
    pty = Pty(dev)  # the device comes back under the same name
    await _until(lambda: sup.snapshot().state == "connected")
    n0 = len(fixes)
    send(5)
    await _until(lambda: len(fixes) >= n0 + 4)
    snap = sup.snapshot()
    assert snap.reconnects == 1 and snap.connections == 2
    assert snap.bytes_rx == sum(len(b) for _, d, b in chunks if d == "rx") > 0
    assert snap.samples == len(fixes) and snap.last_sample_age_s is not None
    await sup.close()
    pty.close()
    assert sup.snapshot().state == "stopped"
    assert _fds() == fds0


async def test_tcp_reconnects_after_refusal_and_server_close() -> None:
    fds0 = _fds()
    port = _free_port()
    samples: list[ImuSample] = []
    sup = SensorSupervisor(
        "imu1",
        f"tcp://127.0.0.1:{port}",
        KvhDecoder(200.0, "imu1"),
        samples.extend,
        None,
        200.0,
        backoff_initial_s=0.02,
        backoff_max_s=0.1,
    )
    await sup.start()
    await _until(lambda: sup.snapshot().connect_failures >= 2)  # nobody listens yet
    conns = 0
    open_handlers = 0

    async def device(r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
        nonlocal conns, open_handlers
        conns += 1
        open_handlers += 1
        try:
            w.write(b"".join(encode_frame((0, 0, 0), (0, 0, 0.049), i) for i in range(20)))
            await w.drain()
            await asyncio.sleep(0.05)
        finally:
            w.close()  # the device drops the connection after 20 frames
            with contextlib.suppress(OSError):
                await w.wait_closed()
            open_handlers -= 1

    server = await asyncio.start_server(device, "127.0.0.1", port)
    await _until(lambda: conns >= 3 and len(samples) >= 60)
    snap = sup.snapshot()
    assert snap.reconnects >= 2 and snap.frames >= 60 and snap.bad_frames == {}
    assert snap.last_error is not None
    await sup.close()
    server.close()
    await server.wait_closed()
    await _until(lambda: open_handlers == 0)
    assert _fds() == fds0


async def test_backoff_is_capped_exponential_with_jitter() -> None:
    port = _free_port()
    sup = SensorSupervisor(
        "x",
        f"tcp://127.0.0.1:{port}",
        KvhDecoder(100.0, "x"),
        None,
        None,
        None,
        backoff_initial_s=0.01,
        backoff_max_s=0.04,
        jitter=0.25,
        rng=random.Random(1),
    )
    seen: list[float] = []
    await sup.start()

    async def watch() -> None:
        while len(seen) < 5:
            b = sup.snapshot().backoff_s
            if b and (not seen or b != seen[-1]):
                seen.append(b)
            await asyncio.sleep(0.001)

    await asyncio.wait_for(watch(), 10)
    await sup.close()
    bases = [0.01, 0.02, 0.04, 0.04, 0.04]
    for b, base in zip(seen, bases, strict=True):
        assert base * 0.75 <= b <= base * 1.25
    assert len(set(seen)) == 5  # jittered


async def test_udp_rate_bad_frames_and_callback_errors() -> None:
    got: list[ImuSample] = []

    def on_samples(s: list[Any]) -> None:
        got.extend(s)
        if len(got) == 10:
            raise RuntimeError("a consumer bug must not stop the sensor")

    sup = SensorSupervisor(
        "imu2", "udp://127.0.0.1:0", KvhDecoder(200.0, "imu2"), on_samples, None, 200.0
    )
    await sup.start()
    await asyncio.wait_for(sup.connected_event.wait(), 5)
    addr = tuple(sup.snapshot().detail["local_address"])
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        t0 = asyncio.get_running_loop().time()
        for i in range(240):
            frame = encode_frame((0, 0, 0), (0, 0, 0.049), i)
            if i == 100:
                frame = frame[:-1] + bytes([frame[-1] ^ 1])
            tx.sendto(frame, addr)
            await asyncio.sleep(max(0.0, t0 + (i + 1) / 200.0 - asyncio.get_running_loop().time()))
        await _until(lambda: len(got) >= 239)
    finally:
        tx.close()
    snap = sup.snapshot()
    assert snap.bad_frames == {"crc": 1} and snap.callback_errors == 1
    assert snap.flagged.get("gap") == 1
    assert snap.rate_hz == pytest.approx(200.0, rel=0.25)
    assert snap.state == "connected" and snap.last_sample_age_s is not None
    assert snap.last_sample_age_s < 1.0
    await sup.close()


async def test_total_station_driver_under_supervisor() -> None:
    inst = TinyInstrument(delay_s=0.002)
    port = await inst.serve_tcp()
    obs: list[Any] = []
    chunks: list[tuple[float, str, bytes]] = []
    drv = GeoComDriver("ts1", reply_timeout_s=1.0)
    sup = SensorSupervisor(
        "ts1",
        f"tcp://127.0.0.1:{port}",
        drv,
        obs.extend,
        lambda t, d, b: chunks.append((t, d, b)),
        5.0,
        backoff_initial_s=0.02,
    )
    await sup.start()
    await _until(lambda: len(obs) >= 5)
    await inst.close()  # the instrument drops the link
    inst2 = TinyInstrument(delay_s=0.002)
    inst2._server = await asyncio.start_server(inst2._client, "127.0.0.1", port)
    await _until(lambda: len(inst2.requests) >= 8)
    snap = sup.snapshot()
    assert snap.reconnects == 1
    assert [r.rpc for r in inst2.requests][:5] == [0, 17021, 9013, 2148, 2008]
    assert snap.bytes_tx > 0 and any(d == "tx" for _, d, _ in chunks)
    assert snap.detail["requests"] >= 10
    await sup.close()
    await inst2.close()


async def test_close_is_prompt_and_idempotent() -> None:
    sup = SensorSupervisor("x", "udp://127.0.0.1:0", NmeaDecoder("x"), None, None, None)
    await sup.start()
    await asyncio.wait_for(sup.connected_event.wait(), 5)
    await asyncio.wait_for(sup.close(), 2)
    await sup.close()
    assert sup.snapshot().state == "stopped"


def test_rate_and_copy_of_the_state_without_a_link() -> None:
    """The rate over the window as samples expire, kept as a running count; as_dict() is a
    copy whose dicts are not the supervisor's."""
    now = [1000.0]
    sup = SensorSupervisor(
        "imu",
        "udp://127.0.0.1:0",
        KvhDecoder(200.0, "imu"),
        clock=lambda: now[0],
        rate_window_s=2.0,
    )
    sup._connected_at = now[0]  # (the state a connection leaves)
    for i in range(400):
        now[0] = 1000.0 + i * 0.01
        sup._handle_samples([object(), object()])
    now[0] = 1004.0 + 0.005
    assert sup.snapshot().rate_hz == pytest.approx(2 * 200 / 2.0, rel=0.02)  # the last 2 s
    now[0] = 1007.0
    assert sup.snapshot().rate_hz == 0.0
    snap = sup.snapshot()
    d = snap.as_dict()
    d["bad_frames"]["x"] = 1
    assert "x" not in snap.bad_frames and d["samples"] == 800
