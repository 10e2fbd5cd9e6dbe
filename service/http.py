"""The REST server of a process (the service or a gateway): uvicorn on a socket bound here.

The socket is bound before uvicorn starts, so a taken port is a clear error, not uvicorn's
exit; uvicorn's own signal handling is off (the process owns SIGINT and SIGTERM).
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
from collections.abc import Generator

import uvicorn

from api_schema.config import RestConfig
from service.api import ServiceView, make_app, wrap


class _Server(uvicorn.Server):
    """uvicorn without its own signal handling: the service owns SIGINT and SIGTERM."""

    @contextlib.contextmanager
    def capture_signals(self) -> Generator[None, None, None]:
        yield


class HttpServer:
    """``make_app(view)`` served on ``rest.host:rest.port`` (port 0: any free one)."""

    def __init__(self, view: ServiceView, rest: RestConfig) -> None:
        self.view = view
        self.rest = rest
        self.server: _Server | None = None
        self._task: asyncio.Task[None] | None = None
        self._sock: socket.socket | None = None
        self.port: int | None = None

    def _bind(self) -> socket.socket:
        rest = self.rest
        infos = socket.getaddrinfo(rest.host, rest.port, type=socket.SOCK_STREAM)
        family, _, _, _, addr = infos[0]
        sock = socket.socket(family, socket.SOCK_STREAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind(addr)
            sock.listen(128)
        except OSError as err:
            sock.close()
            raise RuntimeError(f"REST cannot listen on {rest.host}:{rest.port}: {err}") from None
        sock.setblocking(False)
        return sock

    async def start(self) -> None:
        app = make_app(self.view)
        sock = self._bind()
        self.port = int(sock.getsockname()[1])
        conf = uvicorn.Config(
            wrap(app, self.rest.max_body_bytes),
            log_level="warning",
            lifespan="off",
            access_log=False,
            timeout_graceful_shutdown=2,
        )
        self.server = _Server(conf)
        task = asyncio.create_task(self.server.serve(sockets=[sock]), name="uvicorn")
        self._task = task
        self._sock = sock
        while not self.server.started:
            if task.done():
                raise RuntimeError(f"HTTP server did not start: {task.exception()!r}")
            await asyncio.sleep(0.01)

    async def stop(self) -> None:
        if self.server is not None and self._task is not None:
            self.server.should_exit = True
            with contextlib.suppress(asyncio.CancelledError, Exception, SystemExit):
                await asyncio.wait_for(self._task, 3.0)
        if self._sock is not None:
            self._sock.close()
