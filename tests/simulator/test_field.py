"""The `field` scenario (issue 11): UDP reordering, a 0.4 m/s source change, cabin vibration;
and the paper scenario unchanged by them."""

from __future__ import annotations

import asyncio
import copy
import gzip
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

from adapters.kvh import KvhDecoder
from adapters.nmea import NmeaSentenceDecoder
from api_schema.config import FeedNavConfig, GnssSensor, ImuSensor
from api_schema.defaults import default_config
from service.cli import main as cli_main
from simulator import attitude as att
from simulator.emit import scenario_config
from simulator.feed_support import ARCSEC, FeedSupportTruth, trapezoid7
from simulator.inertial import EarthF, imu_increments
from simulator.live import run_live
from simulator.scenario import Scenario, available
from simulator.streams import Window, gnss_chunk, imu_chunk

IMU = ImuSensor(name="imu_cabin", body="cabin", transport="udp://127.0.0.1:9")
GNSS = GnssSensor(name="gnss1", transport="udp://127.0.0.1:9", antenna_c_m=(6.5, 0.0, 0.5))


@pytest.fixture(scope="module")
def field() -> FeedSupportTruth:
    return FeedSupportTruth(Scenario.load("field"), default_config(), seed=1)


def test_field_is_shipped_and_listed(capsys: pytest.CaptureFixture[str]) -> None:
    assert "field" in available()
    assert cli_main(["simulate", "--list"]) == 0
    assert "field" in capsys.readouterr().out.split()
    d = Scenario.load("field").data
    assert d["imu"]["reorder_prob"] == 0.005 and d["gnss"]["reorder_prob"] == 0.005
    assert d["ts"]["mode"] == "tracking" and d["ts"]["poll_rate_hz"] == 10.0
    paper = Scenario.load("paper").data
    assert paper["imu"]["reorder_prob"] == 0.0 and paper["gnss"]["reorder_prob"] == 0.0
    assert not any(paper["cabin"]["vibration"]["accel_rms_mps2"])


# ------------------------------------------------------------------------------ reordering


def _unwrap(seqs: list[int]) -> np.ndarray:
    """Sequence counters (mod 128) of frames a few apart, unwrapped."""
    out = [seqs[0]]
    for s in seqs[1:]:
        d = (s - out[-1]) % 128
        out.append(out[-1] + (d if d < 64 else d - 128))
    return np.asarray(out)


def test_imu_datagrams_arrive_after_their_successor_at_the_rate(
    truth: FeedSupportTruth,
) -> None:
    p = dict(truth.scn.data["imu"], reorder_prob=0.005)
    ta = truth.scn.t_start + 60.0
    ch = imu_chunk(Window(truth, 7, ta, ta + 120.0), IMU, p)
    ref = imu_chunk(Window(truth, 7, ta, ta + 120.0), IMU, truth.scn.data["imu"])
    n = len(ref.t)
    assert n == 24000 and sorted(ch.data) == sorted(ref.data)  # the same frames, reordered
    assert np.all(np.diff(ch.t) >= 0)  # a chunk is in receive order
    # every frame decodes on its own (checksums intact)
    samples = [KvhDecoder(200.0, "imu").feed(d, t)[0] for t, d in zip(ch.t, ch.data, strict=True)]
    seq = _unwrap([x.seq for x in samples])
    high = np.maximum.accumulate(seq)
    late = np.flatnonzero(seq < high)
    expected = 0.005 * n
    assert abs(late.size - expected) < 4.0 * math.sqrt(expected), late.size
    # each late frame arrives after its successor, one or two frames behind, and was
    # delayed by 1-2 periods beyond where it would have been
    assert set((high[late] - seq[late]).tolist()) <= {1, 2}
    assert len(set(seq.tolist())) == n
    t_ref = dict(zip(ref.data, ref.t, strict=True))
    extra = np.array([ch.t[i] - t_ref[ch.data[i]] for i in late])
    assert np.all((extra > 0.004) & (extra < 0.0105))
    on_time = [i for i in range(n) if i not in set(late.tolist())]
    assert all(ch.t[i] == t_ref[ch.data[i]] for i in on_time)


