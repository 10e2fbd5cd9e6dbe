"""``feednav align`` on the real laser-gyro log and on a capture of KVH frames."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from adapters.kvh import encode_frame
from api_schema.defaults import default_config
from fusion import earth
from fusion.rotation import mat_from_ypr
from service.capture import CaptureWriter
from service.cli import main

PSINS = (
    Path(__file__).resolve().parents[3] / "shared" / "data" / "psins-lasergyro" / "lasergyro.imu"
)


def test_align_psins_json(capsys: pytest.CaptureFixture[str]) -> None:
    if not PSINS.is_file():
        pytest.skip("shared data not present")
    rc = main(["align", str(PSINS), "--start", "1500", "--end", "1800", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(out) == {"t", "yaw_deg", "pitch_deg", "roll_deg", "sigma_deg"}
    assert out["t"] == 1800.0
    assert abs(out["yaw_deg"] + 90.6) < 0.3
    assert abs(out["pitch_deg"] - 1.0) < 0.05 and abs(out["roll_deg"] - 0.4) < 0.05
    assert 0 < out["sigma_deg"]["pitch"] < 0.05 and 0 < out["sigma_deg"]["yaw"] < 1.0


def test_align_capture_of_kvh_frames(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = default_config()
    imu = next(s for s in cfg.sensors if s.name == "imu_cabin")
    rate = imu.rate_hz
    lat, _, h = earth.ecef_to_geodetic(np.array(cfg.site.origin_ecef_m))
    C = mat_from_ypr(math.radians(40.0), math.radians(1.5), math.radians(-0.7))
    w_i = C.T @ earth.earth_rate_n(lat)
    f_i = C.T @ np.array([0.0, 0.0, earth.gravity(lat, h)])
    rng = np.random.default_rng(0)
    p = tmp_path / "cap.jsonl"
    w = CaptureWriter(p, cfg.model_dump(mode="json"), fsync=False)
    t0 = 1.7e9
    n = int(300 * rate)
    arw = 0.001 * math.pi / 180 / 60
    for k in range(n):
        dth = w_i / rate + rng.normal(0, arw / math.sqrt(rate), 3)
        dv = f_i / rate + rng.normal(0, 1e-5 / math.sqrt(rate), 3)
        w.write(t0 + (k + 1) / rate, "imu_cabin", "rx", encode_frame(tuple(dth), tuple(dv), k))
    w.close()
    rc = main(["align", str(p), "--start", "0", "--end", "299", "--json", "--gyro-bias", "0.01"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    sig = out["sigma_deg"]
    assert abs(out["yaw_deg"] - 40.0) < 3 * sig["yaw"] and sig["yaw"] < 0.2
    assert abs(out["pitch_deg"] - 1.5) < 3 * sig["pitch"] + 1e-3
    assert abs(out["roll_deg"] + 0.7) < 3 * sig["roll"] + 1e-3


def test_align_refuses_bad_window(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["align", "/nonexistent", "--start", "0", "--end", "1"]) == 2
    assert main(["align", __file__, "--start", "5", "--end", "1"]) == 2
