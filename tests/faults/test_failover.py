"""No single point of failure, with real processes on loopback (issue 15).

A static plant; a Zenoh router (a real router session, in this process: it can be stopped
and started again on its port); ``feednav gateway`` reading the plant; two fusion instances
``feednav run --via-gateway --role primary`` and ``--role standby`` (Zenoh clients of the
router, lease 100 ms); an outside subscriber (a client of the router) that keeps every pose
with its receive time; and a watcher polling both instances' ``/health``.

The tests run in order on one rig:

1. the gateway is killed and restarted, then the router is stopped for 5 s: the instances say
   so (their sensors lose the gateway, the bodies go ``invalid`` as soon as the IMU is gone:
   the IMU comes through the same gateway, so there is nothing to coast on and no
   ``ins_only`` phase), publish nothing wrong, and recover by themselves;
2. ``kill -9`` the primary: the standby publishes; the subscriber's wait for it and the
   position step across the handover are measured (bounds: 200 ms, 1 mm), and no pose is
   lost (the new publisher puts at once the poses the old one did not);
3. the old primary restarted: it waits as the standby, and no pose of it reaches the
   subscriber;
4. the publisher frozen (SIGSTOP: alive, silent, as behind a cut cable): its lease runs out,
   the standby takes over; thawed, it finds the seat taken and never publishes beside it;
5. the standby stopped: nothing changes for the subscriber;
6. the captures: the instance decoded the gateway's records, in order; its replay gives the
   poses the subscriber got from it, and the gateway's capture replays to the same poses.

Figures are printed (``-s``) and written to ``failover-figures.json`` in the test's tmp dir.
"""

from __future__ import annotations

import itertools
import json
import math
import random
import signal
import statistics
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import pytest
import zenoh

from api_schema.config import FeedNavConfig
from service.capture import CaptureReader
from service.failover import SETTLE_S
from service.replay import replay_capture
from tests.faults import faultlib as fl
from tests.faults.harness import ServiceProcess, fault_config, wait_for
from tests.faults.plant import Plant
from tests.service.netutil import free_port

pytestmark = pytest.mark.slow

HANDOVER_GAP_S = 0.2
HANDOVER_STEP_M = 0.001
LEASE_MS = 100
RETRY = "{period_init_ms: 100, period_max_ms: 500, period_increase_factor: 2}"
BODIES = ("cabin", "stewart")
STABLE_S = 2.5  # the longest look back before a fault (``_handover``: 2 s)


def _conf(mode: str, **kv: Any) -> zenoh.Config:
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    c.insert_json5("scouting/multicast/enabled", "false")
    for k, v in kv.items():
        c.insert_json5(k, v if isinstance(v, str) else json.dumps(v))
    return c


class Router:
    """A Zenoh router session in this process, on a fixed endpoint, restartable."""

    def __init__(self, endpoint: str) -> None:
        self.endpoint = endpoint
        self.session: zenoh.Session | None = None

    def start(self) -> Router:
        conf = _conf("router", **{"listen/endpoints": [self.endpoint]})
        # as deploy/zenoh-router.json5: a loaded host's router thread late by a few ms must
        # not drop the gateway's raw chunks (Zenoh's default waits 1 ms)
        conf.insert_json5(
            "transport/link/tx/queue/congestion_control/drop/wait_before_drop", "50000"
        )
        for prio in ("data_high", "data"):
            conf.insert_json5(f"transport/link/tx/queue/size/{prio}", "16")
        deadline = time.monotonic() + 10.0
        while True:
            try:
                self.session = zenoh.open(conf)
                return self
            except Exception:  # the port a moment after the last close
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)

    def stop(self) -> None:
        if self.session is not None:
            self.session.close()  # type: ignore[no-untyped-call]
            self.session = None


