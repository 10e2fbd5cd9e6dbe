"""The operator page router on real uvicorn: static files, the SSE stream, its bounds."""

from __future__ import annotations

import itertools
import json
import math
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi import FastAPI

from service.stream import STATIC_DIR, StreamRouter, make_router, redact, to_json
from tests.service.live_http import FakePlant, LiveServer


def serve(
    plant: FakePlant, rate_hz: float = 10.0, max_streams: int = 16
) -> tuple[LiveServer, StreamRouter]:
    router = make_router(plant.snapshot, rate_hz, max_streams=max_streams)
    app = FastAPI()
    app.include_router(router)
    return LiveServer(app).start(), router


@pytest.fixture
def plant() -> FakePlant:
    return FakePlant()


@pytest.fixture
def live(plant: FakePlant) -> Iterator[tuple[LiveServer, StreamRouter]]:
    server, router = serve(plant)
    yield server, router
    server.stop(before=router.close_streams)


def sse_events(lines: Iterator[str]) -> Iterator[dict[str, str]]:
    """Parse Server-Sent Events (the fields we use) from a line iterator."""
    event: dict[str, str] = {}
    for line in lines:
        if line == "":
            if "data" in event:
                yield event
            event = {}
        elif line.startswith(":"):
            continue
        else:
            key, _, value = line.partition(":")
            event[key] = event.get(key, "") + value.removeprefix(" ")


def read_events(url: str, n: int, timeout_s: float = 10.0) -> list[dict[str, str]]:
    out: list[dict[str, str]] = []
    with httpx.Client(timeout=timeout_s) as client, client.stream("GET", url + "/stream") as r:
        assert r.status_code == 200
        assert r.headers["content-type"].startswith("text/event-stream")
        for ev in sse_events(r.iter_lines()):
            out.append(ev)
            if len(out) >= n:
                break
    return out


def test_page_and_static_files_are_served_without_cdn(live: tuple[LiveServer, StreamRouter]):
    server, _ = live
    with httpx.Client(base_url=server.url, timeout=5) as c:
        page = c.get("/")
        assert page.status_code == 200
        assert page.headers["content-type"].startswith("text/html")
        assert '<script src="/static/app.js">' in page.text
        js = c.get("/static/app.js")
        assert js.status_code == 200 and "javascript" in js.headers["content-type"]
        assert "EventSource" in js.text
        css = c.get("/static/style.css")
        assert css.status_code == 200 and css.headers["content-type"].startswith("text/css")
        assert c.get("/static/nothing.js").status_code == 404
        assert c.get("/static/%2e%2e/stream.py").status_code == 404
        assert c.get("/static/..%2fstream.py").status_code == 404
        assert c.get("/static/").status_code == 404
        paths = c.get("/openapi.json").json()["paths"]
        assert "/stream" in paths and "/" not in paths and not any("static" in p for p in paths)
    for path in STATIC_DIR.rglob("*"):
        if path.suffix in (".html", ".js", ".css") and "vendor" not in path.parts:
            text = path.read_text()
            assert "http://" not in text and "https://" not in text, path


def test_stream_sends_config_once_redacted_then_newest_snapshots(
    live: tuple[LiveServer, StreamRouter], plant: FakePlant
):
    server, _ = live
    with httpx.Client(timeout=10) as client, client.stream("GET", server.url + "/stream") as r:
        assert r.headers["cache-control"] == "no-store"
        raw: list[str] = []

        def lines() -> Iterator[str]:
            for line in r.iter_lines():
                raw.append(line)
                yield line

        events = sse_events(lines())
        first = next(events)
        assert first["event"] == "config"
        config = json.loads(first["data"])
        assert config["rest"]["api_key"] == "********"
        assert config["rest"]["api_key_env"] == "FEEDNAV_API_KEY"
        assert len(config["sensors"]) == len(plant.sensors)
        xs: list[float] = []
        ids: list[int] = []
        for ev in events:
            assert "event" not in ev, "config is sent again only when it changes"
            snap = json.loads(ev["data"])
            assert "config" not in snap
            assert snap["health"]["instance"] == "feednav-test"
            ids.append(int(ev["id"]))
            xs.append(snap["poses"]["cabin"]["position"]["x"])
            plant.advance()
            if len(xs) >= 5:
                break
    assert ids == sorted(ids) and len(set(ids)) == len(ids)
    assert len(set(xs)) >= 4, "each event carries the newest pose"
    assert "s3cr3t" not in "\n".join(raw)


