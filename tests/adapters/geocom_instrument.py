"""A tiny GeoCOM instrument for tests: answers the driver's calls over TCP or a pty."""

from __future__ import annotations

import asyncio
import contextlib
import os
from dataclasses import dataclass, field

from adapters.framing import LineFramer
from adapters.geocom import GeoComRequest, encode_reply, parse_request


@dataclass
class TinyInstrument:
    """Scriptable replies: ``mea_rcs`` per TMC_GetSimpleMea call (then 0), TrIds to ignore,
    extra lines to send before a given TrId's reply, a reply delay."""

    mea_values: tuple[float, float, float] = (1.25, 1.5, 150.0)
    mea_rcs: list[int] = field(default_factory=list)
    silent_trids: set[int] = field(default_factory=set)
    extra_before: dict[int, list[bytes]] = field(default_factory=dict)
    late_after: dict[int, float] = field(default_factory=dict)
    lock_status: int = 1
    delay_s: float = 0.001
    crc: bool = False
    requests: list[GeoComRequest] = field(default_factory=list)
    bad_requests: int = 0
    _server: asyncio.Server | None = None
    _writers: list[asyncio.StreamWriter] = field(default_factory=list)
    _tasks: set[asyncio.Task[None]] = field(default_factory=set)

    def replies(self, req: GeoComRequest) -> list[bytes]:
        self.requests.append(req)
        trid = req.trid or 0
        if trid in self.silent_trids:
            return []
        out = list(self.extra_before.get(trid, []))
        if req.rpc == 2108:
            rc = self.mea_rcs.pop(0) if self.mea_rcs else 0
            vals = self.mea_values if rc in (0, 1283, 1284) else self.mea_values[:2]
            n = sum(1 for r in self.requests if r.rpc == 2108)
            vals = (vals[0] + 1e-6 * n, *vals[1:])
            out.append(encode_reply(rc, vals, trid, crc=self.crc))
        elif req.rpc == 6021:
            out.append(encode_reply(0, [self.lock_status], trid, crc=self.crc))
        else:
            out.append(encode_reply(0, [], trid, crc=self.crc))
        return out

    async def _answer(self, line: bytes, write: asyncio.StreamWriter | int) -> None:
        req = parse_request(line)
        if req is None:
            self.bad_requests += 1
            return
        if self.delay_s:
            await asyncio.sleep(self.delay_s)
        late = self.late_after.get(req.trid or 0)
        rep = self.replies(req)
        if late is not None:
            asyncio.get_running_loop().call_later(late, self._send, write, b"".join(rep))
            return
        self._send(write, b"".join(rep))

    @staticmethod
    def _send(write: asyncio.StreamWriter | int, data: bytes) -> None:
        with contextlib.suppress(OSError, RuntimeError):
            if isinstance(write, int):
                os.write(write, data)
            else:
                write.write(data)

    # TCP --------------------------------------------------------------------------------

    async def serve_tcp(self) -> int:
        self._server = await asyncio.start_server(self._client, "127.0.0.1", 0)
        return int(self._server.sockets[0].getsockname()[1])

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self._writers.append(writer)
        framer = LineFramer(start=b"%")
        try:
            while data := await reader.read(4096):
                for line in framer.feed(data):
                    await self._answer(line, writer)
        except (OSError, asyncio.IncompleteReadError):
            pass
        finally:
            writer.close()

    async def close(self) -> None:
        if self._server is not None:
            self._server.close()
            for w in self._writers:
                w.close()
            await self._server.wait_closed()

    # pty --------------------------------------------------------------------------------

    def serve_fd(self, master: int) -> None:
        loop = asyncio.get_running_loop()
        framer = LineFramer(start=b"%")

        def readable() -> None:
            try:
                data = os.read(master, 4096)
            except OSError:
                data = b""
            if not data:
                loop.remove_reader(master)
                return
            for line in framer.feed(data):
                task = loop.create_task(self._answer(line, master))
                self._tasks.add(task)
                task.add_done_callback(self._tasks.discard)

        loop.add_reader(master, readable)
