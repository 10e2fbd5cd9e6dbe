"""The failover pair's election rule (``service.failover.Election``) on a clock of our own."""

from __future__ import annotations

from typing import Any

from api_schema.health import Health
from service.failover import CONFIRM_S, SETTLE_S, Election


def connected(role: str, name: str, now: float = 0.0) -> Election:
    e = Election(name, role)  # type: ignore[arg-type]
    e.set_ready(True, now)
    e.own_token(True, now)
    e.view_synced(now)
    return e


def test_primary_claims_an_empty_seat_after_its_settle_time() -> None:
    e = connected("primary", "a")
    assert e.decide(SETTLE_S["primary"] - 0.01) is None
    assert e.decide(SETTLE_S["primary"]) == "claim"
    assert e.active and e.term == 1
    assert e.decide(1.0) is None  # holds it


def test_standby_leaves_the_first_claim_to_the_primary() -> None:
    b = connected("standby", "b")
    assert b.decide(SETTLE_S["primary"]) is None
    b.publisher_token("a", 1, True, 0.31)  # the primary claimed
    assert b.decide(SETTLE_S["standby"] + 1.0) is None
    assert not b.active


def test_standby_alone_claims_after_its_longer_settle_time() -> None:
    b = connected("standby", "b")
    assert b.decide(SETTLE_S["standby"] - 0.01) is None
    assert b.decide(SETTLE_S["standby"]) == "claim"


def test_takeover_after_the_confirmation_with_a_higher_term() -> None:
    b = connected("standby", "b")
    b.publisher_token("a", 3, True, 0.1)
    b.publisher_token("a", 3, False, 10.0)  # crash, kill -9, partition
    assert b.decide(10.0 + CONFIRM_S / 2) is None
    assert b.decide(10.0 + CONFIRM_S) == "claim"
    assert b.term == 4 and b.takeovers == 1
    assert b.publisher() == {"instance": "b", "term": 4}


def test_a_router_outage_is_not_a_takeover() -> None:
    b = connected("standby", "b")
    b.publisher_token("a", 1, True, 0.1)
    # the router goes: the others' tokens and, a moment later, our own
    b.publisher_token("a", 1, False, 10.0)
    b.own_token(False, 10.001)
    assert b.decide(10.0 + CONFIRM_S) is None
    assert b.decide(20.0) is None and not b.active
    # back: the publishers read again, then the settle time before claiming an empty seat
    b.own_token(True, 30.0)
    assert b.decide(30.0 + SETTLE_S["standby"]) is None and b.synced_at is None
    b.view_synced(30.0)
    assert b.decide(30.0 + CONFIRM_S) is None
    assert b.decide(30.0 + SETTLE_S["standby"]) == "claim"


def test_active_instance_yields_when_disconnected() -> None:
    a = connected("primary", "a")
    assert a.decide(1.0) == "claim"
    a.own_token(False, 2.0)
    assert a.decide(2.0) == "yield" and not a.active


def test_returning_instance_finds_the_seat_taken() -> None:
    a = connected("primary", "a", now=100.0)
    a.publisher_token("b", 2, True, 100.01)  # history: the standby took over
    assert a.decide(200.0) is None and not a.active
    assert a.publisher() == {"instance": "b", "term": 2}


def test_two_publishers_the_lower_term_yields() -> None:
    a = connected("primary", "a")
    assert a.decide(1.0) == "claim"  # term 1
    # a healed partition: the other side took over meanwhile with term 2
    a.publisher_token("b", 2, True, 5.0)
    assert a.decide(5.0) == "yield"
    b = connected("standby", "b")
    b.publisher_token("a", 1, True, 0.0)
    b.publisher_token("a", 1, False, 1.0)
    assert b.decide(1.0 + CONFIRM_S) == "claim" and b.term == 2
    b.publisher_token("a", 1, True, 5.0)  # the old one is seen again: b keeps publishing
    assert b.decide(5.0) is None and b.active


def test_equal_terms_the_smaller_name_keeps_publishing() -> None:
    a = connected("primary", "a")
    b = connected("standby", "b")
    assert a.decide(SETTLE_S["standby"]) == "claim"
    assert b.decide(SETTLE_S["standby"]) == "claim"  # a start-up race: both term 1
    a.publisher_token("b", 1, True, 2.1)
    b.publisher_token("a", 1, True, 2.1)
    assert a.decide(2.1) is None and a.active
    assert b.decide(2.1) == "yield" and not b.active


