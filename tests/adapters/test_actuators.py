"""Actuator JSON messages."""

from __future__ import annotations

import json
import math

import pytest

from adapters.actuators import ActuatorDecoder, encode_actuators

LEGS = (2.6, 2.61, 2.62, 2.63, 2.64, 2.65)


def test_round_trip_datagram_and_lines() -> None:
    msg = encode_actuators(1.7e9, (0.1, -0.2), LEGS)
    obj = json.loads(msg)
    assert obj["ab_deg"] == pytest.approx([math.degrees(0.1), math.degrees(-0.2)])
    dec = ActuatorDecoder()
    (s,) = dec.feed(msg.rstrip(b"\n"), 5.0)  # a datagram without newline
    assert s.t == 1.7e9 and s.ab_rad == pytest.approx((0.1, -0.2), abs=1e-15)
    assert s.legs_m == LEGS
    got = dec.feed(msg[:10], 1.0) + dec.feed(msg[10:] + msg, 1.0)
    assert len(got) == 2
    assert ActuatorDecoder(use_rx_time=True).feed(msg, 9.0)[0].t == 9.0


@pytest.mark.parametrize(
    ("raw", "reason"),
    [
        (b'{"t": 1, "ab_deg": [1], "legs_m": [1,1,1,1,1,1]}\n', "malformed"),
        (b'{"t": 1, "ab_deg": [1, 2], "legs_m": [1,1,1,1,1,NaN]}\n', "nan"),
        (b'{"t": 1, "ab_deg": [1, 2], "legs_m": [1,1,1,1,1,-1]}\n', "range"),
        (b"[1, 2]\n", "malformed"),
        (b"{nope\n", "malformed"),
    ],
)
def test_bad_messages_dropped(raw: bytes, reason: str) -> None:
    dec = ActuatorDecoder()
    assert dec.feed(raw, 0.0) == []
    assert dec.stats.dropped == {reason: 1}