class Subscriber:
    """The outside controller: a client of the router keeping every pose it receives."""

    def __init__(self, endpoint: str) -> None:
        conf = _conf("client", **{"connect/endpoints": [endpoint], "connect/retry": RETRY})
        self.session = zenoh.open(conf)
        self.lock = threading.Lock()
        self.poses: dict[str, list[dict[str, Any]]] = {b: [] for b in BODIES}
        self.subs = [
            self.session.declare_subscriber(f"fast/feed/{b}/pose", self._cb(b)) for b in BODIES
        ]

    def _cb(self, body: str) -> Callable[[zenoh.Sample], None]:
        def cb(sample: zenoh.Sample) -> None:
            d = json.loads(sample.payload.to_bytes())
            d["_rx"] = time.time()
            with self.lock:
                self.poses[body].append(d)

        return cb

    def between(self, body: str, t0: float, t1: float = math.inf) -> list[dict[str, Any]]:
        with self.lock:
            return [p for p in self.poses[body] if t0 <= p["_rx"] < t1]

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()  # type: ignore[no-untyped-call]
        self.session.close()  # type: ignore[no-untyped-call]


class Watcher:
    """Both instances' /health every 0.1 s: (time, instance, body, mode, publishing)."""

    def __init__(self, procs: dict[str, ServiceProcess]) -> None:
        self.procs = procs
        self.rows: list[tuple[float, str, str, str, bool]] = []
        self.sensors_up: list[tuple[float, str, bool]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        clients = {n: httpx.Client(base_url=p.url, timeout=0.5) for n, p in self.procs.items()}
        while not self._stop.is_set():
            for name, c in clients.items():
                proc = self.procs[name].proc
                if proc is None or proc.poll() is not None:
                    continue
                try:
                    h = c.get("/health").json()
                except (httpx.HTTPError, ValueError):
                    continue
                now = time.time()
                for n in h["navigators"]:
                    self.rows.append((now, name, n["body"], n["mode"], h["publishing"]))
                imu = next(s for s in h["sensors"] if s["name"] == "imu_cabin")
                self.sensors_up.append((now, name, bool(imu["connected"])))
            time.sleep(0.1)
        for c in clients.values():
            c.close()

    def modes(self, name: str, body: str, t0: float) -> list[tuple[float, str]]:
        """(time, mode) at each change of the instance's navigator mode since ``t0``."""
        out: list[tuple[float, str]] = []
        for t, n, b, m, _ in list(self.rows):
            if n == name and b == body and t >= t0 and (not out or out[-1][1] != m):
                out.append((t, m))
        return out

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5.0)


@dataclass
class Rig:
    tmp: Path
    router: Router
    plant: Plant
    gateway: ServiceProcess
    inst: dict[str, ServiceProcess]
    sub: Subscriber
    watch: Watcher
    cfgs: dict[str, FeedNavConfig]
    figures: dict[str, Any] = field(default_factory=dict)

    def aided(self, name: str, timeout: float) -> None:
        p = self.inst[name]
        wait_for(
            lambda: p.mode("cabin") == "gnss_ins" and p.mode("stewart") == "ts_ins",
            timeout,
            0.2,
            f"{name}: both bodies aided",
        )

    def publisher(self, body: str = "cabin", since: float | None = None) -> set[str]:
        t0 = time.time() - 0.5 if since is None else since
        return {p.get("instance", "?") for p in self.sub.between(body, t0)}

    def active(self) -> tuple[str, str]:
        """(the publishing instance's key, the other's): "a" or "b". On a host loaded past
        its cores the 100 ms lease may run out by itself and hand the seat over, one
        publisher after the other (``test_one_publisher_at_a_time`` holds that): the seat
        is read once the last ``STABLE_S`` (the tests' windows before a fault) have had a
        single publisher."""
        names = {self.cfgs[k].output.instance: k for k in ("a", "b")}
        wait_for(
            lambda: len(self.publisher(since=time.time() - STABLE_S)) == 1,
            10.0,
            0.05,
            f"a single publisher for {STABLE_S} s",
        )
        pub = self.publisher(since=time.time() - STABLE_S)
        assert len(pub) == 1 and pub <= set(names), pub
        k = names[pub.pop()]
        return k, "b" if k == "a" else "a"

    def save(self) -> None:
        (self.tmp / "failover-figures.json").write_text(json.dumps(self.figures, indent=2))
        print("\nfailover figures:", json.dumps(self.figures, indent=1), flush=True)


