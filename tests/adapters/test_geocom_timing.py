"""When a total station measured what it replies: the dating of angles and distances, each
distance used once, against an instrument on loopback TCP that keeps its own clock."""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass, field

from adapters.geocom import GeoComCaptureDecoder, GeoComRequest, encode_reply
from adapters.geocom_driver import GeoComDriver
from adapters.geocom_timing import InstrumentClock, ReplyDating
from adapters.transports import open_link
from fusion.types import TsObservation

from .geocom_instrument import TinyInstrument

HZ_RATE = 1e-3  # rad/s: the angle read gives the time it was measured
V0 = 1.2
D0, D_RATE = 150.0, 0.1  # m, m/s: the distance read gives the time it was taken


@dataclass
class ClockedInstrument(TinyInstrument):
    """A tracking instrument: EDM distances at 6 Hz, each ready 200-290 ms after it was taken,
    DistTime on its own clock (500 s offset, +40 ppm); every measurement call is answered at
    once with angles of that instant and the newest finished distance."""

    t0: float = field(default_factory=time.time)
    edm_hz: float = 6.0
    offset_s: float = 500.0
    drift: float = 40e-6
    calls: list[float] = field(default_factory=list)

    def _newest(self, t: float) -> int | None:
        k = int((t - self.t0) * self.edm_hz) + 1
        while k >= 0:
            t_m = self.t0 + k / self.edm_hz
            if t_m + self.latency(k) <= t:
                return k
            k -= 1
        return None

    @staticmethod
    def latency(k: int) -> float:
        return 0.2 + 0.09 * ((k * 0.618034) % 1.0)

    def replies(self, req: GeoComRequest) -> list[bytes]:
        if req.rpc not in (2108, 2167):
            return super().replies(req)
        self.requests.append(req)
        t = time.time()
        self.calls.append(t)
        hz = 1.0 + HZ_RATE * (t - self.t0)
        k = self._newest(t)
        if k is None:
            return [encode_reply(1285, (hz, V0, 0.0), req.trid)]
        t_m = self.t0 + k / self.edm_hz
        d = D0 + D_RATE * (t_m - self.t0)
        if req.rpc == 2108:
            return [encode_reply(0, (hz, V0, d), req.trid)]
        ms = round(1e3 * (self.offset_s + (t_m - self.t0) * (1.0 + self.drift)))
        return [encode_reply(0, (hz, V0, 1e-6, 0.0, 0.0, 0.0, d, ms), req.trid)]


async def _run(
    inst: ClockedInstrument, seconds: float, **kw: object
) -> tuple[list[TsObservation], list[tuple[float, str, bytes]], GeoComDriver]:
    port = await inst.serve_tcp()
    link = await open_link(f"tcp://127.0.0.1:{port}")
    obs: list[TsObservation] = []
    chunks: list[tuple[float, str, bytes]] = []
    driver = GeoComDriver(
        "ts1",
        on_samples=obs.extend,
        on_chunk=lambda t, d, b: chunks.append((t, d, b)),
        **kw,  # type: ignore[arg-type]
    )
    task = asyncio.create_task(driver.run(link.reader, link.writer))
    await asyncio.sleep(seconds)
    driver.stop()
    await asyncio.wait_for(task, 5.0)
    link.close()
    await inst.close()
    return obs, chunks, driver


def _replay(
    chunks: list[tuple[float, str, bytes]], delay: float = 0.2, **kw: object
) -> list[TsObservation]:
    dec = GeoComCaptureDecoder("ts1", delay, 2.0, **kw)  # type: ignore[arg-type]
    out: list[TsObservation] = []
    for t, d, b in chunks:
        out += dec.feed(b, t, d)
    return out


