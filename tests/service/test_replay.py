"""replay's trajectory CSVs: the DESIGN columns first, then the published σ and the mode,
and what it writes is what ``simulator.evaluate`` reads back."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from adapters.kvh import encode_frame
from api_schema.defaults import default_config
from fusion.types import Mode, NavEstimate
from service.capture import CaptureReader, CaptureWriter
from service.decoders import DecoderBank
from service.replay import CSV_HEADER, csv_row, decode_block, decode_records, replay_capture
from service.settings import validate_config
from simulator.evaluate import load_estimates, load_trajectory
from tests.short_scenario import SHORT_REPLAY, simulated_capture

HEADER = "t,x,y,z,yaw,pitch,roll,sx,sy,sz,syaw,spitch,sroll,mode"


def _estimate(t: float, mode: Mode) -> NavEstimate:
    return NavEstimate(
        t=t,
        body="stewart",
        pos_F=(1.5, -2.25, -150.125),
        vel_F=(0.0, 0.0, 0.0),
        quat_FB=(1.0, 0.0, 0.0, 0.0),
        ypr_deg=(179.99, -0.5, 0.25),
        sigma_pos_m=(0.001, 0.002, 0.003),
        sigma_att_deg=(0.01, 0.02, 0.03),
        mode=mode,
    )


def test_row_is_the_design_columns_then_sigma_and_mode() -> None:
    assert ",".join(CSV_HEADER) == HEADER
    row = csv_row(_estimate(100.0, Mode.TS_INS))
    assert row == [
        100.0,
        1.5,
        -2.25,
        -150.125,
        179.99,
        -0.5,
        0.25,
        0.001,
        0.002,
        0.003,
        0.01,
        0.02,
        0.03,
        "ts_ins",
    ]
    assert len(row) == len(CSV_HEADER)


def test_evaluate_reads_back_what_replay_writes(tmp_path: Path) -> None:
    p = tmp_path / "est_stewart.csv"
    modes = [Mode.ALIGNING, Mode.TS_INS, Mode.KINEMATIC, Mode.INVALID]
    with p.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_HEADER)
        for i, m in enumerate(modes):
            w.writerow(csv_row(_estimate(100.0 + 0.02 * i, m)))
    tr = load_estimates(p)
    assert tr.sigma is not None and tr.mode is not None
    np.testing.assert_allclose(tr.t, 100.0 + 0.02 * np.arange(4))
    np.testing.assert_array_equal(tr.pose[1], [1.5, -2.25, -150.125, 179.99, -0.5, 0.25])
    np.testing.assert_array_equal(tr.sigma[2], [0.001, 0.002, 0.003, 0.01, 0.02, 0.03])
    assert list(tr.mode) == ["aligning", "ts_ins", "kinematic", "invalid"]
    t, pose = load_trajectory(p)  # the DESIGN columns alone, as before
    assert pose.shape == (4, 6) and t[0] == 100.0


def test_replay_writes_the_header(tmp_path: Path) -> None:
    """An IMU alone gives no estimate, but the files and their header are there."""
    cfg = default_config()
    cap = tmp_path / "c.jsonl"
    w = CaptureWriter(cap, cfg.model_dump(mode="json"), fsync=False)
    for i in range(200):
        w.write(1.6e9 + 0.005 * i, "imu_cabin", "rx", encode_frame((0, 0, 0), (0, 0, 0.049), i))
    w.close()
    res = replay_capture(cap, tmp_path / "out")
    assert res.samples == 200
    for body in ("cabin", "stewart"):
        lines = (tmp_path / "out" / f"est_{body}.csv").read_text().splitlines()
        assert lines[0] == HEADER


@pytest.fixture(scope="module")
def short_capture(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulated_capture(tmp_path_factory.mktemp("short-replay"), SHORT_REPLAY, seed=2)


def test_block_decoding_gives_the_samples_and_counts_of_record_by_record(
    short_capture: Path,
) -> None:
    reader = CaptureReader.open(short_capture)
    cfg = validate_config(reader.config, "test")
    recs = list(reader.records())
    one, blk = DecoderBank(cfg), DecoderBank(cfg)
    want = [one.feed(r.stream, r.dir, r.data, r.t) for r in recs]
    got: list[list[Any]] = []
    for k in range(0, len(recs), 700):
        got += decode_records(blk, recs[k : k + 700])
    assert got == want
    assert decode_block(DecoderBank(cfg), recs[:700]) == [s for o in want[:700] for s in o]
    kinds = {type(s).__name__ for o in got for s in o}
    assert {"ImuSample", "GnssFix", "TsObservation", "WeatherSample", "ActuatorSample"} <= kinds
    for name, dec in one.decoders.items():
        assert blk.decoders[name].stats.as_dict() == dec.stats.as_dict(), name


def test_replay_output_does_not_depend_on_the_decoding_block(
    short_capture: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import service.replay as replay

    a = replay_capture(short_capture, tmp_path / "a")
    monkeypatch.setattr(replay, "DECODE_RECORDS", replay.BLOCK_RECORDS)
    b = replay_capture(short_capture, tmp_path / "b")
    monkeypatch.setattr(replay, "DECODE_RECORDS", 3 * replay.BLOCK_RECORDS)
    c = replay_capture(short_capture, tmp_path / "c")
    assert a.estimates == b.estimates == c.estimates and sum(a.published.values()) > 100
    for f in ("est_cabin.csv", "est_stewart.csv", "published.jsonl"):
        data = (tmp_path / "a" / f).read_bytes()
        assert data == (tmp_path / "b" / f).read_bytes() == (tmp_path / "c" / f).read_bytes(), f


def test_replay_leaves_the_collectors_freeze_as_it_was(short_capture: Path, tmp_path: Path) -> None:
    """replay_capture freezes what is alive before it for the cyclic collector and unfreezes
    it at its end (a freeze its caller made stays), and gives the thresholds back."""
    import gc

    gc.unfreeze()  # an earlier test in this process may have started a service, which freezes
    assert gc.get_freeze_count() == 0
    before = gc.get_threshold()
    a = replay_capture(short_capture, tmp_path / "a")
    assert gc.get_freeze_count() == 0 and gc.get_threshold() == before
    gc.freeze()
    try:
        n = gc.get_freeze_count()
        b = replay_capture(short_capture, tmp_path / "b")
        assert gc.get_freeze_count() >= n > 0
    finally:
        gc.unfreeze()
    assert a.estimates == b.estimates
    for f in ("est_cabin.csv", "est_stewart.csv", "published.jsonl"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f


def test_the_compiled_kernels_publish_what_their_python_sources_do(
    short_capture: Path, tmp_path: Path
) -> None:
    """The replay with the numerical kernels compiled (``fusion.jit``) against the same
    replay with ``NUMBA_DISABLE_JIT=1`` (each kernel its plain Python source): the same
    estimates, times and modes, positions within 1e-6 mm, attitudes within 1e-8 deg and the
    sigmas within 1e-9 of themselves."""
    import os
    import subprocess
    import sys

    replay_capture(short_capture, tmp_path / "jit")
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    cmd = [sys.executable, "-m", "service.cli", "replay", str(short_capture), "--quiet"]
    out = subprocess.run(
        [*cmd, "--out", str(tmp_path / "py")], env=env, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    for body in ("cabin", "stewart"):
        a = list(csv.reader((tmp_path / "jit" / f"est_{body}.csv").read_text().splitlines()))
        b = list(csv.reader((tmp_path / "py" / f"est_{body}.csv").read_text().splitlines()))
        assert a[0] == b[0] and len(a) == len(b) > 500, body
        assert [r[0] for r in a] == [r[0] for r in b] and [r[-1] for r in a] == [r[-1] for r in b]
        x = np.array([[float(v) for v in r[1:-1]] for r in a[1:]])
        y = np.array([[float(v) for v in r[1:-1]] for r in b[1:]])
        assert np.abs(x[:, 0:3] - y[:, 0:3]).max() < 1e-9, body  # m
        assert np.abs(x[:, 3:6] - y[:, 3:6]).max() < 1e-8, body  # deg
        np.testing.assert_allclose(x[:, 6:], y[:, 6:], rtol=1e-9, atol=0.0)