def _variant(base: FeedNavConfig, tmp: Path, name: str, endpoint: str, **out: Any) -> Any:
    raw = base.model_dump(mode="python")
    raw["output"].update({"mode": "client", "listen": [], "connect": [endpoint], "instance": name})
    raw["output"].update(out)
    raw["rest"]["port"] = free_port()
    raw["capture"]["directory"] = str(tmp / name / "captures")
    return FeedNavConfig.model_validate(raw)


def _start_all(procs: list[ServiceProcess], timeout: float) -> None:
    """Start the processes side by side (each waits for its own readiness)."""
    errors: list[BaseException] = []

    def go(p: ServiceProcess) -> None:
        try:
            p.start(timeout)
        except BaseException as err:  # reported below
            errors.append(err)

    threads = [threading.Thread(target=go, args=(p,)) for p in procs]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]


def instance(cfg: FeedNavConfig, tmp: Path, role: str) -> ServiceProcess:
    name = cfg.output.instance
    args = ("--role", role, "--via-gateway")
    return ServiceProcess(cfg, tmp / name, extra_args=args)


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    tmp = tmp_path_factory.mktemp("failover")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    # a shorter alignment than the fault suite's (the plant is still): the rig aligns three times
    base = fault_config(tmp, filter={"coarse_align_s": 2.0, "fine_align_s": 3.0})
    suffix = random.randrange(1 << 20)
    cfgs = {
        "gw": _variant(base, tmp, f"gw-{suffix}", endpoint),
        "a": _variant(base, tmp, f"fn-a-{suffix}", endpoint, lease_ms=LEASE_MS),
        "b": _variant(base, tmp, f"fn-b-{suffix}", endpoint, lease_ms=LEASE_MS),
    }
    router = Router(endpoint).start()
    inst = {"a": instance(cfgs["a"], tmp, "primary"), "b": instance(cfgs["b"], tmp, "standby")}
    gateway = ServiceProcess(cfgs["gw"], tmp / "gw", command="gateway")
    plant = Plant(base, seed=4)
    sub = Subscriber(endpoint)
    watch: Watcher | None = None
    try:
        # the instances first, so that they get every chunk the gateway captures
        _start_all(list(inst.values()), 60.0)
        plant.start()
        gateway.start(30.0)
        watch = Watcher(inst)
        r = Rig(tmp, router, plant, gateway, inst, sub, watch, cfgs)
        r.aided("a", 60.0)
        r.aided("b", 10.0)
        yield r
    finally:
        if watch is not None:
            watch.stop()
        for p in (*inst.values(), gateway):
            p.stop()
        plant.stop()
        sub.close()
        router.stop()


def _outage(rig: Rig, what: str, down: Callable[[], object], up: Callable[[], object]) -> None:
    """Take something down for a while, then check the instances' honesty and recovery."""
    a = rig.inst["a"]
    t0 = time.time()
    down()
    t_down = time.time()
    wait_for(
        lambda: a.mode("cabin") == "invalid" and a.mode("stewart") == "invalid",
        5.0,
        0.05,
        f"{what}: both bodies invalid",
    )
    t_invalid = time.time()
    assert not a.sensor("imu_cabin")["connected"]  # no gateway seen
    hold = 5.0 if what == "router" else 1.0
    time.sleep(max(0.0, t_down + hold - time.time()))
    t_up_call = time.time()
    up()
    t_up = time.time()
    for name in ("a", "b"):
        rig.aided(name, 45.0)
    t_aided = time.time()
    time.sleep(1.0)
    fig: dict[str, Any] = {
        "down_s": round(t_up_call - t_down, 2),
        "invalid_after_s": round(t_invalid - t_down, 2),
        "back_up_took_s": round(t_up - t_up_call, 2),
        "aided_after_up_s": round(t_aided - t_up, 2),
    }
    for name in ("a", "b"):
        for body in BODIES:
            fig[f"{name}.{body}.modes"] = [
                (round(t - t_down, 2), m) for t, m in rig.watch.modes(name, body, t0)
            ]
    rig.figures[what] = fig
    for body in BODIES:
        # what reached the subscriber meanwhile: accurate, or saying it is not
        poses = rig.sub.between(body, t0)
        bad = fl.dishonest(poses, rig.plant)
        assert not bad, bad[:5]
        modes = {m for _, m in rig.watch.modes("a", body, t0)}
        assert "invalid" in modes, (what, body, modes)
    # one publisher again
    wait_for(lambda: len(rig.publisher()) == 1, 5.0, 0.1, "one publisher")
    rig.figures[what]["publisher_after"] = sorted(rig.publisher())