def test_not_ready_never_claims_and_stopping_yields() -> None:
    e = Election("a", "primary")
    e.own_token(True, 0.0)
    assert e.decide(10.0) is None
    e.set_ready(True, 10.0)
    e.own_token(True, 10.0)
    e.view_synced(10.0)
    assert e.decide(11.0) == "claim"
    e.set_ready(False, 12.0)
    assert e.decide(12.0) == "yield"
    d = e.as_dict()
    assert d["state"] == "standby" and d["claims"] == 1 and d["yields"] == 1
    assert [ev["what"] for ev in d["events"]][-1].startswith("yield")


def _standby_health(t: float, failover: dict[str, Any]) -> Health:
    """The health of a ready standby instance fn-b with this account of the failover."""
    return Health(
        t=t,
        instance="fn-b",
        ready=True,
        uptime_s=3.0,
        role="standby",
        publishing=False,
        failover=failover,
        navigators=[],
        sensors=[],
    )


def test_metrics_say_whether_the_instance_publishes() -> None:
    from service.fusion_task import FusionStats
    from service.metrics import Metrics

    h = _standby_health(1.0, {"state": "standby", "takeovers": 2})
    text = Metrics(lambda: h, FusionStats).render()[0].decode()
    assert "feednav_publishing 0.0" in text
    assert "feednav_failover_takeovers_total 2.0" in text


def test_status_says_the_role_and_who_publishes() -> None:
    from service.commands.status import describe

    h = _standby_health(10.0, {"state": "standby", "publisher": {"instance": "fn-a", "term": 1}})
    assert describe(h, True)[0].endswith("; standby, standing by (publisher fn-a)")
    single = h.model_copy(update={"role": "single", "publishing": True})
    assert "publisher" not in describe(single, True)[0]


class _Sink:
    """Where a publisher's puts go (the session is not opened here)."""

    def __init__(self) -> None:
        self.puts: list[bytes] = []

    def put(self, payload: bytes) -> None:
        self.puts.append(payload)


def _publishing_failover() -> tuple[Any, Any]:
    """A primary's ZenohBus (no session) and Failover that has just claimed the seat."""
    from api_schema.config import ZenohOutput
    from service.bus import ZenohBus
    from service.failover import Failover

    bus = ZenohBus(ZenohOutput(role="primary", instance="fn-a", lease_ms=100))
    fo = Failover(bus, "primary", "fn-a")
    fo.election = connected("primary", "fn-a")
    assert fo.election.decide(SETTLE_S["primary"]) == "claim"
    bus.publishing = True
    return bus, fo