async def test_polled_faster_than_it_measures_each_distance_once_at_its_own_time() -> None:
    inst = ClockedInstrument(delay_s=0.002)
    obs, chunks, _ = await _run(
        inst, 4.0, poll_rate_hz=20.0, instrument_delay_s=0.2, time_sigma_s=0.005
    )
    calls = inst.calls
    rate = (len(calls) - 1) / (calls[-1] - calls[0])
    assert 15.0 < rate <= 20.5, rate  # paced, not a request storm
    assert all(o.dist_timed for o in obs)
    fresh = [o for o in obs if o.dist_fresh]
    values = [o.slope_m for o in obs]
    # every distance the instrument reported is used once, the repeats not again
    assert sorted(o.slope_m for o in fresh) == sorted(set(values))
    assert len(fresh) < 0.5 * len(obs)
    for o in obs:
        t_angles = inst.t0 + (o.hz_rad - 1.0) / HZ_RATE
        # the angles at the call: between request and reply, dated at their middle
        half_rtt = (o.time_sigma_s or 0.0) * 12**0.5 / 2
        assert abs(o.t - t_angles) <= half_rtt + 1e-4, (o.t - t_angles, half_rtt)
    errs = []
    for o in fresh:
        t_taken = inst.t0 + (o.slope_m - D0) / D_RATE
        assert o.t_dist is not None
        errs.append(o.t_dist - t_taken)
    # the distance by its DistTime: the shortest age (200 ms, configured) less the envelope's
    # bias, which shrinks as samples near the floor come (the navigator calibrates the rest);
    # dated by the reply it would be 200-340 ms off
    assert all(-0.005 < e < 0.1 for e in errs), errs
    late = sorted(errs[len(errs) // 2 :])
    assert late[len(late) // 2] < 0.04, late
    # the capture gives back the very observations
    assert _replay(chunks, time_sigma_s=0.005) == obs


async def test_an_instrument_without_full_meas_is_polled_with_simple_mea() -> None:
    @dataclass
    class NoFull(ClockedInstrument):
        def replies(self, req: GeoComRequest) -> list[bytes]:
            if req.rpc == 2167:
                self.requests.append(req)
                return [encode_reply(5, (), req.trid)]  # GRC_NOT_IMPL
            return super().replies(req)

    inst = NoFull(delay_s=0.002)
    obs, chunks, _ = await _run(inst, 2.0, poll_rate_hz=20.0, instrument_delay_s=0.25)
    rpcs = [r.rpc for r in inst.requests if r.rpc in (2108, 2167)]
    assert rpcs.count(2167) == 1 and rpcs.count(2108) > 20
    assert obs and not any(o.dist_timed for o in obs)
    fresh = [o for o in obs if o.dist_fresh]
    assert sorted(o.slope_m for o in fresh) == sorted({o.slope_m for o in obs})
    for o in fresh[1:]:
        t_taken = inst.t0 + (o.slope_m - D0) / D_RATE
        assert o.t_dist is not None and o.dist_time_sigma_s is not None
        # between two polls 50 ms apart, less the mean delay: within a few sigma
        assert abs(o.t_dist - t_taken) < 0.06 + 3 * o.dist_time_sigma_s
    assert _replay(chunks, 0.25) == obs


def test_reply_dating_repeats_and_modes() -> None:
    d = ReplyDating("ts1", timing="tracking", instrument_delay_s=0.2)
    full = (1.0, 1.2, 1e-6, 0.0, 0.0, 0.0, 100.0, 5000.0)
    a = d.observe(2167, 0, full, 10.0, 10.01, 0.0)
    b = d.observe(2167, 0, (1.001, *full[1:]), 10.1, 10.11, 0.0)  # new angles, same distance
    c = d.observe(2167, 0, (1.001, *full[1:6], 100.01, 5170.0), 10.2, 10.21, 0.0)
    assert isinstance(a, TsObservation) and isinstance(b, TsObservation)
    assert isinstance(c, TsObservation)
    assert a.dist_fresh and not b.dist_fresh and b.angles_fresh
    assert c.dist_fresh and not c.angles_fresh
    assert abs(a.t - 10.005) < 1e-12 and c.t_dist is not None
    assert a.angles_at_call and c.angles_at_call  # GeoCOM's tracking instrument
    # DistTime 170 ms later, the same envelope: dated 170 ms apart
    assert a.t_dist is not None and abs((c.t_dist - a.t_dist) - 0.17) < 1e-9
    # the paper's instrument: everything instrument_delay_s before the reply
    r = ReplyDating("ts1", timing="reply", instrument_delay_s=0.01, time_sigma_s=0.001)
    o = r.observe(2108, 0, (1.0, 1.2, 100.0), 10.0, 12.4, 0.0)
    assert isinstance(o, TsObservation) and o.t == o.t_dist and abs(o.t - 12.39) < 1e-12
    assert not o.angles_at_call  # measured with the distance
    assert r.observe(2108, 1285, (1.0, 1.2), 10.0, 12.4, 0.0) == "rc_1285"
    assert r.observe(2108, 0, (1.0, "x", 100.0), 10.0, 12.4, 0.0) == "values"


def test_instrument_clock_holds_its_envelope_and_restarts_on_a_jump() -> None:
    c = InstrumentClock(settle_s=10.0)
    for k, y in enumerate([500.3, 500.25, 500.28, 500.21]):
        c.add(float(k), y)
    assert c.offset() == 500.21
    c.add(20.0, 500.1)  # after settling: held
    assert c.offset() == 500.21
    c.add(21.0, 9.0)  # the instrument restarted its counter
    assert c.resets == 1 and c.offset() == 9.0


def test_an_instrument_that_repeats_whole_measurements_has_no_angles_at_the_call() -> None:
    """Replies that repeat angles with the distance (the newest complete measurement, not
    angles at the call): once the dating sees it, the angles are dated with the distance and
    the observation says they were not measured at the call (the navigator then calibrates
    their dating as it does a distance's instead of holding it to a few milliseconds)."""
    d = ReplyDating("ts1", timing="tracking", instrument_delay_s=0.2)
    t = 10.0
    seen = []
    for k in range(44):
        vals = (
            1.0 + 0.001 * (k // 2),
            1.2,
            1e-6,
            0.0,
            0.0,
            0.0,
            100.0 + 0.01 * (k // 2),
            5000.0 + 170.0 * (k // 2),
        )
        o = d.observe(2167, 0, vals, t, t + 0.01, 0.0)
        assert isinstance(o, TsObservation)
        seen.append(o.angles_at_call)
        assert not o.age_unknown  # (its distance dated by the instrument: DistTime)
        t += 0.1
    assert seen[0] and not seen[-1] and d.whole_measurements


def test_whole_measurements_without_distance_time_have_an_unchecked_age() -> None:
    """TMC_GetSimpleMea replies that repeat angles with the distance, and no DistTime: once
    the dating sees it, each observation says its age is only the configured delay."""
    d = ReplyDating("ts1", timing="tracking", instrument_delay_s=0.01)
    t = 10.0
    unknown = []
    for k in range(44):
        vals = (1.0 + 0.001 * (k // 2), 1.2, 100.0 + 0.01 * (k // 2))
        o = d.observe(2108, 0, vals, t, t + 0.01, 0.0)
        assert isinstance(o, TsObservation)
        unknown.append(o.age_unknown)
        t += 0.1
    assert not unknown[0] and unknown[-1] and d.whole_measurements
    # the paper's instrument, declared: dated at the reply by the configured delay, checked
    r = ReplyDating("ts2", timing="reply", instrument_delay_s=0.01)
    for k in range(44):
        o = r.observe(
            2108, 0, (1.0 + 0.001 * (k // 2), 1.2, 100.0), 10.0 + 0.1 * k, 10.01 + 0.1 * k, 0.0
        )
        assert isinstance(o, TsObservation) and not o.age_unknown