def test_gateway_restart_and_router_outage(rig: Rig) -> None:
    gw = rig.gateway
    _outage(rig, "gateway", gw.kill9, lambda: gw.start(30.0))
    h = rig.inst["a"].sensor("imu_cabin")
    assert h["connected"] and h["reconnects"] >= 1  # a new gateway seen (its counter from 0)
    _outage(rig, "router", rig.router.stop, rig.router.start)
    rig.save()


def _handover(rig: Rig, body: str, t_kill: float, old: str, new: str) -> dict[str, Any]:
    poses = rig.sub.between(body, t_kill - 2.0, t_kill + 3.0)
    assert poses, body
    names = [p.get("instance") for p in poses]
    i = max(k for k, n in enumerate(names) if n == old)
    assert names[i + 1 :] and all(n == new for n in names[i + 1 :]), names
    assert all(n == old for n in names[:i]), "one publisher at a time"
    last, first = poses[i], poses[i + 1]
    rx = [p["_rx"] for p in poses]
    gaps = [y - x for x, y in itertools.pairwise(rx)]
    t_gaps = [y["t"] - x["t"] for x, y in itertools.pairwise(poses)]
    # the same measure over the seconds before, one publisher throughout: what this host's
    # load alone does to the gaps a subscriber sees
    before = [p["_rx"] for p in rig.sub.between(body, t_kill - 7.0, t_kill - 2.0)]
    # each publisher's own lag (receive time less pose time, median) before and after: on a
    # host loaded past its cores an instance's fusion falls behind by itself
    age_old = statistics.median(p["_rx"] - p["t"] for p in poses[:i] if p["_rx"] < t_kill)
    steady = [p for p in poses[i + 1 :] if p["_rx"] > t_kill + 1.0]
    age_new = statistics.median(p["_rx"] - p["t"] for p in steady) if steady else age_old
    window = [
        (round(p["_rx"] - t_kill, 4), round(p["t"] - t_kill, 4), p.get("instance"), p["seq"])
        for p in poses
    ]
    (rig.tmp / f"kill-window-{body}.json").write_text(json.dumps(window))
    d = [first["position"][k] - last["position"][k] for k in "xyz"]
    step = math.sqrt(sum(x * x for x in d))
    # the step against the motion between neighbours of the same publisher (the plant is still)
    same = [
        math.dist([p["position"][k] for k in "xyz"], [q["position"][k] for k in "xyz"])
        for p, q in itertools.pairwise(poses[:i])
    ]
    return {
        "gap_rx_s": round(first["_rx"] - last["_rx"], 4),
        "gap_t_s": round(first["t"] - last["t"], 4),
        "max_gap_rx_s": round(max(gaps), 4),
        "max_gap_t_s": round(max(t_gaps), 4),
        "max_gap_rx_before_s": round(max(y - x for x, y in itertools.pairwise(before)), 4),
        "killed_to_first_new_s": round(first["_rx"] - t_kill, 4),
        "pose_age_old_s": round(age_old, 4),
        "pose_age_new_s": round(age_new, 4),
        "new_lags_behind_old_s": round(max(0.0, age_new - age_old), 4),
        "step_m": step,
        "sigma_m": max(last["sigma_position"].values()),
        "step_same_publisher_max_m": max(same) if same else None,
        "seq": (last["seq"], first["seq"]),
        "modes": (last["mode"], first["mode"]),
    }


