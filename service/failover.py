"""A primary and a standby: both fuse, one publishes, the other takes over when it goes.

Design (README "Operations"): the roles give precedence, the Zenoh liveliness tokens decide.

- Every ready instance holds ``<prefix>/service/<instance>``. It sees that token of its own
  through the router: while it does, it is *connected*; when the token goes (router lost,
  partition, lease expired) it stops publishing at once, from the Zenoh thread.
- When the session's last router transport closes (the router dropped the session at its
  lease, or went) the instance stops publishing at once, from the Zenoh thread, before any
  new transport, yields, and counts as connected again only once linked for ``REJOIN_S``
  without a break (a session with no router sees its own tokens from itself).
- A publisher that did not run for longer than its lease (SIGSTOP, a starved host) holds its
  poses for ``FREEZE_HOLD_S``: if the router dropped the session meanwhile the transport's
  end is heard then; if not, it keeps the seat and publishes again.
- The instance that publishes holds a second token, ``<prefix>/publisher/<term>/<instance>``.
  A claim takes the highest term ever seen plus one.
- A connected standby claims when no publisher token is present and either the publisher
  it saw has been gone for ``confirm_s`` (a takeover: the confirmation lets a lost router
  take our own token too, so that a router outage is not mistaken for a dead publisher),
  or it has been connected for its settle time without seeing one (cold start, or after a
  router outage: the primary's settle time is shorter, so the primary comes first).
- Two publishers seen at once (a healed partition, a start-up race): the higher term keeps
  publishing, the other yields at once; on equal terms the smaller instance name keeps it.
  A returning instance therefore never takes the seat back: it waits as the standby.

``Election`` is the rule alone (no I/O; decisions on a monotonic ``now`` passed in);
``service.bus`` feeds it the token events and carries out its claims and yields.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

if TYPE_CHECKING:
    from service.bus import ZenohBus

log = logging.getLogger("feednav.failover")

Role = Literal["primary", "standby"]
Action = Literal["claim", "yield"]

CONFIRM_S = 0.03
_EPS = 1e-6
SETTLE_S: dict[str, float] = {"primary": 0.3, "standby": 2.0}
# after the last router was lost: linked to a router or peer this long without a break before
# the instance counts as connected again (Failover.watch_rejoin); the tokens a new link brings
# come within milliseconds of it
REJOIN_S = SETTLE_S["primary"]
# after a freeze past the lease, the poses held this long: the end of a transport that the
# router closed meanwhile is read within milliseconds of running again (Failover.watch_freeze)
FREEZE_HOLD_S = 0.1
# the liveliness get of the publisher tokens (Failover.read_publishers): past this, incomplete
SYNC_TIMEOUT_S = 2.0
SYNC_TRIES = 3  # gets that failed in a row before the subscriber's view is taken as read


@dataclass
class Election:
    """Who publishes, as seen from one instance (see the module docstring)."""

    instance: str
    role: Role
    confirm_s: float = CONFIRM_S
    settle_s: float | None = None  # default SETTLE_S[role]
    active: bool = False
    term: int = 0  # own term while active
    max_term: int = 0
    others: dict[str, int] = field(default_factory=dict)  # publisher tokens present: name -> term
    ready: bool = False
    connected_since: float | None = None
    rejoining: bool = False  # router lost: our own token's events do not say connected
    # the publisher tokens the router holds have been read since the link came up (a
    # liveliness get answered through it, ``view_synced``): no empty seat is claimed before
    synced_at: float | None = None
    vacated_at: float | None = None
    takeovers: int = 0
    yields: int = 0
    claims: int = 0
    events: deque[tuple[float, str]] = field(default_factory=lambda: deque(maxlen=12))
    wall: Callable[[], float] = time.time  # the events' times (decisions use ``now``)

    def __post_init__(self) -> None:
        if self.settle_s is None:
            self.settle_s = SETTLE_S[self.role]

    # ---- inputs

    def set_ready(self, ready: bool, now: float) -> None:
        self.ready = ready
        if not ready:
            self.connected_since = None

    def own_token(self, present: bool, now: float) -> None:
        """Our ``service`` token seen through the router (connected) or gone. (Declared
        while the session has no router, it is seen at once, from the session itself: after
        the router was lost it says nothing until ``rejoined``.)"""
        if present:
            if self.connected_since is None and not self.rejoining:
                self.connected_since = now
                self.vacated_at = None
                self.note(now, "connected")
        elif self.connected_since is not None:
            self.connected_since = None
            self.synced_at = None
            self.note(now, "disconnected")

    def view_synced(self, now: float, how: str = "read") -> None:
        """The publisher tokens the router holds have been read (and fed in): a seat that
        looks empty from here on is empty there. The settle time counts from here."""
        if self.synced_at is None:
            self.synced_at = now
            self.note(now, f"publishers {how}: {self.publisher() or 'none'}")

    def lost_link(self, now: float, why: str) -> Action | None:
        """The session lost its last router (``why``): gone there, the seat perhaps with
        it, and the view held here is old. The seat is yielded if held, and the instance
        counts as disconnected until ``rejoined``; it claims only as after any connection:
        the publishers read again, none seen for its settle time."""
        self.connected_since = None
        self.vacated_at = None
        self.synced_at = None
        self.rejoining = True
        if self.active:
            return self._yield(now, why)
        self.note(now, why)
        return None

    def rejoined(self, now: float) -> None:
        """Linked again, without a break, for ``REJOIN_S`` after the router was lost:
        connected from ``now`` (the tokens the session brought have had that long to arrive)."""
        self.rejoining = False
        if self.connected_since is None:
            self.connected_since = now
            self.vacated_at = None
            self.note(now, "connected (rejoined)")

    def publisher_token(self, instance: str, term: int, present: bool, now: float) -> None:
        """Another instance's (or our own) publisher token appeared or went."""
        self.max_term = max(self.max_term, term)
        if instance == self.instance:
            return
        if present:
            self.others[instance] = term
            self.vacated_at = None
        elif self.others.get(instance) == term:
            del self.others[instance]
            if not self.others and self.connected_since is not None:
                self.vacated_at = now
                self.note(now, f"{instance} (term {term}) gone")

    # ---- the rule

    def decide(self, now: float) -> Action | None:
        """What to do now: claim the seat, yield it, or nothing."""
        connected = self.ready and self.connected_since is not None
        if self.active:
            if not connected:
                return self._yield(now, "not connected")
            rival = self._rival()
            if rival is not None:
                return self._yield(now, f"{rival[1]} publishes with term {rival[0]}")
            return None
        if not connected or self.others or self.synced_at is None:
            return None
        assert self.connected_since is not None and self.settle_s is not None
        if self.vacated_at is not None:
            if now - self.vacated_at < self.confirm_s - _EPS:
                return None
            why = "takeover"
        elif now - max(self.connected_since, self.synced_at) >= self.settle_s - _EPS:
            why = "no publisher"
        else:
            return None
        self.active = True
        self.max_term += 1
        self.term = self.max_term
        self.claims += 1
        if why == "takeover":
            self.takeovers += 1
        self.vacated_at = None
        self.note(now, f"claim term {self.term} ({why})")
        return "claim"

    def _rival(self) -> tuple[int, str] | None:
        """A publisher that ranks above us, if any: higher term, or equal and smaller name."""
        above = [
            (term, name)
            for name, term in self.others.items()
            if term > self.term or (term == self.term and name < self.instance)
        ]
        return max(above) if above else None

    def _yield(self, now: float, why: str) -> Action:
        self.active = False
        self.yields += 1
        self.note(now, f"yield term {self.term} ({why})")
        return "yield"

    def note(self, now: float, what: str) -> None:
        self.events.append((self.wall(), what))

    def publisher(self) -> dict[str, object] | None:
        """The instance that publishes, as far as we know."""
        if self.active:
            return {"instance": self.instance, "term": self.term}
        if self.others:
            name, term = max(self.others.items(), key=lambda kv: (kv[1], kv[0]))
            return {"instance": name, "term": term}
        return None

    def as_dict(self) -> dict[str, object]:
        return {
            "state": "active" if self.active else "standby",
            "role": self.role,
            "term": self.term if self.active else None,
            "max_term": self.max_term,
            "connected": self.connected_since is not None,
            "publisher": self.publisher(),
            "claims": self.claims,
            "takeovers": self.takeovers,
            "yields": self.yields,
            "events": [{"t": t, "what": w} for t, w in self.events],
        }


