"""Bad bytes on every link at once, against one running service (``feednav run``).

The plant streams the whole reference layout; once both bodies are aligned, every sensor
gets its own fault for a few seconds, all at the same time: garbage between frames, frames
split at every byte boundary, bad CRCs and NMEA checksums, truncated and oversized lines,
NaN/inf and out-of-range values, wrong talkers, GeoCOM error codes, late and foreign TrIds,
garbage lines and bad CRCs from the instruments. Then the plant falls silent and each test
checks one sensor: ``/health`` and ``/metrics`` count exactly the frames that were broken,
by reason, and every good frame that was sent (nothing else lost); and both bodies kept
publishing poses within the requirement (the plant's truth is known exactly) in their
aided modes throughout.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from tests.faults import faultlib as fl
from tests.faults.harness import PoseListener, ServiceProcess, fault_config, metric, wait_for
from tests.faults.plant import Plant, StationBehaviour

FAULT_WINDOW_S = 6.0


@dataclass
class Run:
    svc: ServiceProcess
    plant: Plant
    inj: dict[str, Any]
    health: dict[str, Any]
    sensors: dict[str, dict[str, Any]]
    metrics: dict[Any, float]
    poses: dict[str, list[dict[str, Any]]]
    behaviour: dict[str, StationBehaviour]


def _crc_on_ts5(sensors: list[dict[str, Any]]) -> list[dict[str, Any]]:
    for s in sensors:
        if s["name"] == "ts5":
            s["crc"] = True
    return sensors


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Run]:
    tmp: Path = tmp_path_factory.mktemp("bytes")
    cfg = fault_config(tmp, sensors=_crc_on_ts5)
    inj: dict[str, Any] = {
        "imu_cabin": fl.Injector(
            [
                ("garbage", fl.kvh_garbage),
                ("crc", fl.kvh_bad_crc),
                ("nan", fl.kvh_nan),
                ("nan_inf", fl.kvh_inf),
                ("gyro_range", fl.kvh_gyro_range),
                ("accel_range", fl.kvh_accel_range),
            ],
            every=7,
            budget=60,
        ),
        "imu_stewart": fl.Splitter(),
        "gnss1": fl.NmeaInjector(
            [("garbage", fl.nmea_garbage_line), ("garbage", fl.nmea_garbage_prefix)],
            every=2,
            budget=40,
            gga=False,
        ),
        "gnss2": fl.NmeaInjector([("checksum", fl.nmea_bad_checksum)], every=3, budget=20),
        "gnss3": fl.NmeaInjector(
            [("no_checksum", fl.nmea_truncated), ("oversize", fl.nmea_oversized)],
            every=3,
            budget=20,
        ),
        "gnss4": fl.NmeaInjector(
            [("talker", fl.nmea_talker)], every=2, budget=15, gga=False, epochs=True
        ),
        "gnss5": fl.NmeaInjector(
            [("nan", fl.nmea_nan_lat), ("inf", fl.nmea_inf_alt), ("range", fl.nmea_lat_range)],
            every=3,
            budget=21,
        ),
        "gnss6": fl.Splitter(),
    }
    behaviour = {
        "ts1": StationBehaviour(),
        "ts2": StationBehaviour(),
        "ts3": StationBehaviour(),
        "ts4": StationBehaviour(),
        "ts5": StationBehaviour(),
        "ts6": StationBehaviour(),
    }
    with ServiceProcess(cfg, tmp) as svc:
        listener = PoseListener(cfg.output.listen[0])
        plant = Plant(cfg, seed=1)
        plant.behaviour.update(behaviour)
        plant.mutate.update(inj)
        try:
            plant.start()
            wait_for(
                lambda: svc.mode("cabin") == "gnss_ins" and svc.mode("stewart") == "ts_ins",
                40.0,
                0.25,
                "both bodies aided",
            )
            time.sleep(1.0)
            t0 = time.time()
            for i in inj.values():
                i.armed = True
            behaviour["ts1"].error_rc, behaviour["ts1"].error_every = 1285, 3
            behaviour["ts2"].out_of_order = True
            behaviour["ts3"].wrong_trid = True
            behaviour["ts4"].garbage = True
            behaviour["ts5"].bad_crc = True
            time.sleep(FAULT_WINDOW_S)
            for b in behaviour.values():
                b.error_rc = None
                b.out_of_order = b.wrong_trid = b.garbage = b.bad_crc = False
            for i in inj.values():
                i.armed = False
            time.sleep(1.0)
            poses = {b: listener.since(b, t0) for b in ("cabin", "stewart")}
            plant.silent.update(s.name for s in cfg.sensors)
            time.sleep(0.8)
            health = svc.health()
            metrics = svc.metrics()
        finally:
            plant.stop()
            listener.close()
        yield Run(
            svc,
            plant,
            inj,
            health,
            {s["name"]: s for s in health["sensors"]},
            metrics,
            poses,
            behaviour,
        )


def _check_accounts(
    r: Run, name: str, dropped: dict[str, int], replaced: int, flagged: dict[str, int] | None = None
) -> None:
    s = r.sensors[name]
    assert s["bad_frames"] == dropped, (name, s["bad_frames"])
    assert s["frames"] == r.plant.sent[name] - replaced, (name, s["frames"], r.plant.sent[name])
    if flagged is not None:
        assert s["flagged"] == flagged, (name, s["flagged"])
    for reason, n in dropped.items():
        assert fl_metric(r, "feednav_sensor_bad_frames_total", sensor=name, reason=reason) == n
    assert fl_metric(r, "feednav_sensor_frames_total", sensor=name) == s["frames"]
    assert s["connected"] and s["reconnects"] == 0


def fl_metric(r: Run, name: str, **labels: str) -> float:
    return metric(r.metrics, name, **labels)


def test_poses_stayed_aided_and_accurate_through_the_faults(run: Run) -> None:
    for body, mode in (("cabin", "gnss_ins"), ("stewart", "ts_ins")):
        poses = run.poses[body]
        # 50 Hz for 7 s, allowing for a scheduling hiccup on a shared machine
        assert len(poses) > 0.8 * 50 * (FAULT_WINDOW_S + 1.0), (body, len(poses))
        modes = {p["mode"] for p in poses}
        assert modes == {mode}, (body, modes)
        seqs = [p["seq"] for p in poses]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "a published pose was lost"
        bad = fl.dishonest(poses, run.plant)
        assert not bad, bad[:5]
    assert run.health["fusion"]["navigator_errors"] == {}
    assert run.health["fusion"]["dropped"] == {}


def test_kvh_garbage_crc_nan_inf_out_of_range(run: Run) -> None:
    inj = run.inj["imu_cabin"]
    c = inj.counts
    assert sum(c.values()) == 60
    dropped = {
        "garbage": c["garbage"],
        "crc": c["crc"],
        "nan": c["nan"] + c["nan_inf"],
        "gyro_range": c["gyro_range"],
        "accel_range": c["accel_range"],
    }
    # a frame lost to its CRC is a gap in the sequence, bridged by an interpolated sample
    # (its neighbours are good: one bad frame in every 7)
    flagged = {"gap": c["crc"], "missing_frames": c["crc"], "bridged": c["crc"]}
    _check_accounts(run, "imu_cabin", dropped, inj.replaced, flagged)
    assert (
        fl_metric(run, "feednav_sensor_flagged_total", sensor="imu_cabin", reason="gap") == c["crc"]
    )


def test_kvh_frames_split_at_every_byte_boundary(run: Run) -> None:
    sp = run.inj["imu_stewart"]
    assert sp.covered() == {b"\xfe\x81\xff\x55": True}
    _check_accounts(run, "imu_stewart", {}, 0, {})


def test_nmea_garbage_between_sentences(run: Run) -> None:
    inj = run.inj["gnss1"]
    assert inj.counts["garbage"] == 40
    _check_accounts(run, "gnss1", {"garbage": 40}, 0)


def test_nmea_bad_checksums(run: Run) -> None:
    inj = run.inj["gnss2"]
    n = inj.counts["checksum"]
    # the epoch whose GGA was refused is refused whole (its GST and RMC carry no position)
    _check_accounts(run, "gnss2", {"checksum": n, "no_gga": n}, inj.replaced)


def test_nmea_truncated_and_oversized_lines(run: Run) -> None:
    inj = run.inj["gnss3"]
    c = inj.counts
    assert c["no_checksum"] == c["oversize"] == 10
    _check_accounts(run, "gnss3", {"no_checksum": 10, "no_gga": 10, "oversize": 10}, inj.replaced)


def test_nmea_wrong_talker(run: Run) -> None:
    inj = run.inj["gnss4"]
    _check_accounts(run, "gnss4", {"talker": 45}, inj.replaced)


def test_nmea_nan_inf_and_out_of_range_values(run: Run) -> None:
    inj = run.inj["gnss5"]
    assert inj.counts == {"nan": 7, "inf": 7, "range": 7}
    _check_accounts(run, "gnss5", {"malformed": 21, "no_gga": 21}, inj.replaced)


def test_nmea_split_at_every_byte_boundary(run: Run) -> None:
    sp = run.inj["gnss6"]
    assert sp.covered() == {b"$GNGGA": True, b"$GNGST": True, b"$GNRMC": True}
    _check_accounts(run, "gnss6", {}, 0, {})


def _ts(run: Run, name: str) -> dict[str, Any]:
    s = run.sensors[name]
    assert s["connected"], s
    assert s["used"] > 0, s
    return s


def test_geocom_error_codes(run: Run) -> None:
    b = run.behaviour["ts1"]
    s = _ts(run, "ts1")
    n = b.stats["rc_1285"]
    assert n >= 3
    assert s["bad_frames"] == {}
    assert s["flagged"].get("rc_1285") == n
    assert fl_metric(run, "feednav_sensor_flagged_total", sensor="ts1", reason="rc_1285") == n


@pytest.mark.parametrize(
    ("station", "fault", "least", "reason"),
    [
        ("ts2", "out_of_order", 3, "late"),  # replies out of order
        ("ts3", "wrong_trid", 3, "mismatched"),  # replies with a wrong TrId
        ("ts4", "garbage", 3, "garbage"),  # garbage lines
        ("ts5", "bad_crc", 1, "crc"),  # bad CRCs
    ],
)
def test_geocom_bad_replies(run: Run, station: str, fault: str, least: int, reason: str) -> None:
    """Each bad reply the instrument sent is one bad frame of its reason, and nothing else."""
    b = run.behaviour[station]
    s = _ts(run, station)
    assert b.stats[fault] >= least
    assert s["bad_frames"] == {reason: b.stats[fault]}


def test_untouched_sensors_lost_nothing(run: Run) -> None:
    s = _ts(run, "ts6")
    assert s["bad_frames"] == {} and s["flagged"] == {}
    for name in ("weather", "actuators"):
        _check_accounts(run, name, {}, 0)