def test_kill_9_primary_standby_takes_over(rig: Rig) -> None:
    ka, kb = rig.active()  # the primary, unless the router's return gave the seat to b
    a, b = rig.cfgs[ka].output.instance, rig.cfgs[kb].output.instance
    rig.figures["killed"] = a
    t_kill = time.time()
    rig.inst[ka].kill9()
    wait_for(lambda: rig.publisher(since=t_kill) >= {b}, 3.0, 0.05, "the standby publishes")
    time.sleep(2.0)
    fig: dict[str, Any] = {body: _handover(rig, body, t_kill, a, b) for body in BODIES}
    rig.figures["kill_9"] = fig
    h = rig.inst[kb].health()
    fig["new_publisher_failover"] = h["failover"]
    # where the time went: the killed process's token gone (the router saw its link close, or
    # its lease run out), the new publisher's claim (after the confirmation), its first pose
    ev = [(e["t"], e["what"]) for e in h["failover"]["events"] if e["t"] >= t_kill - 1.0]
    gone = next((t for t, w in ev if w.startswith(f"{a} ") and "gone" in w), None)
    claim = next((t for t, w in ev if "(takeover)" in w), None)
    if gone is not None and claim is not None:
        fig["token_gone_after_kill_s"] = round(gone - t_kill, 4)
        fig["claim_after_token_gone_s"] = round(claim - gone, 4)
    rig.save()
    assert h["publishing"] and h["failover"]["state"] == "active"
    for body in BODIES:
        # the subscriber's wait from the kill to the new publisher's first pose, and no pose
        # lost across the handover (the poses' own times); the receive gap from the old
        # publisher's last pose and the window's largest gaps (which a loaded host's stalls
        # before the kill enter) are reported beside them
        # (plus what the new publisher lags behind the old one by itself: nothing on a host
        # with cores to spare; on one loaded past them, whatever the load makes it)
        lag = fig[body]["new_lags_behind_old_s"]
        assert fig[body]["killed_to_first_new_s"] <= HANDOVER_GAP_S + lag, fig
        assert 0.0 < fig[body]["gap_t_s"] <= HANDOVER_GAP_S, fig
        assert fig[body]["step_m"] <= HANDOVER_STEP_M, fig
        assert fig[body]["modes"][1] in fl.VALID_MODES, fig


def test_restarted_instance_waits_as_the_standby(rig: Rig) -> None:
    killed = rig.figures["killed"]
    ka = next(k for k in ("a", "b") if rig.cfgs[k].output.instance == killed)
    kb = "b" if ka == "a" else "a"
    b = rig.cfgs[kb].output.instance
    pa = instance(rig.cfgs[ka], rig.tmp / f"{ka}2", "primary" if ka == "a" else "standby")
    t0 = time.time()
    pa.start(60.0)
    rig.inst[ka].stop()  # the killed one's log and HTTP client
    rig.inst[ka] = pa
    wait_for(lambda: pa.health()["failover"].get("connected"), 10.0, 0.1, "restarted: connected")
    h0 = pa.health()
    time.sleep(SETTLE_S[h0["role"]] + 0.7)  # well past its settle time
    h = pa.health()
    assert not h["publishing"] and h["failover"]["state"] == "standby", h["failover"]
    assert h["failover"]["publisher"]["instance"] == b
    for body in BODIES:
        got = {p.get("instance") for p in rig.sub.between(body, t0)}
        assert got == {b}, got  # never two publishers: none of the restarted one's