class Failover:
    """An instance's part in a pair: feeds ``Election`` from the bus's liveliness view, sets
    ``bus.publishing`` at once on a claim or a yield, then declares or withdraws the
    publisher token (from one task, in order). ``on_claim`` runs right after a claim (the
    service publishes its newest poses there, so a takeover loses no period)."""

    TICK_S = 0.01

    def __init__(
        self,
        bus: ZenohBus,
        role: Role,
        instance: str,
        on_claim: Callable[[], None] | None = None,
    ) -> None:
        self.bus = bus
        self.keys = bus.keys
        self.election = Election(instance, role)
        self.on_claim = on_claim
        self._token: Any = None
        self._token_term: int | None = None
        self._task: asyncio.Task[None] | None = None
        self.token_errors = 0
        self.freezes = 0  # gaps past the lease (watch_freeze)
        self._linked_since: float | None = None  # watch_rejoin
        self._publisher_at_tick = False  # watch_freeze
        self._hold: tuple[float, int] | None = None  # (until, link losses then): watch_hold
        self._sync: asyncio.Task[None] | None = None  # read_publishers, while in flight
        self._gone_during_sync: set[str] = set()  # publisher keys deleted meanwhile
        self.sync_failures = 0
        self._sync_failed_row = 0

    # ---- inputs (loop)

    def on_liveliness(self, key: str, present: bool, now: float) -> None:
        if key == self.bus.own_key:
            self.election.own_token(present, now)
        else:
            parsed = self.keys.parse_publisher(key)
            if parsed is None:
                return
            if not present and self._sync is not None:
                self._gone_during_sync.add(key)
            self.election.publisher_token(parsed[1], parsed[0], present, now)
        self.step(now)
        if self.election.vacated_at is not None:
            # decide the takeover when its confirmation ends, not at the next tick
            with contextlib.suppress(RuntimeError):
                asyncio.get_running_loop().call_later(self.election.confirm_s + 1e-4, self.step)

    def on_link_lost(self, now: float) -> None:
        """The session's last router went (``ZenohBus`` stopped the publishing already, from
        Zenoh's thread; here too, for whatever runs on the loop first): the seat is yielded
        and the instance is connected again only once linked for ``REJOIN_S`` without a
        break. Our own token cannot tell: a session with no router sees its own tokens from
        itself, and a host starved of CPU can have its session dropped by the router without
        this process ever missing its own lease (then only the transport's end says so)."""
        self.bus.publishing = False
        log.warning("%s: lost its router; standing by until linked again", self.election.instance)
        self.election.lost_link(now, "lost its router")
        self._linked_since = None
        self.step(now)

    def set_ready(self, ready: bool) -> None:
        now = time.monotonic()
        self.election.set_ready(ready, now)
        self.step(now)

    # ---- the rule carried out

    def step(self, now: float | None = None) -> None:
        action = self.election.decide(time.monotonic() if now is None else now)
        if action == "claim":
            self.bus.publishing = True
            log.warning("%s: publishing (term %d)", self.election.instance, self.election.term)
            if self.on_claim is not None:
                try:
                    self.on_claim()
                except Exception:
                    log.exception("on_claim failed")
        elif action == "yield":
            self.bus.publishing = False
            log.warning("%s: standing by", self.election.instance)

    async def _reconcile(self) -> None:
        """Hold the publisher token exactly while the election says we are active."""
        want = self.election.term if self.election.active else None
        if want == self._token_term:
            return
        s = self.bus.session
        tok, self._token = self._token, None
        self._token_term = None
        if tok is not None:
            try:
                await asyncio.to_thread(tok.undeclare)
            except Exception:
                self.token_errors += 1
        if want is not None and s is not None:
            key = self.keys.publisher(want, self.election.instance)
            try:
                self._token = await asyncio.to_thread(lambda: s.liveliness().declare_token(key))
                self._token_term = want
            except Exception:
                self.token_errors += 1

    async def run(self) -> None:
        while True:
            now = time.monotonic()
            self.watch_freeze(now)
            if self.election.rejoining:
                self.watch_rejoin(now, self.bus.linked())
            self.watch_sync()
            self.step()
            self.watch_hold(now)
            await self._reconcile()
            await asyncio.sleep(self.TICK_S)

    def watch_freeze(self, now: float) -> bool:
        """True when the publisher is found not to have run past its lease (a gap in these
        ticks, or a pose that ``ZenohBus.publish_pose`` held back first). Its session may be
        gone at the router, and the seat with it: then the transport's end tells
        (``ZenohBus`` stops the publishing from Zenoh's thread, before any new transport,
        and ``on_link_lost`` yields). So the puts are held for ``FREEZE_HOLD_S``, time for
        that to be heard, and then go on if the session kept its router: a host starved of
        CPU past the lease whose router kept the session keeps its seat (yielding on every
        such stall handed the seat to and fro, several times a minute on this 2-core VM
        loaded past its cores)."""
        bus = self.bus
        found = bus.frozen_at is not None or (self._publisher_at_tick and bus.frozen(now))
        bus.heartbeat = (now, time.process_time())
        self._publisher_at_tick = bus.publishing
        if not found:
            return False
        self._publisher_at_tick = False
        bus.frozen_at = None
        bus.publishing = False
        self.freezes += 1
        self._hold = (now + FREEZE_HOLD_S, bus.link_losses)
        log.warning("%s: did not run past the lease; poses held", self.election.instance)
        self.election.note(now, "did not run past the lease: poses held")
        return True

    def watch_hold(self, now: float) -> None:
        """The end of a hold after a freeze: publishing again if the election still holds
        the seat and no router was lost since the hold began."""
        hold = self._hold
        if hold is None or now < hold[0] - 1e-9:
            return
        self._hold = None
        el = self.election
        if el.active and not el.rejoining and self.bus.link_losses == hold[1]:
            self.bus.publishing = True
            el.note(now, "router kept the session: publishing again")

    def watch_sync(self) -> None:
        """Read the publisher tokens through the router once linked (``read_publishers``),
        again after every lost link: until then no empty seat is claimed. The liveliness
        subscriber's history comes too, but when it comes is not said; on a host starved of
        CPU it came after the primary's 0.3 s settle time, and a restarted primary claimed
        beside the standby."""
        el = self.election
        if el.synced_at is not None or self._sync is not None or not el.ready:
            return
        if el.rejoining or el.connected_since is None or not self.bus.linked():
            return
        self._gone_during_sync.clear()
        with contextlib.suppress(RuntimeError):
            self._sync = asyncio.get_running_loop().create_task(self.read_publishers())

    async def read_publishers(self) -> None:
        """One liveliness get of the publisher tokens through the router; complete (the
        router's final reply before the timeout) and with the link unbroken, its tokens are
        fed in (those deleted meanwhile left out) and the view counts as synced."""
        bus = self.bus
        losses = bus.link_losses
        try:
            keys = await asyncio.to_thread(bus.publisher_tokens, SYNC_TIMEOUT_S)
            now = time.monotonic()
            if bus.link_losses != losses:
                self.sync_failures += 1
                return  # the link broke meanwhile: read again once back
            if keys is None or not bus.linked():
                self.sync_failures += 1
                self._sync_failed_row += 1
                if self._sync_failed_row >= SYNC_TRIES and bus.linked():
                    # a router that does not answer liveliness gets: its subscriber's history
                    # has had the timeouts' seconds to come, which must do
                    self.election.view_synced(now, f"{SYNC_TRIES} gets unanswered: as subscribed")
                    self.step(now)
                return
            self._sync_failed_row = 0
            for key in keys:
                parsed = self.keys.parse_publisher(key)
                if parsed is not None and key not in self._gone_during_sync:
                    self.election.publisher_token(parsed[1], parsed[0], True, now)
            self.election.view_synced(now)
            self.step(now)
        finally:
            self._sync = None

    def watch_rejoin(self, now: float, linked: bool) -> None:
        """After the router was lost: ``linked`` (the session has a router or a peer)
        without a break for ``REJOIN_S`` makes the election connected again. Our own token
        cannot say so: a session with no router sees its own tokens from itself."""
        if not linked:
            self._linked_since = None
        elif self._linked_since is None:
            self._linked_since = now
        elif now - self._linked_since >= REJOIN_S - 1e-9:
            self._linked_since = None
            self.election.rejoined(now)

    def start(self) -> None:
        if self._task is None:
            self._task = asyncio.create_task(self.run(), name="failover")

    async def stop(self) -> None:
        """Yield the seat (the standby takes over at once) and stop."""
        self.set_ready(False)
        sync, self._sync = self._sync, None
        if sync is not None:
            sync.cancel()
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        with contextlib.suppress(Exception):
            await self._reconcile()

    def as_dict(self) -> dict[str, object]:
        d = self.election.as_dict()
        d["token_errors"] = self.token_errors
        d["freezes"] = self.freezes
        d["link_losses"] = self.bus.link_losses
        d["sync_failures"] = self.sync_failures
        d["publishing"] = self.bus.publishing
        return d
