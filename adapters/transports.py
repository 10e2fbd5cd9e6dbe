"""Byte links to sensors: serial (pyserial-asyncio-fast), UDP listen, TCP connect.

``await open_link(url)`` returns a :class:`Link`; ``read()`` gives the next chunk (a UDP
datagram is one chunk), ``b""`` at the end of the stream. URLs:

- ``serial:///dev/ttyUSB0?baud=115200`` (8N1, raw; a pseudo-terminal works the same);
- ``udp://HOST:PORT`` listens on HOST:PORT (datagrams from anyone);
- ``tcp://HOST:PORT`` connects to HOST:PORT.

Stream links (serial, TCP) also expose ``reader`` and ``writer`` (asyncio streams) for
drivers that hold a dialogue (GeoCOM).
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qs, urlsplit

READ_SIZE = 65536


@dataclass(frozen=True, slots=True)
class LinkUrl:
    """A parsed transport URL."""

    scheme: str
    host: str = ""
    port: int = 0
    path: str = ""
    baud: int = 115200


def parse_url(url: str) -> LinkUrl:
    """Parse ``serial://``, ``udp://`` and ``tcp://`` URLs; raise ValueError otherwise."""
    u = urlsplit(url)
    if u.scheme == "serial":
        q = parse_qs(u.query)
        path = (u.netloc + u.path) if u.netloc else u.path
        if not path:
            raise ValueError(f"{url}: no device path")
        baud = int(q.get("baud", ["115200"])[0])
        return LinkUrl("serial", path=path, baud=baud)
    if u.scheme in ("udp", "tcp"):
        if u.hostname is None or u.port is None:
            raise ValueError(f"{url}: need HOST:PORT")
        return LinkUrl(u.scheme, host=u.hostname, port=u.port)
    raise ValueError(f"{url}: unsupported transport (serial://, udp://, tcp://)")


class Link:
    """A connected byte link."""

    kind = "link"
    reader: asyncio.StreamReader | None = None
    writer: asyncio.StreamWriter | None = None

    async def read(self) -> bytes:
        """Return the next chunk; ``b""`` when the link has ended."""
        raise NotImplementedError

    def write(self, data: bytes) -> None:
        """Send ``data`` (stream links only)."""
        raise OSError(f"{self.kind} link is receive-only")

    async def drain(self) -> None:
        """Wait until written data has been handed to the OS."""

    def close(self) -> None:
        """Start closing the link."""

    async def wait_closed(self) -> None:
        """Wait until the link is closed."""


class StreamLink(Link):
    """Serial or TCP: an asyncio stream pair."""

    def __init__(self, kind: str, reader: asyncio.StreamReader, writer: asyncio.StreamWriter):
        self.kind = kind
        self.reader = reader
        self.writer = writer

    async def read(self) -> bytes:
        assert self.reader is not None
        try:
            return await self.reader.read(READ_SIZE)
        except (OSError, asyncio.IncompleteReadError):
            return b""

    def write(self, data: bytes) -> None:
        assert self.writer is not None
        self.writer.write(data)

    async def drain(self) -> None:
        assert self.writer is not None
        await self.writer.drain()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()

    async def wait_closed(self) -> None:
        if self.writer is not None:
            with contextlib.suppress(OSError, asyncio.TimeoutError, asyncio.CancelledError):
                await asyncio.wait_for(self.writer.wait_closed(), 2.0)


class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, link: UdpLink) -> None:
        self.link = link

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.link._push(data)

    def error_received(self, _exc: Exception) -> None:
        self.link.errors += 1

    def connection_lost(self, _exc: Exception | None) -> None:
        self.link._push(b"")


class UdpLink(Link):
    """A UDP socket bound to HOST:PORT; each datagram is one chunk.

    Datagrams wait in a bounded queue for :meth:`read`; when the reader falls behind, the
    oldest are dropped and counted in ``overflow``. With ``on_datagram`` set, each datagram
    is handed to it directly from the protocol callback instead (no task switch per
    datagram), and :meth:`read` only reports the end.
    """

    kind = "udp"

    def __init__(self, max_queue: int = 10000) -> None:
        self.on_datagram: Callable[[bytes], None] | None = None
        self._q: deque[bytes] = deque()
        self._max = max_queue
        self._event = asyncio.Event()
        self._transport: asyncio.DatagramTransport | None = None
        self._closed = False
        self.overflow = 0
        self.errors = 0

    def _push(self, data: bytes) -> None:
        if data and self.on_datagram is not None:
            self.on_datagram(data)
            return
        if not data:
            self._closed = True
        elif len(self._q) >= self._max:
            self._q.popleft()
            self.overflow += 1
            self._q.append(data)
        else:
            self._q.append(data)
        self._event.set()

    async def read(self) -> bytes:
        while not self._q:
            if self._closed:
                return b""
            self._event.clear()
            await self._event.wait()
        return self._q.popleft()

    def close(self) -> None:
        self._closed = True
        if self._transport is not None:
            self._transport.close()
        self._event.set()

    @property
    def local_address(self) -> tuple[str, int]:
        """Return the bound (host, port)."""
        assert self._transport is not None
        addr = self._transport.get_extra_info("sockname")
        return str(addr[0]), int(addr[1])


UDP_RCVBUF_BYTES = 4 * 1024 * 1024


async def open_udp(
    host: str, port: int, max_queue: int = 10000, rcvbuf: int = UDP_RCVBUF_BYTES
) -> UdpLink:
    """Listen for datagrams on host:port."""
    loop = asyncio.get_running_loop()
    link = UdpLink(max_queue)
    transport, _ = await loop.create_datagram_endpoint(
        lambda: _UdpProtocol(link), local_addr=(host, port)
    )
    # the kernel's default buffer (about 200 small datagrams) overflows unseen, and uncounted,
    # when a 1000 Hz IMU meets a 100 ms stall of the loop; ask for seconds of headroom (the
    # kernel caps it at net.core.rmem_max)
    sock = transport.get_extra_info("socket")
    if sock is not None:
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    link._transport = transport
    return link


async def open_tcp(host: str, port: int) -> StreamLink:
    """Connect to host:port."""
    reader, writer = await asyncio.open_connection(host, port, limit=READ_SIZE)
    return StreamLink("tcp", reader, writer)


async def open_serial(path: str, baud: int = 115200) -> StreamLink:
    """Open a serial device (or pseudo-terminal) at ``baud``, 8N1, raw."""
    import serial_asyncio_fast

    reader, writer = await serial_asyncio_fast.open_serial_connection(
        url=path, baudrate=baud, limit=READ_SIZE
    )
    return StreamLink("serial", reader, writer)


async def open_link(url: str) -> Link:
    """Open the link named by ``url``."""
    u = parse_url(url)
    if u.scheme == "udp":
        return await open_udp(u.host, u.port)
    if u.scheme == "tcp":
        return await open_tcp(u.host, u.port)
    return await open_serial(u.path, u.baud)