def test_stream_resends_config_when_it_changes(
    live: tuple[LiveServer, StreamRouter], plant: FakePlant
):
    server, _ = live
    with httpx.Client(timeout=10) as client, client.stream("GET", server.url + "/stream") as r:
        kinds: list[str] = []
        for ev in sse_events(r.iter_lines()):
            kinds.append(ev.get("event", "message"))
            if kinds.count("message") == 2:
                with plant.lock:
                    plant.config = {**plant.config, "capture": {"enabled": False}}
            if kinds.count("config") == 2:
                break
    assert kinds[0] == "config" and kinds.count("config") == 2


def test_update_rate_is_bounded_by_the_configured_rate(plant: FakePlant):
    server, router = serve(plant, rate_hz=5.0)
    try:
        t0 = time.monotonic()
        events = read_events(server.url, 12)
        elapsed = time.monotonic() - t0
    finally:
        server.stop(before=router.close_streams)
    data = [e for e in events if "id" in e]
    ids = [int(e["id"]) for e in data]
    # Ticks are numbered on the server's 5 Hz grid: consecutive, never faster.
    assert len(data) <= 5.0 * elapsed + 2
    assert ids == sorted(ids) and len(set(ids)) == len(ids)
    assert router.rate_hz == 5.0
    assert make_router(plant.snapshot, 100.0).rate_hz == 10.0


def test_snapshot_is_encoded_once_per_tick_for_many_clients(plant: FakePlant):
    server, router = serve(plant, rate_hz=10.0)
    try:
        with httpx.Client(timeout=10) as client:
            streams = [client.stream("GET", server.url + "/stream") for _ in range(4)]
            responses = [s.__enter__() for s in streams]
            iters = [sse_events(r.iter_lines()) for r in responses]
            for it in iters:
                next(it)  # config
            calls0 = plant.calls
            seen: list[set[int]] = [set() for _ in iters]
            for _ in range(5):
                for it, ids in zip(iters, seen, strict=True):
                    ids.add(int(next(it)["id"]))
            calls = plant.calls - calls0
            for s in streams:
                s.__exit__(None, None, None)
    finally:
        server.stop(before=router.close_streams)
    ticks = set().union(*seen)
    # Four clients over the same ticks: one snapshot per tick, not one per client.
    assert calls <= len(ticks) + 2
    assert all(len(s) == 5 for s in seen)


def test_slow_client_skips_ticks_instead_of_queueing(plant: FakePlant):
    plant.extra["pad"] = "x" * 400_000  # big events fill the socket buffers quickly
    server, router = serve(plant, rate_hz=10.0)
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    try:
        sock.connect(("127.0.0.1", server.port))
        sock.sendall(b"GET /stream HTTP/1.1\r\nHost: x\r\nAccept: text/event-stream\r\n\r\n")
        sock.settimeout(10)
        head = b""
        while b"\r\n\r\n" not in head:
            head += sock.recv(1)
        assert head.startswith(b"HTTP/1.1 200")
        # Stall for 3 s (30 ticks) without reading.
        time.sleep(1.0)
        sent_before = router.events_sent
        time.sleep(2.0)
        sent_during = router.events_sent - sent_before
        assert sent_during <= 4, f"a client that does not read must not be fed: {sent_during}"
        # Now read everything: the ticks received jump, nothing was kept for this client.
        buf = b""
        ids: list[int] = []
        deadline = time.monotonic() + 15
        while len(ids) < 12 and time.monotonic() < deadline:
            chunk = sock.recv(1 << 20)
            assert chunk
            buf += chunk
            *complete, buf = buf.split(b"\n\n")
            for block in complete:
                for line in block.split(b"\n"):
                    if line.startswith(b"id: "):
                        ids.append(int(line[4:]))
    finally:
        sock.close()
        server.stop(before=router.close_streams)
    assert len(ids) >= 12
    gaps = [b - a for a, b in itertools.pairwise(ids)]
    assert all(g >= 1 for g in gaps)
    assert max(gaps) >= 15, f"the stall should show as skipped ticks: {gaps}"


def test_concurrent_streams_are_capped_and_slots_freed(plant: FakePlant):
    server, router = serve(plant, rate_hz=10.0, max_streams=2)
    try:
        with httpx.Client(timeout=10) as client:
            a = client.stream("GET", server.url + "/stream")
            b = client.stream("GET", server.url + "/stream")
            ra, rb = a.__enter__(), b.__enter__()
            assert ra.status_code == 200 and rb.status_code == 200
            third = client.get(server.url + "/stream")
            assert third.status_code == 503
            assert third.headers["retry-after"] == "5"
            assert router.refused == 1
            a.__exit__(None, None, None)
            deadline = time.monotonic() + 10
            while router.active_streams > 1 and time.monotonic() < deadline:
                time.sleep(0.05)
            assert router.active_streams == 1
            with client.stream("GET", server.url + "/stream") as rc:
                assert rc.status_code == 200
                ev = next(sse_events(rc.iter_lines()))
                assert ev["event"] == "config"
            b.__exit__(None, None, None)
        deadline = time.monotonic() + 10
        while router.active_streams > 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert router.active_streams == 0
    finally:
        server.stop(before=router.close_streams)


