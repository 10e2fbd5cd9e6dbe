"""NMEA read by table (parse_block, NmeaDecoder.feed_block) gives what line by line gives."""

from __future__ import annotations

import random

import pytest

from adapters.nmea import (
    MIN_BLOCK,
    NmeaDecoder,
    encode_gga,
    encode_gst,
    encode_rmc,
    encode_vtg,
    encode_zda,
)
from adapters.nmea_block import parse_block
from adapters.nmea_fields import BadSentenceError, checksum, parse_line
from tests.adapters.blocks import fed_in_blocks

T0 = 1582615810.0


def _resum(body: bytes) -> bytes:
    return b"$" + body + b"*%02X\r\n" % checksum(body)


def _mutate(rng: random.Random, s: bytes) -> bytes:
    """One sentence changed in a way the table must leave to parse_line, or read alike."""
    body = s[1 : s.rindex(b"*")]
    f = body.split(b",")
    r = rng.randrange(14)
    if r == 0:
        return s[:-4] + b"00\r\n"  # checksum wrong
    if r == 1:
        return s[:-4] + s[-4:-2].lower() + b"\r\n"  # lower-case hex: accepted
    if r == 2 and len(f) > 3:
        f[rng.randrange(1, len(f))] = b""  # an empty field
    elif r == 3 and len(f) > 2:
        f[2] = b"9" + f[2]  # a latitude of three degree digits, or a longer field
    elif r == 4:
        f[0] = b"PX" + f[0][2:]  # proprietary / another talker
    elif r == 5:
        f[0] = b"QZ" + f[0][2:]  # not a GNSS talker: dropped as talker
    elif r == 6 and len(f) > 1:
        f[1] = rng.choice((b"256099.00", b"256010.00", b"240010.00"))  # no such time of day
    elif r == 7 and len(f) > 4:
        f[3] = b"S" if f[3] == b"N" else f[3]
        f[-1] = f[-1] + b"x"
    elif r == 8 and len(f) > 9:
        f[9] = b"310299"  # 31 February
    elif r == 9:
        f.append(b"extra")
    elif r == 10 and len(f) > 2:
        f[2] = f[2].replace(b".", b"\xc3\xa9")  # not ASCII
    elif r == 11 and len(f) > 2:
        f[2] = b"9500.0000"  # beyond 90 degrees
    elif r == 12 and len(f) > 5:
        f[5] = b"1" + f[5][1:] if f[5][:1] == b"0" else b"18100.0"
    else:
        f[-1] = f[-1] + b"inf"
    return _resum(b",".join(f))


def _stream(rng: random.Random, epochs: int) -> list[tuple[bytes, float]]:
    out: list[tuple[bytes, float]] = []
    later: list[tuple[bytes, float]] = []
    for k in range(epochs):
        t = T0 + 0.05 * k
        lat = rng.choice((25.65, -33.9, 0.01)) + rng.uniform(-1e-4, 1e-4)
        lon = rng.choice((106.85, -70.6, 179.99)) + rng.uniform(-1e-4, 1e-4)
        sents = [
            encode_gga(t, lat, lon, 1013.3 + rng.uniform(-1, 1), -30.0, rng.choice((4, 4, 5, 0))),
            encode_gst(t, 0.006, 0.007, 0.0085),
            encode_rmc(t, lat, lon, rng.uniform(0, 2), rng.uniform(0, 360)),
        ]
        if rng.random() < 0.1:
            sents[2] = encode_vtg(rng.uniform(0, 360), 0.5)
        if rng.random() < 0.05:
            sents.append(encode_zda(t))
        if rng.random() < 0.05:
            sents.pop(rng.randrange(len(sents)))
        sents = [_mutate(rng, s) if rng.random() < 0.04 else s for s in sents]
        t_rx = t + 0.05
        r = rng.random()
        if r < 0.03:
            out.append((b"".join(sents), t_rx))  # one chunk, several sentences
        elif r < 0.06:
            whole = b"".join(sents)
            cut = rng.randrange(1, len(whole))
            out += [(whole[:cut], t_rx), (whole[cut:], t_rx + 0.001)]  # split anywhere
        elif r < 0.08:
            later += [(s, t_rx) for s in sents]  # an epoch arriving late
        elif r < 0.09:
            out.append((b"garbage\r\n", t_rx))
        elif r < 0.095:
            out.append((b"$" + b"9" * 600 + b"\r\n", t_rx))  # oversize
        elif r < 0.1:
            out.append((sents[0].rstrip(b"\r\n") + b"\n", t_rx))  # no CR
        else:
            out += [(s, t_rx + 0.001 * j) for j, s in enumerate(sents)]
        if later and rng.random() < 0.3:
            out += later
            later = []
    return out


def _lines(chunks: list[tuple[bytes, float]]) -> list[bytes]:
    return [d[:-2] for d, _ in chunks if d.endswith(b"\r\n") and d.count(b"\n") == 1]


@pytest.mark.parametrize("seed", range(6))
def test_parse_block_equals_parse_line(seed: int) -> None:
    rng = random.Random(seed)
    lines = _lines(_stream(rng, 600))
    got = parse_block(lines)
    n_fast = 0
    for line, s in zip(lines, got, strict=True):
        try:
            want = parse_line(line)
        except BadSentenceError:
            assert s is None, line
            continue
        if s is not None:
            n_fast += 1
            assert s == want, line
    assert n_fast > 0.8 * len(lines)


@pytest.mark.parametrize("seed", range(6))
def test_feed_block_equals_feed(seed: int) -> None:
    rng = random.Random(100 + seed)
    chunks = _stream(rng, 1500)
    one, blk = NmeaDecoder("gnss1"), NmeaDecoder("gnss1")
    want = [one.feed(d, t) for d, t in chunks]
    got = fed_in_blocks(blk.feed_block, chunks, rng, (1, MIN_BLOCK - 1, MIN_BLOCK, 40, 200))
    assert got == want
    assert sum(map(len, got)) > 1000
    assert blk.stats.as_dict() == one.stats.as_dict()
    assert blk.stats.dropped  # the mutations were met
    assert blk.flush() == one.flush()
    assert (blk._expected, list(blk._closed), blk._newest_t) == (
        one._expected,
        list(one._closed),
        one._newest_t,
    )
