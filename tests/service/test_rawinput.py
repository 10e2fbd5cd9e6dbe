"""A gateway's raw chunks: the wire layout (``api_schema.raw``), their order, their account."""

from __future__ import annotations

import struct

from api_schema.raw import HEADER_SIZE, RawChunk, decode_raw, encode_raw
from service.rawinput import RawInput, Resequencer


def test_raw_layout_round_trips_and_refuses_other_payloads() -> None:
    p = encode_raw(
        1797540000.123456, "tx", 7, b"%R1Q,2167:\r\n", gateway=0xDEADBEEF, order=2**32 + 5
    )
    assert p[:4] == b"FNR1" and len(p) == HEADER_SIZE + 12
    assert struct.unpack(">d", p[4:12])[0] == 1797540000.123456 and p[12:13] == b"t"
    c = decode_raw(p)
    assert c == RawChunk(1797540000.123456, "tx", 7, b"%R1Q,2167:\r\n", 0xDEADBEEF, 5)
    assert decode_raw(b'{"t": 1, "ab_deg": [0, 0]}') is None
    assert decode_raw(p[: HEADER_SIZE - 1]) is None
    assert decode_raw(p[:12] + b"x" + p[13:]) is None  # no such direction
    assert decode_raw(encode_raw(float("nan"), "rx", 0, b"")) is None


def chunk(order: int, gateway: int = 1, data: bytes = b"") -> RawChunk:
    return RawChunk(100.0 + order, "rx", order, data or str(order).encode(), gateway, order)


def started(out: list[int], first: int, hold_s: float = 0.02) -> Resequencer:
    """A resequencer past the start-up hold of gateway 1, whose first chunk was ``first``."""
    rs = Resequencer(lambda s, c, t: out.append(c.order), hold_s=hold_s)
    rs.feed("s", chunk(first), -1.0)
    rs.expire(-1.0 + hold_s)
    assert out == [first]
    return rs


def test_resequencer_starts_from_the_smallest_order_that_came() -> None:
    out: list[int] = []
    rs = Resequencer(lambda s, c, t: out.append(c.order), hold_s=0.05)
    for k, now in ((41, 0.0), (39, 0.01), (40, 0.02), (43, 0.03)):
        rs.feed("s", chunk(k), now)
    assert out == [] and rs.deadline() == 0.05
    rs.expire(0.05)
    # 42 never came: given up once 43 has waited hold_s
    assert out == [39, 40, 41]
    rs.expire(0.08)
    assert out == [39, 40, 41, 43] and rs.lost == 1


def test_resequencer_restores_the_gateway_order() -> None:
    out: list[int] = []
    rs = started(out, 9)
    for k, now in ((10, 0.0), (12, 0.001), (11, 0.002), (13, 0.003), (15, 0.004), (14, 0.005)):
        rs.feed("s", chunk(k), now)
    assert out == [9, 10, 11, 12, 13, 14, 15]
    assert rs.deadline() is None and rs.lost == 0


def test_resequencer_gives_a_lost_chunk_up_after_hold_s() -> None:
    out: list[int] = []
    rs = started(out, 0)
    rs.feed("s", chunk(2), 0.001)
    rs.feed("s", chunk(3), 0.002)
    assert out == [0]
    deadline = rs.deadline()
    assert deadline is not None and abs(deadline - 0.021) < 1e-9
    rs.expire(0.015)
    assert out == [0]
    rs.expire(0.021)
    assert out == [0, 2, 3] and rs.lost == 1 and rs.deadline() is None
    rs.feed("s", chunk(1), 0.03)  # too late: passed on at once, counted
    assert out == [0, 2, 3, 1] and rs.late == 1


def test_resequencer_keeps_gateways_apart_and_passes_others_through() -> None:
    out: list[tuple[int, int]] = []
    rs = Resequencer(lambda s, c, t: out.append((c.gateway, c.order)), hold_s=0.02)
    rs.feed("s", chunk(5, gateway=1), 0.0)
    rs.feed("s", chunk(0, gateway=2), 0.01)  # a restarted gateway: its own counter
    rs.feed("s", RawChunk(1.0, "rx", -1, b"x"), 0.01)  # not a gateway's: at once
    assert out == [(-1, 0)]
    rs.expire(0.02)
    assert out == [(-1, 0), (1, 5)]
    rs.feed("s", chunk(6, gateway=1), 0.025)
    rs.expire(0.031)
    assert out == [(-1, 0), (1, 5), (1, 6), (2, 0)]
    wrap: list[int] = []
    rw = started(wrap, 0xFFFFFFFE)
    for k in (0, 0xFFFFFFFF, 1):
        rw.feed("s", chunk(k), 0.0)
    assert wrap == [0xFFFFFFFE, 0xFFFFFFFF, 0, 1]


def test_raw_input_counts_lost_chunks_and_gateway_restarts() -> None:
    r = RawInput("imu", "fast/feed/raw/imu")
    for seq in (0, 1, 2, 5, 6):
        r.note(seq, "rx", 36, 10.0, 10.001)
    assert r.lost == 2 and r.restarts == 0 and r.chunks == 5 and r.bytes_rx == 180
    r.note(0, "rx", 36, 11.0, 11.003)  # a new gateway
    r.note(1, "tx", 10, 11.0, 11.003)
    assert r.restarts == 1 and r.lost == 2 and r.bytes_tx == 10
    assert r.last_latency_s is not None and abs(r.last_latency_s - 0.003) < 1e-9