def test_a_publisher_that_did_not_run_past_its_lease_holds_its_poses() -> None:
    """SIGSTOP of the publisher, or a host starved of CPU, for longer than its lease: its
    session may be gone at the router (the standby may hold the seat). The first pose after
    the gap is not put, nor any for FREEZE_HOLD_S: time for the end of a transport the
    router closed to be heard (``on_link_lost``: the seat yielded, rejoined only once
    linked for REJOIN_S, claimed only after the settle time with no other publisher seen).
    Not heard, the seat is kept and the poses go on. A loop held by a long computation (its
    CPU spent) is no freeze, and a standby's gaps are none either."""
    import time

    from api_schema.config import ZenohOutput
    from service.bus import ZenohBus
    from service.failover import FREEZE_HOLD_S, REJOIN_S, Failover

    bus, fo = _publishing_failover()
    sink = _Sink()
    bus._publishers["cabin"] = sink  # the put side alone
    el = fo.election
    t0 = time.monotonic()
    assert not fo.watch_freeze(t0)
    bus.publish_pose("cabin", b"1")
    assert sink.puts == [b"1"] and fo.freezes == 0
    # the ticks stopped a second ago with no CPU spent since (starved): the router kept it
    bus.heartbeat = (t0 - 1.0, time.process_time())
    bus.publish_pose("cabin", b"2")  # a pose from the backlog before the failover's tick
    assert sink.puts == [b"1"] and not bus.publishing and bus.frozen_at is not None
    assert fo.watch_freeze(t0 + 0.01)  # found
    assert fo.freezes == 1 and not bus.publishing and bus.frozen_at is None
    fo.step(t0 + 0.02)
    fo.watch_hold(t0 + 0.01 + FREEZE_HOLD_S - 0.01)
    bus.publish_pose("cabin", b"3")
    assert sink.puts == [b"1"] and el.active and el.yields == 0
    fo.watch_hold(t0 + 0.01 + FREEZE_HOLD_S)
    bus.publish_pose("cabin", b"4")
    assert sink.puts == [b"1", b"4"] and el.active and el.term == 1
    # a loop held by a long computation (its CPU spent) is not a freeze
    now = time.monotonic()
    assert not fo.watch_freeze(now)
    bus.heartbeat = (now - 1.0, time.process_time() - 1.0)
    bus.publish_pose("cabin", b"5")
    assert sink.puts == [b"1", b"4", b"5"] and bus.publishing
    # stopped again, and this time the router dropped the session: its transport's end
    # comes while the poses are held (ZenohBus._on_transport, then on the loop)
    now = time.monotonic()
    assert not fo.watch_freeze(now)
    assert fo.watch_freeze(now + 1.0) and fo.freezes == 2 and not bus.publishing
    bus.link_losses += 1
    fo.on_link_lost(now + 1.01)
    assert not el.active and el.rejoining and el.yields == 1
    fo.watch_hold(now + 2.0)
    fo.on_liveliness(bus.own_key, True, now + 1.02)  # (from the session itself)
    fo.step(now + 10.0)  # however long: not connected, no claim
    assert not bus.publishing and not el.active and el.connected_since is None
    # linked again, with a break: the wait starts again after it
    fo.watch_rejoin(now + 10.0, True)
    fo.watch_rejoin(now + 10.0 + 0.5 * REJOIN_S, False)
    fo.watch_rejoin(now + 10.0 + REJOIN_S, True)
    assert el.rejoining and el.connected_since is None
    t1 = now + 10.0 + 2 * REJOIN_S
    fo.watch_rejoin(t1, True)
    assert not el.rejoining and el.connected_since == t1 and el.synced_at is None
    fo.step(t1 + SETTLE_S["primary"])
    assert not el.active  # the publishers not read yet (Failover.read_publishers)
    el.view_synced(t1)
    fo.step(t1 + SETTLE_S["primary"] - 0.01)
    assert not el.active and not bus.publishing
    fo.step(t1 + SETTLE_S["primary"])
    assert el.active and bus.publishing and el.term == 2
    # the router lost again while the standby took the seat: its token comes while rejoining
    bus.link_losses += 1
    fo.on_link_lost(t1 + 1.0)
    fo.watch_rejoin(t1 + 1.1, True)
    fo.on_liveliness(bus.keys.publisher(3, "fn-b"), True, t1 + 1.2)
    fo.watch_rejoin(t1 + 1.1 + REJOIN_S, True)
    el.view_synced(t1 + 1.2 + REJOIN_S)
    fo.step(t1 + 10.0)
    assert not el.active and not bus.publishing and el.connected_since is not None
    assert el.publisher() == {"instance": "fn-b", "term": 3}
    # a standby's gaps are not freezes
    sb = Failover(
        ZenohBus(ZenohOutput(role="standby", instance="fn-b", lease_ms=100)), "standby", "fn-b"
    )
    assert not sb.watch_freeze(t0)
    sb.bus.heartbeat = (t0 - 1.0, time.process_time())
    assert not sb.watch_freeze(t0 + 0.01) and sb.freezes == 0


def test_a_lost_router_makes_the_publisher_yield_even_after_its_token_said_so() -> None:
    """The Zenoh thread may tell of the lost session by our own token first: the seat is
    yielded then; the transport's end still makes the instance rejoin only once linked for
    REJOIN_S (its own token, seen from the session itself, says nothing)."""
    import time

    bus, fo = _publishing_failover()
    t0 = time.monotonic()
    fo.on_liveliness(bus.own_key, False, t0 + 0.001)  # the lost session, told first
    assert not fo.election.active and not bus.publishing
    bus.link_losses += 1
    fo.on_link_lost(t0 + 0.002)
    assert fo.election.rejoining
    fo.on_liveliness(bus.own_key, True, t0 + 0.01)  # (from the session itself)
    fo.step(t0 + 5.0)
    assert not fo.election.active and fo.election.connected_since is None


