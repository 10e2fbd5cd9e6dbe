"""``feednav status`` against a real HTTP server: lines printed and exit codes."""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi import FastAPI
from fastapi.responses import JSONResponse

from service.commands import status
from tests.service.live_http import FakePlant, LiveServer

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def plant() -> FakePlant:
    return FakePlant()


@pytest.fixture
def server(plant: FakePlant) -> Iterator[LiveServer]:
    app = FastAPI()

    @app.get("/health")
    async def health() -> JSONResponse:
        return JSONResponse(plant.snapshot()["health"])

    @app.get("/readyz")
    async def readyz() -> JSONResponse:
        ready = plant.extra.get("readyz", plant.ready)
        return JSONResponse({"ready": ready}, status_code=200 if ready else 503)

    with LiveServer(app) as srv:
        yield srv


def run(url: str, *extra: str) -> int:
    p = argparse.ArgumentParser()
    status.add_arguments(p)
    return status.main(p.parse_args(["--url", url, *extra]))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_ready_service_prints_a_few_lines_and_exits_0(
    server: LiveServer, capsys: pytest.CaptureFixture[str]
):
    assert run(server.url) == 0
    out = capsys.readouterr().out.splitlines()
    assert 4 <= len(out) <= 8
    assert out[0].startswith("feednav-test: READY, up 1 h")
    assert out[1].split()[:3] == ["cabin", "gnss_ins", "for"]
    assert "1 min 15 s" in out[1]
    assert out[2].split()[:2] == ["stewart", "ts_ins"]
    assert "sensors  16/16 healthy" in out[3]
    assert "zenoh" in out[4] and "peers" in out[4]


def test_lost_sensor_is_named_and_not_ready_exits_1(
    server: LiveServer, plant: FakePlant, capsys: pytest.CaptureFixture[str]
):
    plant.down.add("ts3")
    plant.problems.append("stewart navigator coasting")
    plant.set_mode("stewart", "kinematic")
    assert run(server.url) == 0, "a lost sensor alone does not make the service unready"
    out = capsys.readouterr().out
    assert "15/16 healthy; ts3 no data for 30 s" in out
    assert "stewart  kinematic" in out
    assert "problem  stewart navigator coasting" in out
    plant.ready = False
    assert run(server.url) == 1
    assert capsys.readouterr().out.startswith("feednav-test: NOT READY")


def test_readyz_has_the_last_word_and_json_output(
    server: LiveServer, plant: FakePlant, capsys: pytest.CaptureFixture[str]
):
    assert run(server.url, "--json") == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["instance"] == "feednav-test" and doc["ready"] is True
    plant.extra["readyz"] = False  # e.g. the service is stopping
    assert run(server.url) == 1


def test_unreachable_exits_2(capsys: pytest.CaptureFixture[str]):
    url = f"http://127.0.0.1:{free_port()}"
    assert run(url, "--timeout", "2") == 2
    err = capsys.readouterr().err
    assert "unreachable" in err and url in err


def test_not_a_feednav_service_exits_1(capsys: pytest.CaptureFixture[str]):
    app = FastAPI()

    @app.get("/health")
    async def health() -> dict[str, str]:
        return {"status": "ok"}

    with LiveServer(app) as srv:
        assert run(srv.url) == 1
    assert "not a health document" in capsys.readouterr().err


def test_as_a_script_for_the_engineer_on_call(server: LiveServer, plant: FakePlant):
    plant.ready = False
    proc = subprocess.run(
        [sys.executable, "-m", "service.commands.status", "--url", server.url],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO,
    )
    assert proc.returncode == 1, proc.stderr
    assert "NOT READY" in proc.stdout


def test_many_lost_sensors_still_fit_in_a_few_lines(
    server: LiveServer, plant: FakePlant, capsys: pytest.CaptureFixture[str]
):
    plant.down.update({"gnss1", "gnss2", "gnss3", "gnss4", "gnss5", "gnss6", "ts1"})
    plant.problems.extend(f"gnss{k}: no data for 30 s" for k in range(1, 7))
    plant.problems.extend(["cabin navigator: ins_only", "a", "b", "c"])
    assert run(server.url) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) <= 10
    sensors = next(line for line in out if line.startswith("  sensors"))
    assert sensors == "  sensors  9/16 healthy; gnss1, gnss2 and 5 more no data for 30 s"
    problems = [line for line in out if line.startswith("  problem")]
    assert problems[0] == "  problem  cabin navigator: ins_only"
    assert problems[-1] == "  problem  ... and 1 more (see GET /health)"
