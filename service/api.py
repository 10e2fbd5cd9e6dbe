"""The REST API (DESIGN §6): health, readiness, last poses, configuration, metrics.

Write endpoints need the API key (``Authorization: Bearer <key>`` or ``X-API-Key``): no key
sent -> 401, a wrong key -> 403, and no key configured on the service -> every write 403.
Request bodies over ``rest.max_body_bytes`` get 413 before they are read whole.
"""

from __future__ import annotations

import hmac
import json
import logging
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any, Literal, Protocol

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse, Response

from api_schema.config import FeedNavConfig
from api_schema.health import Health
from api_schema.pose import Pose
from service.messages import is_valid_mode, pose_dict
from service.settings import ConfigError, redacted, restore_secrets, validate_config
from service.stream import make_router  # the operator view

log = logging.getLogger("feednav.api")

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]


class ServiceView(Protocol):
    """What the API needs from the running service."""

    @property
    def config(self) -> FeedNavConfig: ...
    @property
    def api_key(self) -> str | None: ...
    @property
    def ready(self) -> bool: ...
    def health(self) -> Health: ...
    def pose(self, body: str) -> Pose | None: ...
    def metrics(self) -> tuple[bytes, str]: ...
    def snapshot(self) -> dict[str, Any]: ...
    async def apply_config(self, new: FeedNavConfig) -> dict[str, Any]: ...


class BodyLimit:
    """ASGI middleware: refuse request bodies larger than ``limit`` bytes with 413."""

    def __init__(self, app: ASGIApp, limit: int) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for k, v in scope.get("headers", []):
            if k == b"content-length":
                try:
                    n = int(v)
                except ValueError:
                    n = self.limit + 1
                if n > self.limit:
                    await self._too_large(send)
                    return
        seen = 0
        refused = False
        more = True

        async def limited_receive() -> Message:
            nonlocal seen, refused, more
            if refused:
                return {"type": "http.disconnect"}
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                more = bool(msg.get("more_body", False))
                if seen > self.limit:
                    refused = True  # the app sees a client that went away
                    return {"type": "http.disconnect"}
            elif msg["type"] == "http.disconnect":
                more = False
            return msg

        async def guarded_send(msg: Message) -> None:
            if not refused:
                await send(msg)

        try:
            await self.app(scope, limited_receive, guarded_send)
        except Exception:
            if not refused:
                raise
        if refused:
            # read (and drop) a bounded rest so the client gets to see the answer
            cap = seen + 16 * self.limit
            while more and seen < cap:
                msg = await receive()
                if msg["type"] != "http.request":
                    break
                seen += len(msg.get("body", b""))
                more = bool(msg.get("more_body", False))
            await self._too_large(send)

    async def _too_large(self, send: Send) -> None:
        body = json.dumps({"detail": f"request body larger than {self.limit} bytes"}).encode()
        await send(
            {
                "type": "http.response.start",
                "status": 413,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(body)).encode()),
                    (b"connection", b"close"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})


def _presented_key(request: Request) -> str | None:
    auth = request.headers.get("authorization")
    if auth and auth.lower().startswith("bearer "):
        return auth[7:].strip()
    key = request.headers.get("x-api-key")
    return key.strip() if key else None


def check_key(request: Request, expected: str | None) -> JSONResponse | None:
    """None if the request may write, else the refusal."""
    if expected is None:
        return JSONResponse(
            {"detail": "writes are disabled: no API key is configured on the service"},
            status_code=403,
        )
    got = _presented_key(request)
    if not got:
        return JSONResponse(
            {"detail": "API key required (Authorization: Bearer <key> or X-API-Key)"},
            status_code=401,
            headers={"WWW-Authenticate": "Bearer"},
        )
    if not hmac.compare_digest(got.encode(), expected.encode()):
        return JSONResponse({"detail": "wrong API key"}, status_code=403)
    return None


def make_app(svc: ServiceView) -> FastAPI:
    app = FastAPI(
        title="FeedNav",
        version="0.1.0",
        description="Position and attitude of FAST's feed cabin and Stewart manipulator.",
    )

    @app.get("/livez")
    async def livez() -> dict[str, bool]:
        return {"alive": True}

    @app.get("/readyz")
    async def readyz() -> JSONResponse:
        ready = svc.ready
        return JSONResponse({"ready": ready}, status_code=200 if ready else 503)

    @app.get("/health", response_model=Health)
    async def health() -> Health:
        return svc.health()

    @app.get(
        "/pose/{body}",
        response_model=Pose,
        responses={503: {"description": "no valid pose yet (the body holds the last one)"}},
    )
    async def pose(body: Literal["cabin", "stewart"]) -> Any:
        p = svc.pose(body)
        if p is None:
            return JSONResponse({"detail": f"no {body} pose yet", "pose": None}, status_code=503)
        d = pose_dict(p)
        if not is_valid_mode(p.mode):
            return JSONResponse(
                {"detail": f"{body} pose not valid (mode {p.mode})", "pose": d}, status_code=503
            )
        return JSONResponse(d)

    @app.get("/config")
    async def get_config() -> dict[str, Any]:
        return redacted(svc.config)

    @app.put(
        "/config",
        responses={
            401: {"description": "no API key sent"},
            403: {"description": "wrong key, or writes disabled"},
            413: {"description": "body too large"},
            422: {"description": "invalid configuration; nothing changed"},
        },
    )
    async def put_config(request: Request) -> JSONResponse:
        refused = check_key(request, svc.api_key)
        if refused is not None:
            return refused
        raw = await request.body()
        try:
            data = json.loads(raw)
        except ValueError as err:
            return JSONResponse({"detail": [f"(body): not JSON: {err}"]}, status_code=422)
        if not isinstance(data, dict):
            return JSONResponse({"detail": ["(body): must be a JSON object"]}, status_code=422)
        data = restore_secrets(data, svc.config)
        try:
            new = validate_config(data, "PUT /config")
        except ConfigError as err:
            return JSONResponse({"detail": err.problems}, status_code=422)
        try:
            result = await svc.apply_config(new)
        except OSError as err:
            log.error("config not persisted: %s", err)
            return JSONResponse(
                {"detail": f"not persisted, nothing changed: {err}"}, status_code=500
            )
        return JSONResponse(result)

    @app.get("/metrics")
    async def metrics() -> Response:
        body, ctype = svc.metrics()
        return Response(body, media_type=ctype)

    app.include_router(make_router(svc.snapshot, svc.config.rest.stream_rate_hz))

    return app


def wrap(app: FastAPI, max_body_bytes: int) -> ASGIApp:
    """The app as served: with the request body limit in front."""
    return BodyLimit(app, max_body_bytes)