def test_publisher_cut_off_loses_its_seat_and_stays_quiet_when_back(rig: Rig) -> None:
    """SIGSTOP: the publisher alive but silent (a partition, a hung host): its lease runs out
    at the router, the standby takes over; SIGCONT: it finds the seat taken and stands by."""
    kb, ka = rig.active()
    a, b = rig.cfgs[ka].output.instance, rig.cfgs[kb].output.instance
    proc = rig.inst[kb].proc
    assert proc is not None
    t_stop = time.time()
    proc.send_signal(signal.SIGSTOP)
    try:
        wait_for(lambda: a in rig.publisher(since=t_stop), 3.0, 0.02, "the standby publishes")
        time.sleep(max(0.0, t_stop + 1.5 - time.time()))
    finally:
        t_cont = time.time()
        proc.send_signal(signal.SIGCONT)
    time.sleep(2.0)
    fig: dict[str, Any] = {"stopped_s": round(t_cont - t_stop, 2)}
    # the new publisher may itself lose its router afterwards (a loaded host: the old one's
    # catch-up after SIGCONT starved the rest for longer than the 100 ms lease, once in CI),
    # and then the seat is anyone's: from that moment the old one may hold it again, one
    # publisher at a time all the same (test_one_publisher_at_a_time)
    ev = rig.inst[ka].health()["failover"]["events"]
    lost = [e["t"] for e in ev if e["what"] == "lost its router" and e["t"] > t_stop]
    t_lost = min(lost) if lost else math.inf
    fig["new_publisher_lost_its_router_after_cont_s"] = round(t_lost - t_cont, 3) if lost else None
    for body in BODIES:
        poses = rig.sub.between(body, t_stop - 1.0)
        names = [p.get("instance") for p in poses]
        first = names.index(a)
        # once the new publisher is on, nothing of the old one: not after SIGCONT either
        held = [p.get("instance") for p in poses[first:] if p["_rx"] < t_lost]
        assert set(held) == {a}, names
        assert set(names[:first]) == {b}, names
        fig[body] = {
            "stopped_to_first_new_s": round(poses[first]["_rx"] - t_stop, 4),
            "gap_t_s": round(poses[first]["t"] - poses[first - 1]["t"], 4),
            "step_m": math.dist(
                [poses[first]["position"][k] for k in "xyz"],
                [poses[first - 1]["position"][k] for k in "xyz"],
            ),
            "modes": [poses[first - 1]["mode"], poses[first]["mode"]],
        }
    h = rig.inst[kb].health()
    fig["returned_failover"] = h["failover"]
    if not lost:
        assert not h["publishing"] and h["failover"]["state"] == "standby", h["failover"]
        assert h["failover"]["publisher"]["instance"] == a
    rig.figures["sigstop"] = fig
    rig.save()
    for body in BODIES:
        # both publishers' poses: accurate, or saying they are not
        bad = fl.dishonest(rig.sub.between(body, t_stop - 1.0), rig.plant)
        assert not bad, bad[:5]
        assert fig[body]["stopped_to_first_new_s"] <= LEASE_MS / 1000 + HANDOVER_GAP_S, fig
        # the new publisher here was restarted a few seconds ago: its filter started later
        # than the old one's and agrees with it to a few mm, not to the µm of two instances
        # that started together (reported; docs/operations.md): held to twice the body's
        # accuracy requirement; when both poses claim it (on a loaded host the restarted
        # one may still be aligning, or invalid on its sigma, and then it says so)
        if all(m in fl.VALID_MODES for m in fig[body]["modes"]):
            assert fig[body]["step_m"] <= 2 * fl.ACCURACY_M[body], fig


def test_stopping_the_standby_changes_nothing(rig: Rig) -> None:
    kp, ks = rig.active()
    pub = rig.cfgs[kp].output.instance
    t1 = time.time()
    assert rig.inst[ks].stop() == 0
    time.sleep(1.0)
    gaps = {}
    for body in BODIES:
        poses = rig.sub.between(body, t1 - 0.5)
        assert {p.get("instance") for p in poses} == {pub}
        rx = [p["_rx"] for p in poses]
        gaps[body] = round(max(y - x for x, y in itertools.pairwise(rx)), 4)
        ts = [p["t"] for p in poses]
        assert max(y - x for x, y in itertools.pairwise(ts)) <= 0.05  # none missing
    rig.figures["standby_stopped_max_gap_rx_s"] = gaps
    rig.save()
    h = rig.inst[kp].health()
    assert h["publishing"] and h["failover"]["publisher"]["instance"] == pub