async def test_the_publisher_yields_when_its_last_router_goes() -> None:
    """A real router and a primary's real session: when the router goes (here it closes; on
    a host starved of CPU it drops the session at its lease while this process never
    missed its own) the publishing stops at once, from Zenoh's thread, and the seat is
    yielded; its own token, seen from the session itself, says nothing; back, the instance
    is connected again only once linked for REJOIN_S, and claims after its settle time."""
    import asyncio
    import time

    import zenoh

    from api_schema.config import ZenohOutput
    from service.bus import ZenohBus
    from service.failover import REJOIN_S, Failover
    from tests.service.netutil import free_port, zenoh_router_config

    ep = f"tcp/127.0.0.1:{free_port()}"

    def router() -> zenoh.Session:
        return zenoh.open(zenoh_router_config(ep))

    r = await asyncio.to_thread(router)
    out = ZenohOutput(mode="client", connect=[ep], role="primary", instance="fn-a", lease_ms=500)
    lost: list[float] = []
    bus = ZenohBus(out)
    fo = Failover(bus, "primary", "fn-a")

    def link_lost(now: float) -> None:  # (on the loop, as the service wires it)
        lost.append(now)
        fo.on_link_lost(now)

    bus.on_liveliness, bus.on_link_lost = fo.on_liveliness, link_lost
    try:
        assert await bus.open()
        fo.start()
        fo.set_ready(True)
        await bus.set_ready(True, "fn-a")
        await _until(lambda: bus.publishing)
        assert bus.link_losses == 0 and fo.election.active
        await asyncio.to_thread(r.close)
        await _until(lambda: lost)
        assert not bus.publishing and bus.link_losses == 1
        el = fo.election
        assert not el.active and el.rejoining and el.connected_since is None
        assert "lost its router" in el.events[-1][1]
        t_back = time.monotonic()
        r = await asyncio.to_thread(router)
        await _until(lambda: bus.publishing, 20.0)
        assert time.monotonic() - t_back >= REJOIN_S + SETTLE_S["primary"] - 0.05
        assert el.active and el.term == 2 and fo.as_dict()["link_losses"] == 1
    finally:
        await fo.stop()
        await bus.close()
        await asyncio.to_thread(r.close)


async def test_a_primary_that_starts_beside_a_publisher_reads_it_and_waits() -> None:
    """A real router holding another instance's publisher token (term 7): a primary that
    starts reads the publisher tokens through the router before it may claim an empty seat,
    so it waits as the standby past its settle time; when that token goes it takes over
    with a higher term."""
    import asyncio

    import zenoh

    from api_schema.config import ZenohOutput
    from service.bus import ZenohBus
    from service.failover import Failover
    from tests.service.netutil import free_port, zenoh_client_config, zenoh_router_config

    ep = f"tcp/127.0.0.1:{free_port()}"
    r = await asyncio.to_thread(zenoh.open, zenoh_router_config(ep))
    other = await asyncio.to_thread(zenoh.open, zenoh_client_config(ep))
    out = ZenohOutput(mode="client", connect=[ep], role="primary", instance="fn-a", lease_ms=500)
    bus = ZenohBus(out)
    fo = Failover(bus, "primary", "fn-a")
    bus.on_liveliness, bus.on_link_lost = fo.on_liveliness, fo.on_link_lost
    token = other.liveliness().declare_token(bus.keys.publisher(7, "fn-b"))
    try:
        await asyncio.sleep(0.2)
        assert await bus.open()
        fo.start()
        fo.set_ready(True)
        await bus.set_ready(True, "fn-a")
        await asyncio.sleep(SETTLE_S["primary"] + 0.7)
        el = fo.election
        assert el.synced_at is not None and not el.active and not bus.publishing
        assert el.publisher() == {"instance": "fn-b", "term": 7}
        assert any("publishers read" in w and "fn-b" in w for _, w in el.events), el.events
        token.undeclare()
        await _until(lambda: bus.publishing, 5.0)
        assert el.active and el.term == 8 and el.takeovers == 1
    finally:
        await fo.stop()
        await bus.close()
        await asyncio.to_thread(other.close)
        await asyncio.to_thread(r.close)


async def _until(cond: Any, timeout: float = 10.0) -> None:
    import asyncio
    import time

    t_end = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < t_end
        await asyncio.sleep(0.01)