def test_close_streams_ends_open_streams_so_the_server_can_stop(plant: FakePlant):
    router = make_router(plant.snapshot, 10.0)
    app = FastAPI()
    app.include_router(router)
    server = LiveServer(app, graceful_s=60.0).start()
    got: list[dict[str, str]] = []
    with httpx.Client(timeout=10) as client, client.stream("GET", server.url + "/stream") as r:
        it = sse_events(r.iter_lines())
        got.append(next(it))
        got.append(next(it))
        server.stop(before=router.close_streams)
        got.extend(it)  # ends: the server closed the stream
    assert got[-1]["event"] == "bye"
    assert router.active_streams == 0


def test_non_finite_numbers_reach_the_browser_as_null(
    live: tuple[LiveServer, StreamRouter], plant: FakePlant
):
    server, _ = live
    plant.extra["fusion"] = {"sigma": math.nan, "v": [math.inf, 1.0]}
    events = read_events(server.url, 2)
    snap = json.loads(events[1]["data"])
    assert snap["fusion"] == {"sigma": None, "v": [None, 1.0]}


def test_history_is_sent_once_when_the_stream_starts(
    live: tuple[LiveServer, StreamRouter], plant: FakePlant
):
    server, _ = live
    now = time.time()
    plant.extra["history"] = {"cabin": [plant.pose("cabin", now - 1.0), plant.pose("cabin", now)]}
    events = read_events(server.url, 5)
    kinds = [e.get("event", "message") for e in events]
    assert kinds == ["config", "history", "message", "message", "message"]
    history = json.loads(events[1]["data"])
    assert [p["t"] for p in history["cabin"]] == [now - 1.0, now]
    assert all("history" not in json.loads(e["data"]) for e in events[2:])


def test_a_failing_snapshot_skips_ticks_but_keeps_the_stream(plant: FakePlant):
    state = {"fail": 0}

    def snapshot() -> dict[str, Any]:
        if state["fail"] > 0:
            state["fail"] -= 1
            raise RuntimeError("boom")
        return plant.snapshot()

    router = make_router(snapshot, 10.0)
    app = FastAPI()
    app.include_router(router)
    server = LiveServer(app).start()
    try:
        with httpx.Client(timeout=10) as c, c.stream("GET", server.url + "/stream") as r:
            it = sse_events(r.iter_lines())
            assert next(it)["event"] == "config"
            first = int(next(it)["id"])
            state["fail"] = 5
            after = int(next(it)["id"])
    finally:
        server.stop(before=router.close_streams)
    assert after - first >= 5
    assert router._encoder.failures == 5


def test_redact_hides_secrets_only():
    cfg = {
        "rest": {"api_key": "abc", "api_key_env": "FEEDNAV_API_KEY", "api_key_file": None},
        "sensors": [{"name": "x", "password": "p", "token": ""}],
        "db_secret": 3,
    }
    out = redact(cfg)
    assert out["rest"] == {
        "api_key": "********",
        "api_key_env": "FEEDNAV_API_KEY",
        "api_key_file": None,
    }
    assert out["sensors"][0] == {"name": "x", "password": "********", "token": ""}
    assert out["db_secret"] == "********"
    assert cfg["rest"]["api_key"] == "abc"


def test_to_json_dumps_models_and_sets():
    from api_schema.pose import Vector3

    assert json.loads(to_json({"v": Vector3(x=1, y=2, z=3), "s": {"b", "a"}})) == {
        "v": {"x": 1.0, "y": 2.0, "z": 3.0},
        "s": ["a", "b"],
    }
    assert Path(STATIC_DIR / "index.html").is_file()


def test_router_serves_from_a_new_event_loop_after_the_old_one_ended(plant: FakePlant):
    # the service's tests and restarts may run the same app on successive loops
    router = make_router(plant.snapshot, 10.0)
    app = FastAPI()
    app.include_router(router)
    for _ in range(2):
        server = LiveServer(app).start()
        try:
            events = read_events(server.url, 2)
            assert events[0]["event"] == "config" and "id" in events[1]
        finally:
            server.stop()
    router.close_streams()  # from a thread with no loop, after the loops ended
    server = LiveServer(app).start()
    try:
        with httpx.Client(timeout=5) as c:
            assert c.get(server.url + "/stream").status_code == 503
    finally:
        server.stop()
