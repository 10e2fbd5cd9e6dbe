"""Vaisala WXT composite messages."""

from __future__ import annotations

import pytest

from adapters.wxt import WxtDecoder, encode_wxt


def test_round_trip() -> None:
    msg = encode_wxt(15.24, 80.06, 898.21)
    assert msg == b"0R0,Ta=15.2C,Ua=80.1P,Pa=898.2H\r\n"
    dec = WxtDecoder("weather")
    (s,) = dec.feed(msg[:7], 100.0) + dec.feed(msg[7:], 100.5)
    assert (s.temp_c, s.humidity_pct, s.pressure_hpa, s.t, s.station) == (
        15.2,
        80.1,
        898.2,
        100.5,
        "weather",
    )


def test_other_pairs_invalid_values_and_partial_messages() -> None:
    dec = WxtDecoder("w")
    assert dec.feed(b"0R0,Dm=027D,Sm=0.1M,Ta=#,Ua=80.1P\r\n", 1.0) == []
    assert dec.stats.flagged == {"invalid_Ta": 1}
    assert dec.feed(b"0R2,Ta=12.0C,Pa=900.0H\r\n", 2.0)[0].humidity_pct == 80.1
    assert dec.feed(b"0R2,Ta=99.0C\r\n", 3.0) == []
    assert dec.stats.flagged["range_Ta"] == 1
    assert dec.feed(b"0R2,Ua=81.0P\r\n", 4.0)[0].temp_c == 12.0
    # values older than max_age_s are forgotten
    assert dec.feed(b"0R2,Ta=13.0C\r\n", 100.0) == []


def test_garbage_dropped() -> None:
    dec = WxtDecoder("w")
    assert dec.feed(b"\xff\xfe\r\nhello\r\n" + encode_wxt(1, 2, 900), 1.0)[0].temp_c == 1.0
    assert dec.stats.dropped == {"malformed": 2}


@pytest.mark.parametrize("junk", [b"0R0,Ta=1e400C\r\n", b"0R0,Ta=nanC\r\n", b"=,,==\r\n"])
def test_never_raises(junk: bytes) -> None:
    WxtDecoder("w").feed(junk, 0.0)