def _epochs(ch: list[tuple[float, bytes]]) -> list[tuple[float, str, str]]:
    dec = NmeaSentenceDecoder()
    out = []
    for t, d in ch:
        (s,) = dec.feed(d, t)  # every sentence's checksum is good
        out.append((t, str(s["sentence"]), d.split(b",")[1].decode()))
    return out


def test_gnss_epochs_arrive_after_the_next_epoch_at_the_rate(truth: FeedSupportTruth) -> None:
    p = dict(truth.scn.data["gnss"], reorder_prob=0.005, drop_prob=0.0)
    ta = truth.scn.t_start
    ch = gnss_chunk(Window(truth, 3, ta, ta + 600.0), GNSS, p)
    ref = gnss_chunk(Window(truth, 3, ta, ta + 600.0), GNSS, dict(p, reorder_prob=0.0))
    assert sorted(ch.data) == sorted(ref.data) and np.all(np.diff(ch.t) >= 0)
    recs = _epochs(list(zip(ch.t, ch.data, strict=True)))
    # the three sentences of an epoch stay together, GGA GST RMC
    kinds = [k[-3:] for _, k, _ in recs]
    assert kinds == ["GGA", "GST", "RMC"] * (len(recs) // 3)
    utc = [u for _, k, u in recs if k.endswith("GGA")]
    n = len(utc)
    assert n == 12000
    tod = np.array([float(u[:2]) * 3600 + float(u[2:4]) * 60 + float(u[4:]) for u in utc])
    late = np.flatnonzero(tod < np.maximum.accumulate(tod))
    expected = 0.005 * n
    assert abs(late.size - expected) < 4.0 * math.sqrt(expected), late.size
    # a late epoch comes after the next epoch's RMC (one or two epochs behind)
    behind = np.round((np.maximum.accumulate(tod) - tod)[late] * 20.0).astype(int)
    assert set(behind.tolist()) <= {1, 2}
    gga_t = np.array([t for t, k, _ in recs if k.endswith("GGA")])
    rmc_t = np.array([t for t, k, _ in recs if k.endswith("RMC")])
    assert np.all(gga_t[late] > rmc_t[late - 1])


def test_reordering_is_off_without_errors(truth: FeedSupportTruth) -> None:
    p = dict(truth.scn.data["imu"], reorder_prob=0.5)
    ta = truth.scn.t_start
    ch = imu_chunk(Window(truth, 1, ta, ta + 1.0, errors=False), IMU, p)
    seq = _unwrap([KvhDecoder(200.0, "i").feed(d, 0.0)[0].seq for d in ch.data])
    assert np.all(np.diff(seq) == 1)


async def test_live_sends_reordered_datagrams_in_receive_order(tmp_path: Path) -> None:
    # a high rate so that a few seconds of live streaming show it; only the IMUs stream
    path = tmp_path / "reorder.toml"
    path.write_text('base = "paper"\nname = "reorder"\n[imu]\nreorder_prob = 0.05\n')
    base = scenario_config(Scenario.load(str(path))).model_dump(mode="python")
    for s in base["sensors"]:
        s["enabled"] = s["kind"] == "imu"
    cfg = FeedNavConfig.model_validate(base)
    sent: list[tuple[str, float, bytes]] = []
    stop = asyncio.Event()
    task = asyncio.create_task(
        run_live(str(path), cfg, stop, seed=2, track_s=60.0, on_send=lambda *x: sent.append(x))
    )
    for _ in range(400):
        await asyncio.sleep(0.05)
        if sum(1 for x in sent if x[0] == "imu_cabin") > 1000:
            break
    stop.set()
    await asyncio.wait_for(task, 30.0)
    frames = [d for name, _, d in sent if name == "imu_cabin"]
    assert len(frames) > 1000
    seq = _unwrap([KvhDecoder(200.0, "imu").feed(d, 0.0)[0].seq for d in frames])
    high = np.maximum.accumulate(seq)
    late = seq < high
    # late frames are sent after their successor, never more than two behind, none lost or
    # sent twice; but the stop may fall between a frame's successor and the frame itself,
    # which is then never sent (CI once: 1007 of 1008): only those at the end may be missing
    assert 0.02 * seq.size < late.sum() < 0.08 * seq.size
    assert set((high - seq)[late].tolist()) <= {1, 2}
    assert len(set(seq.tolist())) == seq.size
    missing = set(range(int(seq.min()), int(seq.max()) + 1)) - set(seq.tolist())
    assert missing <= {int(seq.max()) - 1, int(seq.max()) - 2}, sorted(missing)


# ------------------------------------------------------------------------------ source change


def test_trapezoid_profile() -> None:
    u = np.linspace(-1.0, 101.0, 10201)
    w = trapezoid7(u, 100.0, 20.0)
    assert w[0] == 0.0 and w[-1] == 1.0 and np.all(np.diff(w) >= 0)
    v = np.gradient(w, u)
    assert v.max() == pytest.approx(1.0 / 80.0, rel=1e-6)  # cruise: 1 / (duration - ramp)
    mid = (u > 20.0) & (u < 80.0)
    assert np.allclose(v[mid], 1.0 / 80.0, rtol=1e-9)


def test_field_source_change_peaks_at_0_4_m_per_s(field: FeedSupportTruth) -> None:
    t0 = field.scn.t_start
    t = np.arange(t0, t0 + 180.0, 0.02)
    plan = np.linalg.norm(field.cabin_plan.state(t).vel, axis=1)
    assert plan.max() == pytest.approx(0.4, abs=1e-4)
    assert np.mean(plan > 0.38) > 0.6  # it cruises at 0.38-0.4 m/s for most of the change
    # the truth (1 s averages: the vibration's mm/s apart) reaches it too
    vel = field.cabin.state(t).vel
    k = 50
    smooth = np.linalg.norm(np.cumsum(vel, axis=0)[k:] - np.cumsum(vel, axis=0)[:-k], axis=1) / k
    assert smooth.max() == pytest.approx(0.4, abs=0.01)
    # tracking stays within DESIGN §3's 22 mm/s
    tt = np.arange(t0 + 185.0, field.t_end, 0.5)
    assert np.linalg.norm(field.cabin_plan.state(tt).vel, axis=1).max() < 0.022
    assert field.slew_b - t0 < float(field.scn.data["phases"]["changing_s"])


def test_paper_slew_unchanged(truth: FeedSupportTruth) -> None:
    t0 = truth.scn.t_start
    assert truth.slew_b - t0 == pytest.approx(170.0)
    t = np.arange(t0, t0 + 180.0, 0.05)
    peak = np.linalg.norm(truth.cabin_plan.state(t).vel, axis=1).max()
    assert peak == pytest.approx(0.334, abs=0.001)  # the truth: 0.336 (seed 1)


# ------------------------------------------------------------------------------ vibration


def test_field_vibration_rms_as_configured(field: FeedSupportTruth) -> None:
    cfg = field.scn.data["cabin"]["vibration"]
    ((proc, shape),) = field.cabin.vibration
    t = field.scn.t_start + np.arange(0.0, 120.0, 0.001)
    x, _, a = (v @ shape for v in proc.eval3(t, 2))
    rms = np.sqrt(np.mean(x * x, axis=0))
    rms_a = np.sqrt(np.mean(a * a, axis=0))
    assert rms_a[:3] == pytest.approx(cfg["accel_rms_mps2"], rel=0.03)
    assert rms[3:] / ARCSEC == pytest.approx(cfg["angle_rms_arcsec"], rel=0.03)
    assert np.all(rms[:3] < 1e-4) and np.all(rms[:3] > 5e-6)  # micrometres, not millimetres
    f = proc.omega / (2.0 * math.pi)
    assert f.min() >= cfg["f_min_hz"] and f.max() <= cfg["f_max_hz"]
    # in the truth that the GNSS and the total stations see, and carried by the Stewart
    pos_v, _ = field.cabin.pose(t[:1000])
    pos_0 = pos_v - x[:1000, :3]
    assert np.abs(pos_v - pos_0).max() > 1e-6
    assert len(field.stewart.vibration) == 1


def test_consecutive_increments_differ_in_field_not_in_paper(
    field: FeedSupportTruth, truth: FeedSupportTruth
) -> None:
    def spread(tr: FeedSupportTruth) -> float:
        ta = tr.scn.t_start + 300.0
        ch = imu_chunk(Window(tr, 1, ta, ta + 5.0), IMU, tr.scn.data["imu"])
        dec = KvhDecoder(200.0, "imu")
        dv = np.array([x.dvel for t, d in zip(ch.t, ch.data, strict=True) for x in dec.feed(d, t)])
        return float(np.std(np.diff(dv, axis=0)))

    assert spread(field) > 5e-4  # m/s from one 5 ms increment to the next
    assert spread(truth) < 2e-5  # smooth motion: the accelerometer noise only


def test_vibration_increments_are_exact(field: FeedSupportTruth) -> None:
    ef = EarthF(field.origin_ecef)
    lever = np.array([0.5, 0.3, 0.2])
    mat_Bi = att.mat_from_ypr(np.radians([30.0, 2.0, -1.0]))
    t0 = field.scn.t_start + 80.0
    n, m = 400, 32
    edges = t0 + np.arange(n + 1) / 200.0
    fine = t0 + np.arange(n * m + 1) / (200.0 * m)
    a, b = imu_increments(field.cabin, fine, mat_Bi, lever, ef, exact_vibration=False)
    ref_th, ref_v = a.reshape(n, m, 3).sum(1), b.reshape(n, m, 3).sum(1)
    dth, dv = imu_increments(field.cabin, edges, mat_Bi, lever, ef)
    assert np.abs(dth - ref_th).max() < 2e-11 and np.abs(dv - ref_v).max() < 1e-8
    # Simpson alone is 0.2 % high at 50 Hz: the analytic part is what makes it exact
    _, sv = imu_increments(field.cabin, edges, mat_Bi, lever, ef, exact_vibration=False)
    assert np.abs(sv - ref_v).max() > 1e-6


# ------------------------------------------------------------------------------ paper


# The paper scenario's IMU and GNSS bytes and receive times over [80, 82) s and its truth
# there (seed 3), as simulated before reordering, vibration and slew profiles existed (commit
# 337bb5d; the sha256 of [80, 85) s held since 5c6c118). Stored, not hashed: numpy's
# vectorised sin/cos differ in the last bit between CPUs (AVX-512 or not), which moves a
# rounded NMEA digit or a float32 now and then; each such difference must stay within one unit
# of the field's last digit. Written by ``python -m tests.simulator.test_field``. A change
# beyond that changes the README's paper figures.
PAPER_REFERENCE = Path(__file__).with_name("data") / "paper_80_82_seed3.json.gz"


def _paper_window(truth: FeedSupportTruth) -> dict[str, Any]:
    scn = truth.scn
    cfg = default_config()
    ta = scn.t_start + 80.0
    tb = ta + 2.0
    records: list[list[Any]] = []
    for s in cfg.sensors:
        if isinstance(s, ImuSensor):
            c = imu_chunk(Window(truth, 3, ta, tb), s, scn.data["imu"])
            records += [[s.name, t, d.hex()] for t, d in zip(c.t, c.data, strict=True)]
        elif isinstance(s, GnssSensor):
            c = gnss_chunk(Window(truth, 3, ta, tb), s, scn.data["gnss"])
            records += [[s.name, t, d.decode()] for t, d in zip(c.t, c.data, strict=True)]
    t = np.arange(ta, tb, 0.02)
    poses = [np.hstack(traj.pose(t)).tolist() for traj in (truth.cabin, truth.stewart)]
    return {"records": records, "truth": poses}


def _same_nmea(a: str, b: str) -> bool:
    """Equal, or equal but for numeric fields that differ by at most one unit of their last
    digit (and the checksums that follow)."""
    if a == b:
        return True
    fa = [x for line in a.split("\n") for x in line.split("*")[0].split(",")]
    fb = [x for line in b.split("\n") for x in line.split("*")[0].split(",")]
    if len(fa) != len(fb):
        return False
    for x, y in zip(fa, fb, strict=True):
        if x == y:
            continue
        try:
            dx, dy = float(x), float(y)
        except ValueError:
            return False
        decimals = len(x.partition(".")[2])
        if len(y.partition(".")[2]) != decimals or abs(dx - dy) > 1.01 * 10.0**-decimals:
            return False
    return True


def _same_kvh(a: str, b: str, t: float) -> bool:
    """Equal frames, or frames whose increments differ by a few float32 roundings."""
    if a == b:
        return True
    da = KvhDecoder(200.0, "imu").feed(bytes.fromhex(a), t)
    db = KvhDecoder(200.0, "imu").feed(bytes.fromhex(b), t)
    if len(da) != 1 or len(db) != 1:
        return False  # not one good frame (CRC, layout)
    sa, sb = da[0], db[0]
    va = np.hstack([sa.dtheta, sa.dvel])
    vb = np.hstack([sb.dtheta, sb.dvel])
    return sa.seq == sb.seq and bool(np.all(np.abs(va - vb) <= 4e-7 * np.abs(va) + 1e-30))


def test_paper_output_unchanged(truth: FeedSupportTruth) -> None:
    assert not truth.cabin.vibration and not truth.stewart.vibration
    with gzip.open(PAPER_REFERENCE, "rt") as fh:
        ref = json.load(fh)
    got = _paper_window(truth)
    assert len(got["records"]) == len(ref["records"]) > 400
    for (name, t, d), (rname, rt, rd) in zip(got["records"], ref["records"], strict=True):
        assert name == rname and t == pytest.approx(rt, abs=1e-9), (name, t, rname, rt)
        same = _same_kvh(d, rd, t) if name.startswith("imu") else _same_nmea(d, rd)
        assert same, (name, t, d, rd)
    # positions to 1 nm, angles to 1e-9 deg: the platform's rounding, nothing more
    assert_allclose(np.asarray(got["truth"]), np.asarray(ref["truth"]), rtol=0, atol=1e-9)


def test_vibration_switches_on_in_any_scenario(truth: FeedSupportTruth) -> None:
    d = copy.deepcopy(truth.scn.data)
    d["cabin"]["vibration"]["accel_rms_mps2"] = [0.1, 0.0, 0.0]
    tr = FeedSupportTruth(Scenario("paper-vib", d), default_config(), seed=3)
    assert len(tr.cabin.vibration) == 1
    t = np.arange(tr.scn.t_start, tr.scn.t_start + 10.0, 0.01)
    diff = tr.cabin.pose(t)[0] - truth.cabin.pose(t)[0]
    assert 0.0 < np.abs(diff[:, 0]).max() < 1e-3 and np.abs(diff[:, 1:]).max() == 0.0


if __name__ == "__main__":
    PAPER_REFERENCE.parent.mkdir(exist_ok=True)
    window = _paper_window(FeedSupportTruth(Scenario.load("paper"), default_config(), seed=3))
    with gzip.open(PAPER_REFERENCE, "wt") as fh:
        json.dump(window, fh, separators=(",", ":"))
    print(PAPER_REFERENCE, PAPER_REFERENCE.stat().st_size, "bytes")
