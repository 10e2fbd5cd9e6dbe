"""simulate(): the files, their formats, the capture's content, determinism per seed."""

from __future__ import annotations

import base64
import hashlib
import json
from pathlib import Path

import numpy as np

from adapters.geocom import GeoComCaptureDecoder
from adapters.kvh import KvhDecoder
from adapters.nmea import NmeaDecoder
from api_schema.config import FeedNavConfig
from simulator.emit import simulate


def _digest(d: Path) -> dict[str, str]:
    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(d.iterdir())
        if p.is_file()
    }


def test_short_scenario_files_and_determinism(short_path: str, tmp_path: Path) -> None:
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    calls: list[tuple[float, float]] = []
    res = simulate(short_path, a, seed=4, progress=lambda d, n: calls.append((d, n)))
    simulate(short_path, b, seed=4)
    simulate(short_path, c, seed=5)
    assert calls and calls[-1][0] == calls[-1][1]
    names = {"capture.jsonl", "truth_cabin.csv", "truth_stewart.csv", "source.csv", "scenario.json"}
    assert names <= {p.name for p in a.iterdir()}
    assert _digest(a) == _digest(b)
    assert _digest(a)["capture.jsonl"] != _digest(c)["capture.jsonl"]

    meta = json.loads((a / "scenario.json").read_text())
    assert [p["name"] for p in meta["phases"]] == ["align", "changing", "tracking"]
    ph = {p["name"]: p for p in meta["phases"]}
    assert ph["tracking"]["end"] - ph["changing"]["start"] == 60.0
    assert res.records > 0

    for body in ("cabin", "stewart"):
        lines = (a / f"truth_{body}.csv").read_text().splitlines()
        assert lines[0] == "t,x,y,z,yaw,pitch,roll"
        rows = np.loadtxt(a / f"truth_{body}.csv", delimiter=",", skiprows=1)
        assert rows.shape[1] == 7 and np.all(np.diff(rows[:, 0]) > 0)
    src = (a / "source.csv").read_text().splitlines()
    assert src[0] == "t,az_deg,za_deg" and len(src) > 60


def test_capture_is_a_design_7_capture_the_adapters_read(short_path: str, tmp_path: Path) -> None:
    simulate(short_path, tmp_path, seed=1)
    with (tmp_path / "capture.jsonl").open() as f:
        head = json.loads(f.readline())
        recs = [json.loads(line) for line in f]
    assert head["capture"] == 1 and head["started"].endswith("Z")
    cfg = FeedNavConfig.model_validate(head["config"])  # replay rebuilds everything from it
    assert len(cfg.sensors_of("gnss")) == 6 and len(cfg.sensors_of("total_station")) == 6
    ts = [r["t"] for r in recs]
    assert ts == sorted(ts)
    assert {r["dir"] for r in recs} == {"rx", "tx"}
    assert {r["stream"] for r in recs} == {s.name for s in cfg.sensors}
    imu = KvhDecoder(200.0, "imu_cabin")
    gnss = NmeaDecoder("gnss1")
    ts1 = GeoComCaptureDecoder("ts1", 0.010, 2.0)
    n_imu = n_gnss = 0
    obs = []
    for r in recs:
        data = base64.b64decode(r["data"])
        if r["stream"] == "imu_cabin":
            n_imu += len(imu.feed(data, r["t"]))
        elif r["stream"] == "gnss1":
            n_gnss += len(gnss.feed(data, r["t"]))
        elif r["stream"] == "ts1":
            obs += ts1.feed(data, r["t"], r["dir"])
    assert n_imu == 200 * 70 and imu.stats.dropped == {}
    # GGA + GST + RMC per epoch at 20 Hz, an epoch lost now and then (drop_prob 0.0005)
    assert 20 * 70 - 5 <= n_gnss <= 20 * 70 and gnss.stats.dropped == {}
    assert len(obs) >= 25 and ts1.stats.dropped.get("late", 0) <= 1
