"""Crashes: ``kill -9`` in the middle of a run, and in the middle of configuration writes.

The capture must be readable up to its last complete record (every line but a torn last one
parses), ``feednav replay`` must run on it and give back the poses the live run published
(same estimate times, same positions); a configuration change must leave the old or the new
file on disk, whole, whatever instant the process dies.
"""

from __future__ import annotations

import base64
import json
import random
import threading
import time
from pathlib import Path

import httpx
import pytest

from service.capture import CaptureReader
from service.settings import load_config
from tests.faults.harness import (
    API_KEY,
    PoseListener,
    ServiceProcess,
    cli_replay,
    fault_config,
    wait_for,
)
from tests.faults.plant import Plant


def _captures(cfg_dir: Path) -> list[Path]:
    return sorted((cfg_dir / "captures").glob("*.jsonl"))


def test_kill_9_mid_run_leaves_a_replayable_capture(tmp_path: Path) -> None:
    cfg = fault_config(tmp_path, capture={"flush_interval_s": 0.2})
    svc = ServiceProcess(cfg, tmp_path).start()
    z = PoseListener(cfg.output.listen[0])
    try:
        with Plant(cfg, seed=3) as plant:
            wait_for(lambda: svc.mode("cabin") == "gnss_ins", 40.0, 0.25, "cabin aided")
            time.sleep(1.5)
            records_live = svc.health()["capture"]["records"]
            svc.kill9()
            assert svc.proc is not None and svc.proc.returncode == -9
            sent = dict(plant.sent)
    finally:
        z.close()
        svc.stop()
    (cap,) = _captures(tmp_path)
    raw = cap.read_bytes()
    lines = raw.split(b"\n")
    complete, tail = lines[:-1], lines[-1]
    # every complete line is a record (the header first); at most the tail is torn
    assert json.loads(complete[0])["capture"] == 1
    for line in complete[1:]:
        rec = json.loads(line)
        base64.b64decode(rec["data"], validate=True)
    reader = CaptureReader.open(cap)
    recs = list(reader.records())
    assert len(recs) == len(complete) - 1, (len(recs), len(lines), tail[:80], reader.skipped)
    assert len(recs) >= records_live
    assert set(reader.skipped) <= {"torn_last_line"}
    assert (tail == b"") == ("torn_last_line" not in reader.skipped)
    # the capture holds what the plant sent (up to the kill): IMU frames, NMEA sentences
    imu = sum(len(r.data) for r in recs if r.stream == "imu_cabin") // 36
    assert 0.95 * sent["imu_cabin"] <= imu <= sent["imu_cabin"]
    assert reader.config["rest"].get("api_key") in (None, "**********", "***")

    # a torn record at the end (the worst a crash can leave) is skipped and counted
    torn = tmp_path / "torn.jsonl"
    torn.write_bytes(raw if tail else raw + complete[-1][: len(complete[-1]) // 2])
    out = tmp_path / "replay"
    summary = cli_replay(torn, out)
    assert summary["records"] == len(recs)
    assert summary["skipped"] == {"torn_last_line": 1}
    assert summary["estimates"].get("cabin", 0) > 0
    rows = (out / "est_cabin.csv").read_text().splitlines()
    assert rows[0].startswith("t,x,y,z,yaw,pitch,roll,sx,") and len(rows) > 100

    # the replay publishes the live run's poses: same estimate times, same numbers
    live = {round(p["t"], 6): p for p in z.poses["cabin"] if p["mode"] != "invalid"}
    replayed = [json.loads(line) for line in (out / "published.jsonl").read_text().splitlines()]
    common = [p for p in replayed if round(p["t"], 6) in live]
    assert len(common) > 0.9 * len(live) > 50, (len(common), len(live))
    for p in common:
        q = live[round(p["t"], 6)]
        for k in "xyz":
            assert abs(p["position"][k] - q["position"][k]) < 1e-9
        assert p["mode"] == q["mode"]


def test_config_write_survives_kill_9_at_any_instant(tmp_path: Path) -> None:
    cfg = fault_config(tmp_path, sensors=[])
    values = [0.99 + 0.0001 * i for i in range(90)]
    seen_ok: list[float] = []
    for round_ in range(3):
        svc = ServiceProcess(cfg, tmp_path / f"r{round_}").start()
        path = svc.config_path
        stop = threading.Event()
        errors: list[str] = []

        def writer(
            svc: ServiceProcess = svc, stop: threading.Event = stop, errors: list[str] = errors
        ) -> None:
            with httpx.Client(base_url=svc.url, timeout=2.0) as c:
                cur = c.get("/config").json()
                i = 0
                while not stop.is_set():
                    cur["filter"]["gate_probability"] = values[i % len(values)]
                    i += 1
                    try:
                        r = c.put("/config", json=cur, headers={"X-API-Key": API_KEY})
                    except httpx.HTTPError:
                        return
                    if r.status_code == 200:
                        seen_ok.append(cur["filter"]["gate_probability"])
                    else:
                        errors.append(r.text)

        th = threading.Thread(target=writer, daemon=True)
        th.start()
        time.sleep(random.uniform(0.4, 1.2))
        svc.kill9()
        stop.set()
        th.join(5.0)
        svc.stop()
        assert not errors, errors[:3]
        # whole: the file parses and validates, and is one of the versions written (or the
        # original if the process died before the first write reached the disk)
        on_disk = load_config(path, environ={})
        g = on_disk.filter.gate_probability
        assert g == cfg.filter.gate_probability or g in values, g
        assert on_disk.model_dump(exclude={"filter"}) == cfg.model_dump(exclude={"filter"})
    assert len(seen_ok) > 5


@pytest.mark.parametrize("junk", [b"", b'{"t": 1.0, "stream": "imu_cabin", "dir": "rx", "da'])
def test_replay_of_a_capture_cut_anywhere(tmp_path: Path, junk: bytes) -> None:
    """A capture cut at an arbitrary byte (power cut mid-line) still replays."""
    cfg = fault_config(tmp_path)
    with ServiceProcess(cfg, tmp_path) as svc, Plant(cfg, seed=4):
        wait_for(lambda: svc.health()["capture"]["records"] > 2000, 20.0, 0.2, "records")
    (cap,) = _captures(tmp_path)
    raw = cap.read_bytes()
    cut = raw[: random.randrange(len(raw) // 2, len(raw))] + junk
    p = tmp_path / "cut.jsonl"
    p.write_bytes(cut)
    out = tmp_path / "out"
    summary = cli_replay(p, out)
    full_lines = cut.count(b"\n") - 1
    assert summary["records"] in (full_lines, full_lines - 1)
    assert set(summary["skipped"]) <= {"torn_last_line", "bad_record"}
