"""Sensors that misbehave as a whole, against one running service: modes degrade, then recover.

One ``feednav run`` and one static plant (the weather station on a pseudo-terminal behind a
symlink, so it can be unplugged). Each test starts from both bodies aided, breaks one thing
for a few seconds, and checks what was published on Zenoh meanwhile (every pose within the
requirement or in a mode that says it is not valid), the mode changes and their timing, the
counters in ``/health`` and ``/metrics``, and the recovery.

Bounds stated here (and in docs/operations.md, "Reliability and security"): an IMU that falls
silent turns its body's pose ``invalid`` within ``IMU_SILENT_BOUND_S`` of its last frame (the
service's watchdog: ``max(filter.imu_timeout_s, 2 / pose_rate, 0.2 s)`` plus one pose period);
GNSS silent for ``filter.gnss_timeout_s`` (1 s) -> ``ins_only`` within ``GNSS_SILENT_BOUND_S``,
back to ``gnss_ins`` within ``RECOVER_BOUND_S`` of the first fix.

The host clock: the service reads it for receive times only. A step of it shows as GNSS
time tags (the receivers keep true UTC) jumping against the host by the step: tags ahead of
their own receive time are refused (``refused_quality``), tags older than the latency
horizon are ``too_old``; either way the cabin coasts in ``ins_only`` until the clocks agree
again. The IMU's time is its counter, re-anchored to the host by ``adapters.kvh.SeqClock``
(which restarts and counts ``clock_resets`` when receive times jump consistently).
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
from tests.faults.plant import Plant, PtyPort

IMU_SILENT_BOUND_S = 0.5
GNSS_SILENT_BOUND_S = 1.8
RECOVER_BOUND_S = 3.0


@dataclass
class Rig:
    svc: ServiceProcess
    plant: Plant
    zenoh: PoseListener
    weather: PtyPort

    def aided(self, timeout: float = 30.0) -> None:
        wait_for(
            lambda: self.svc.mode("cabin") == "gnss_ins" and self.svc.mode("stewart") == "ts_ins",
            timeout,
            0.2,
            "both bodies aided",
        )

    def sensor(self, name: str) -> dict[str, Any]:
        return self.svc.sensor(name)

    def check_honest(self, since: float, bodies: tuple[str, ...] = ("cabin", "stewart")) -> None:
        for body in bodies:
            poses = self.zenoh.since(body, since)
            assert poses, body
            bad = fl.dishonest(poses, self.plant)
            assert not bad, bad[:5]

    def modes(self, body: str, since: float) -> list[tuple[float, str]]:
        """(receive time, mode) at each mode change of the published poses."""
        out: list[tuple[float, str]] = []
        for p in self.zenoh.since(body, since):
            if not out or out[-1][1] != p["mode"]:
                out.append((p["_rx"], p["mode"]))
        return out


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    tmp: Path = tmp_path_factory.mktemp("modes")
    port = PtyPort(tmp / "weather-tty")

    def sensors(ss: list[dict[str, Any]]) -> list[dict[str, Any]]:
        for s in ss:
            if s["name"] == "weather":
                s["transport"] = port.url
        return ss

    cfg = fault_config(tmp, sensors=sensors)
    with ServiceProcess(cfg, tmp) as svc:
        z = PoseListener(cfg.output.listen[0])
        plant = Plant(cfg, seed=2)
        plant.serial_writers["weather"] = port.write
        try:
            plant.start()
            r = Rig(svc, plant, z, port)
            r.aided(45.0)
            yield r
        finally:
            plant.stop()
            z.close()
            port.close()


def test_rtk_fixed_float_fixed(rig: Rig) -> None:
    rig.aided()
    before = rig.sensor("gnss2")
    t0 = time.time()
    for name in rig.plant.antenna_F:
        rig.plant.gnss_quality[name] = 5
    time.sleep(3.0)
    during = rig.sensor("gnss2")
    rig.plant.gnss_quality.clear()
    t1 = time.time()
    wait_for(lambda: rig.svc.mode("cabin") == "gnss_ins", RECOVER_BOUND_S, 0.1, "fixed again")
    time.sleep(1.0)
    # float_policy "downweight": the float fixes are used with a decimetre sigma
    assert during["used"] - before["used"] >= 40
    assert during["refused_quality"] == before["refused_quality"]
    rig.check_honest(t0)
    modes = {m for _, m in rig.modes("cabin", t0)}
    assert modes <= {"gnss_ins", "ins_only"}, modes
    last = rig.zenoh.last("cabin")
    assert last is not None and last["mode"] == "gnss_ins" and last["_rx"] > t1


def test_one_antenna_jumping_half_a_metre_is_gated(rig: Rig) -> None:
    rig.aided()
    before = {n: rig.sensor(n) for n in ("gnss3", "gnss4")}
    t0 = time.time()
    rig.plant.gnss_offset["gnss3"] = (0.5, 0.0, 0.0)
    time.sleep(2.5)
    rig.plant.gnss_offset.clear()
    time.sleep(0.5)
    after = {n: rig.sensor(n) for n in ("gnss3", "gnss4")}
    rejected = after["gnss3"]["rejected_outliers"] - before["gnss3"]["rejected_outliers"]
    assert 2.0 * 20 <= rejected <= 3.0 * 20 + 2, rejected
    # used: the 0.5 s after the jump plus what was in flight at each snapshot (the decoder
    # keeps the epoch before the newest open until a newer one completes: one more)
    assert after["gnss3"]["used"] - before["gnss3"]["used"] <= 0.5 * 20 + 3
    assert after["gnss4"]["rejected_outliers"] == before["gnss4"]["rejected_outliers"]
    assert after["gnss4"]["used"] - before["gnss4"]["used"] >= 2.5 * 20
    m = rig.svc.metrics()
    assert (
        metric(m, "feednav_sensor_rejected_outliers_total", sensor="gnss3")
        >= (after["gnss3"]["rejected_outliers"])
    )
    # the other five carry the cabin: it stays aided and accurate, no realignment
    assert {m for _, m in rig.modes("cabin", t0)} == {"gnss_ins"}
    rig.check_honest(t0)
    nav = rig.svc.navigator("cabin")
    assert nav is not None and nav["mode"] == "gnss_ins"


def test_gnss_silent_gives_ins_only_then_back(rig: Rig) -> None:
    rig.aided()
    names = set(rig.plant.antenna_F)
    t0 = time.time()
    rig.plant.silent.update(names)
    time.sleep(3.0)
    t_back = time.time()
    rig.plant.silent.difference_update(names)
    time.sleep(RECOVER_BOUND_S)
    changes = rig.modes("cabin", t0)
    assert [m for _, m in changes] == ["gnss_ins", "ins_only", "gnss_ins"], changes
    assert changes[1][0] - t0 <= GNSS_SILENT_BOUND_S
    assert changes[2][0] - t_back <= RECOVER_BOUND_S
    rig.check_honest(t0)
    s = rig.sensor("gnss1")
    assert s["ok"] and s["bad_frames"] == {}


@pytest.mark.parametrize("step_s", [1.0, -1.0])
def test_host_clock_step_against_gnss_time(rig: Rig, step_s: float) -> None:
    rig.aided()
    before = rig.sensor("gnss1")
    t0 = time.time()
    rig.plant.gnss_tag_shift_s = step_s
    time.sleep(2.5)
    rig.plant.gnss_tag_shift_s = 0.0
    t_back = time.time()
    time.sleep(RECOVER_BOUND_S)
    after = rig.sensor("gnss1")
    # tags 1 s after their receive time are impossible (refused); 1 s old ones are too old
    key = "refused_quality" if step_s > 0 else "too_old"
    assert after[key] - before[key] >= 2.0 * 20, (key, before, after)
    changes = rig.modes("cabin", t0)
    assert [m for _, m in changes] == ["gnss_ins", "ins_only", "gnss_ins"], changes
    assert changes[1][0] - t0 <= GNSS_SILENT_BOUND_S
    assert changes[2][0] - t_back <= RECOVER_BOUND_S
    rig.check_honest(t0)


def test_total_station_on_the_wrong_prism(rig: Rig) -> None:
    rig.aided()
    before = rig.sensor("ts5")
    t0 = time.time()
    rig.plant.behaviour["ts5"].prism = "p3"  # ts5 should track p2
    time.sleep(4.0)
    after = rig.sensor("ts5")
    rig.plant.behaviour["ts5"].prism = None
    rejected = after["rejected_outliers"] - before["rejected_outliers"]
    assert rejected >= 10, (before, after)
    # refused by the gate (one reply may have been on its way; a filter widened after a run
    # of rejections on a starved machine may let one more through: the pose check decides)
    assert after["used"] - before["used"] <= max(1, rejected // 5), (before, after)
    assert {m for _, m in rig.modes("stewart", t0)} == {"ts_ins"}
    rig.check_honest(t0)


def test_tcp_total_station_drops_the_connection(rig: Rig) -> None:
    rig.aided()
    before = rig.sensor("ts2")
    t0 = time.time()
    rig.plant.behaviour["ts2"].drop_after = 1
    wait_for(
        lambda: rig.sensor("ts2")["reconnects"] > before["reconnects"], 5.0, 0.1, "ts2 reconnected"
    )
    wait_for(lambda: rig.sensor("ts2")["used"] > before["used"] + 5, 5.0, 0.1, "ts2 used again")
    after = rig.sensor("ts2")
    assert after["connected"] and after["bad_frames"] == {}
    assert rig.plant.behaviour["ts2"].stats["dropped_connection"] == 1
    assert metric(rig.svc.metrics(), "feednav_sensor_reconnects_total", sensor="ts2") >= 1
    assert {m for _, m in rig.modes("stewart", t0)} == {"ts_ins"}
    rig.check_honest(t0)


def test_serial_device_disappears_and_comes_back(rig: Rig) -> None:
    rig.aided()
    before = rig.sensor("weather")
    assert before["connected"] and before["frames"] > 0
    t0 = time.time()
    rig.weather.unplug()
    down = wait_for(
        lambda: (s := rig.sensor("weather"))["connected"] is False and s,
        5.0,
        0.1,
        "weather link down",
    )
    assert down["state"] in ("backoff", "connecting")
    time.sleep(1.5)
    rig.weather.plug()
    up = wait_for(
        lambda: (
            (s := rig.sensor("weather"))["connected"] and s["frames"] > before["frames"] + 1 and s
        ),
        15.0,
        0.2,
        "weather link back with data",
    )
    assert up["reconnects"] >= before["reconnects"] + 1
    assert up["bad_frames"] == {}
    # the frames sent while unplugged went nowhere; every frame after the replug arrived
    assert {m for _, m in rig.modes("stewart", t0)} == {"ts_ins"}
    rig.check_honest(t0)


def test_udp_imu_floods_at_ten_times_its_rate(rig: Rig) -> None:
    rig.aided()
    name = "imu_stewart"
    s0a = rig.plant.sent[name]  # the plant's count bracketing each snapshot of the service
    before = rig.sensor(name)
    s0b = sent0 = rig.plant.sent[name]
    t0 = time.time()
    rig.plant.rate_factor[name] = 10.0
    time.sleep(2.0)
    rig.plant.rate_factor.pop(name)
    flood = rig.plant.sent[name] - sent0
    time.sleep(1.5)
    s1a = rig.plant.sent[name]
    after = rig.sensor(name)
    s1b = rig.plant.sent[name]
    over = after["bad_frames"].get("over_rate", 0) - before["bad_frames"].get("over_rate", 0)
    got = after["frames"] - before["frames"]
    assert flood > 10 * 200  # it did flood
    # every frame accounted: accepted + refused as over the rate = sent, within the plant's
    # counts read just before and just after each of the service's snapshots (and the few
    # frames that may still sit in the socket when a snapshot is taken)
    backlog = 4
    assert s1a - s0b - backlog <= got + over <= s1b - s0a + backlog, (
        got,
        over,
        s1a - s0b,
        s1b - s0a,
    )
    assert not set(after["bad_frames"]) - {"over_rate"}, after["bad_frames"]
    # at most the allowed 1.1 x rate (plus the bucket) got through during the flood
    assert over >= flood - (1.1 * 200 * 2.0 + 100 + 1.5 * 200), (over, flood)
    # the bucket lets half a second of frames through at the start of the flood: the IMU's
    # clock runs that far ahead until it re-anchors, and its estimates stop meanwhile, so
    # the pose may be published invalid for a moment (honest); aided before and after
    changes = rig.modes("stewart", t0)
    h = rig.svc.health()
    modes = [p["mode"] for p in rig.zenoh.since("stewart", t0)]
    assert {m for _, m in changes} <= {"ts_ins", "invalid"}, changes
    assert modes[-1] == "ts_ins" and modes.count("ts_ins") >= 0.8 * len(modes)
    rig.check_honest(t0)
    assert h["fusion"]["dropped"] == {}


@pytest.mark.parametrize("name,body", [("imu_cabin", "cabin"), ("imu_stewart", "stewart")])
def test_imu_silent_gives_invalid_then_recovers(rig: Rig, name: str, body: str) -> None:
    rig.aided()
    t0 = time.time()
    rig.plant.silent.add(name)
    t_silent = time.time()
    time.sleep(1.5)
    code, pose = rig.svc.pose(body)
    assert code == 503 and pose is not None and pose["mode"] == "invalid"
    rig.plant.silent.discard(name)
    wait_for(
        lambda: rig.svc.mode("cabin") == "gnss_ins" and rig.svc.mode("stewart") == "ts_ins",
        30.0,
        0.2,
        "aided again",
    )
    # /health has the navigator's mode as it changes; the subscriber has it with the next
    # pose on the 20 ms grid, through Zenoh: wait for that too before reading the changes
    wait_for(lambda: rig.modes(body, t_silent)[-1][1] in fl.VALID_MODES, 5.0, 0.05, "a valid pose")
    changes = rig.modes(body, t0 - 0.5)
    ctx = [(round(p["_rx"] - t_silent, 3), p["mode"]) for p in rig.zenoh.since(body, t0 - 0.2)][:30]
    assert changes[0][1] in fl.VALID_MODES and changes[1][1] == "invalid", (changes, ctx)
    assert changes[1][0] - t_silent <= IMU_SILENT_BOUND_S, changes
    # invalid (or re-aligning) until it is aided again: never a stale pose in a valid mode
    after = [m for _, m in changes[1:]]
    assert after[-1] in fl.VALID_MODES, (changes, ctx)
    assert rig.svc.health()["fusion"]["watchdog_publications"] > 0
    rig.check_honest(t0)


def test_weather_station_reading_wrong_pressure(rig: Rig) -> None:
    rig.aided()
    t0 = time.time()
    rig.plant.weather = (15.0, 790.0, 60.0)  # the instruments still see 890 hPa
    try:
        time.sleep(8.0)
    finally:
        rig.plant.weather = (15.0, 890.0, 60.0)
    rig.check_honest(t0, bodies=("stewart",))
    # the wrong barometer is refused and counted, not folded into every distance
    weather = next(s for s in rig.svc.health()["sensors"] if s["name"] == "weather")
    assert weather["refused_quality"] > 0
