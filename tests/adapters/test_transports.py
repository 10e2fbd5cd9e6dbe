"""Transports on real pseudo-terminals and loopback sockets."""

from __future__ import annotations

import asyncio
import os
import socket
import tty

import pytest

from adapters.transports import open_link, parse_url


def test_parse_url() -> None:
    u = parse_url("serial:///dev/ttyUSB0?baud=460800")
    assert (u.scheme, u.path, u.baud) == ("serial", "/dev/ttyUSB0", 460800)
    assert parse_url("serial:///dev/ttyS1").baud == 115200
    u = parse_url("udp://127.0.0.1:9101")
    assert (u.scheme, u.host, u.port) == ("udp", "127.0.0.1", 9101)
    assert parse_url("tcp://localhost:9201").port == 9201
    for bad in ("zenoh:fast/x", "udp://127.0.0.1", "serial://", "http://x:1"):
        with pytest.raises(ValueError):
            parse_url(bad)


async def test_serial_on_pty_both_directions_and_hangup() -> None:
    master, slave = os.openpty()
    tty.setraw(slave)
    link = await open_link(f"serial://{os.ttyname(slave)}?baud=115200")
    os.close(slave)
    try:
        os.write(master, b"\xfe\x81\xff\x55binary\x00\r\n")
        got = b""
        async with asyncio.timeout(5):
            while len(got) < 12:
                got += await link.read()
        assert got == b"\xfe\x81\xff\x55binary\x00\r\n"  # raw: no CR/LF translation
        link.write(b"%R1Q,0,1:\r\n")
        await link.drain()
        await asyncio.sleep(0.05)
        assert os.read(master, 100) == b"%R1Q,0,1:\r\n"
    finally:
        os.close(master)
    async with asyncio.timeout(5):
        assert await link.read() == b""  # the other end went away
    link.close()
    await link.wait_closed()


async def test_udp_one_datagram_per_chunk() -> None:
    link = await open_link("udp://127.0.0.1:0")
    host, port = link.local_address  # type: ignore[attr-defined]
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for i in range(3):
            tx.sendto(b"d%d" % i, (host, port))
        async with asyncio.timeout(5):
            assert [await link.read() for _ in range(3)] == [b"d0", b"d1", b"d2"]
    finally:
        tx.close()
        link.close()
        await link.wait_closed()
    assert await link.read() == b""


async def test_tcp_connect_read_write() -> None:
    got: list[bytes] = []

    async def client(r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
        w.write(b"hello")
        await w.drain()
        got.append(await r.read(100))
        w.close()

    server = await asyncio.start_server(client, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    link = await open_link(f"tcp://127.0.0.1:{port}")
    async with asyncio.timeout(5):
        assert await link.read() == b"hello"
        link.write(b"ping")
        await link.drain()
        assert await link.read() == b""
    assert got == [b"ping"]
    link.close()
    await link.wait_closed()
    server.close()
    await server.wait_closed()


async def test_refused_connection_raises_oserror() -> None:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(OSError):
        await open_link(f"tcp://127.0.0.1:{port}")
    with pytest.raises(OSError):
        await open_link("serial:///nonexistent/tty")
