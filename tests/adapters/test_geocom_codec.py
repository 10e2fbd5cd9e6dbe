"""GeoCOM request/reply codec and CRC-16/ARC."""

from __future__ import annotations

import pytest

from adapters.geocom import (
    crc16_arc,
    encode_reply,
    encode_request,
    parse_reply,
    parse_reply_ex,
    parse_request,
)


def test_crc16_arc_check_value() -> None:
    assert crc16_arc(b"123456789") == 0xBB3D


def test_request_format() -> None:
    assert encode_request(9013) == b"%R1Q,9013:\r\n"
    assert encode_request(2108, [100, 1], trid=7) == b"%R1Q,2108,7:100,1\r\n"
    assert encode_request(2148, [21.5], trid=3) == b"%R1Q,2148,3:21.5\r\n"
    r = encode_request(2108, [100, 1], trid=7, crc=True)
    head, _body = r.decode().rstrip().split(":")
    assert int(head.split(",")[3]) == crc16_arc(b"%R1Q,2108,7:100,1")


@pytest.mark.parametrize("crc", [False, True])
def test_round_trip(crc: bool) -> None:
    q = parse_request(encode_request(2108, [250, 1], trid=32767, crc=crc))
    assert q is not None and (q.rpc, q.trid, q.params) == (2108, 32767, (250, 1))
    assert q.crc_ok is (True if crc else None)
    vals = (1.2345678901234567, 1.5707963267948966, 187.12345678)
    p = parse_reply(encode_reply(1283, vals, trid=12, crc=crc))
    assert p is not None and (p.com_rc, p.trid, p.rc, p.values) == (0, 12, 1283, vals)
    s = parse_reply(encode_reply(0, ["ABC", 3], trid=1, crc=crc))
    assert s is not None and s.values == ("ABC", 3)
    e = parse_reply(encode_reply(0, trid=5, crc=crc))
    assert e is not None and e.values == ()


def test_bad_crc_and_malformed() -> None:
    good = encode_reply(0, [1.0, 2.0, 3.0], trid=4, crc=True)
    bad = good.replace(b":0,1.0", b":0,1.5")
    assert parse_reply_ex(bad) == "crc"
    assert parse_reply(b"%R1P,0:0") is None
    assert parse_reply(b"%R1Q,0,1:0") is None
    assert parse_reply(b"\xff%R1P,0,1:0") is None
    assert parse_request(b"%R1Q,abc:1") is None
    assert parse_reply(b"%R1P,0,1,99:0") is None  # a CRC that does not match


def test_never_raises_on_random_bytes() -> None:
    import random

    from adapters.geocom import GeoComCaptureDecoder, parse_request_ex

    rng = random.Random(8)
    good = [encode_request(2108, [100, 1], 3), encode_reply(0, [1.0, 2.0, 3.0], 3, crc=True)]
    dec = GeoComCaptureDecoder("ts", 0.01)
    for i in range(500):
        b = bytearray(rng.choice(good))
        for _ in range(rng.randint(1, 5)):
            b[rng.randrange(len(b))] = rng.randrange(256)
        parse_reply_ex(bytes(b))
        parse_request_ex(bytes(b))
        dec.feed(bytes(b), float(i), rng.choice(["rx", "tx"]))
    assert dec.stats.bytes > 0