def test_captures_hold_the_gateways_records_and_replay_to_the_live_poses(rig: Rig) -> None:
    gw_caps = sorted((rig.tmp / rig.cfgs["gw"].output.instance / "captures").glob("*.jsonl"))
    # the first of a's captures (named by their UTC start): the run before its kill
    a_cap = sorted((rig.tmp / rig.cfgs["a"].output.instance / "captures").glob("*.jsonl"))[0]
    first_gw = list(CaptureReader.open(gw_caps[0]).records())
    recs = list(CaptureReader.open(a_cap).records())
    # the primary subscribed before the first gateway captured anything: its capture up to
    # the first gateway's end is that gateway's, record for record, in order
    n = len(first_gw) - 20  # (a kill -9 may take the last few chunks on their way)
    assert len(recs) > n > 1000
    assert recs[:n] == first_gw[:n]
    # its replay gives back the poses the subscriber got from it (up to the first gateway's
    # end: the capture's head, so that the replay is short)
    head = rig.tmp / "a-head.jsonl"
    with a_cap.open("rb") as f, head.open("wb") as g:
        for _ in range(n + 1):
            g.write(f.readline())
    out = rig.tmp / "replay-a"
    res = replay_capture(head, out)
    assert res.records == n and not res.navigator_errors
    name = rig.cfgs["a"].output.instance
    t_end = first_gw[n - 1].t - 0.5  # (poses need the samples up to their time)
    live = {
        round(p["t"], 6): p
        for p in rig.sub.between("cabin", 0.0)
        if p.get("instance") == name and p["mode"] != "invalid" and p["t"] < t_end
    }
    replayed = [json.loads(line) for line in (out / "published.jsonl").read_text().splitlines()]
    common = [p for p in replayed if round(p["t"], 6) in live]
    assert len(common) > 0.9 * len(live) > 100, (len(common), len(live))
    for p in common:
        q = live[round(p["t"], 6)]
        assert all(abs(p["position"][k] - q["position"][k]) < 1e-9 for k in "xyz")
        assert p["mode"] == q["mode"]
    # and the gateway's capture (the same records, under its own header: udp/tcp transports)
    # replays to the very same poses
    gw_head = rig.tmp / "gw-head.jsonl"
    with gw_caps[0].open("rb") as f, gw_head.open("wb") as g:
        for _ in range(n + 1):
            g.write(f.readline())
    assert replay_capture(gw_head, rig.tmp / "replay-gw").records == n
    gw_published = (rig.tmp / "replay-gw" / "published.jsonl").read_bytes()
    assert gw_published == (out / "published.jsonl").read_bytes() and gw_published


def test_one_publisher_at_a_time(rig: Rig) -> None:
    """Over the whole run, as the subscriber received them: each body's poses come from one
    instance after another, never from two at once. Both instances fuse the same chunks
    and estimate at the same times, so two publishers side by side show where one's stream
    meets the other's as a pose time that does not move on (the same time from both, or an
    older one); a
    handover (the faults above, or on a host loaded past its cores a session its router
    dropped) as one stream ending and the next going on from a newer time: a takeover puts
    only poses newer than the last one it saw from the old publisher."""
    back: dict[str, list[tuple[str, str, float]]] = {}
    for body in BODIES:
        poses = rig.sub.between(body, 0.0)
        runs: list[tuple[str, float, int]] = []  # (instance, its first rx since the last, n)
        for p in poses:
            name = p.get("instance", "?")
            if runs and runs[-1][0] == name:
                runs[-1] = (name, runs[-1][1], runs[-1][2] + 1)
            else:
                runs.append((name, round(p["_rx"] - poses[0]["_rx"], 3), 1))
        rig.figures[f"publisher_runs.{body}"] = runs
        back[body] = [
            (p.get("instance", "?"), q.get("instance", "?"), round(q["t"] - p["t"], 4))
            for p, q in itertools.pairwise(poses)
            if q.get("instance") != p.get("instance") and q["t"] <= p["t"]
        ]
        assert len(runs) >= 3, runs  # the kill and the freeze handed the seat over
    rig.save()
    assert not any(back.values()), back
