"""NMEA encoders against the decoders: round trips, epochs, checksums, bad input."""

from __future__ import annotations

import math
import random

import pytest

from adapters.nmea import (
    KNOTS_TO_MPS,
    NmeaDecoder,
    NmeaSentenceDecoder,
    checksum,
    encode_gga,
    encode_gst,
    encode_rmc,
    encode_vtg,
    encode_zda,
    iso_utc,
    parse_line,
)

T = 1582645930.35  # 2020-02-25 15:52:10.35 UTC
LAT, LON = 25.6529389123, 106.8565944456


def _epoch(
    t: float,
    lat: float = LAT,
    lon: float = LON,
    v: tuple[float, float] = (0.0097, -0.003),
    talker: str = "GN",
) -> bytes:
    speed = math.hypot(*v)
    track = math.degrees(math.atan2(v[0], v[1])) % 360.0
    return (
        encode_gga(t, lat, lon, 1138.7012, -30.25, 4, talker=talker)
        + encode_gst(t, 0.006, 0.005, 0.0085, talker=talker)
        + encode_rmc(t, lat, lon, speed, track, talker=talker)
        + encode_vtg(track, speed, talker=talker)
        + encode_zda(t, talker=talker)
    )


def test_sentences_are_well_formed() -> None:
    for s in _epoch(T).split(b"\r\n")[:-1]:
        assert s.startswith(b"$GN")
        body, cs = s[1:].split(b"*")
        assert int(cs, 16) == checksum(body) and cs == cs.upper()
    gga = encode_gga(T, LAT, -LON, 12.3456, 1.0, 5)
    f = gga.decode().split(",")
    assert f[1] == "155210.35" and f[2] == "2539.17633474" and f[3] == "N"
    assert f[4].startswith("10651.") and f[5] == "W" and f[6] == "5" and f[9] == "12.3456"
    assert len(f[2].split(".")[1]) == 8


def test_time_rounding_carries() -> None:
    s = parse_line(encode_gga(86399.999, 0.0, 0.0, 0.0, 0.0, 1).rstrip())
    assert s.tod == 0.0
    assert iso_utc(T) == "2020-02-25T15:52:10.350Z"


@pytest.mark.parametrize("fast", [True, False])
def test_sentence_round_trip(fast: bool) -> None:
    dec = NmeaSentenceDecoder(fast=fast)
    out = dec.feed(_epoch(T))
    assert [d["sentence"] for d in out] == ["GGA", "GST", "RMC", "VTG", "ZDA"]
    gga, gst, rmc, vtg, zda = out
    assert gga["lat"] == pytest.approx(LAT, abs=2e-10)
    assert gga["lon"] == pytest.approx(LON, abs=2e-10)
    assert gga["altMSL"] == pytest.approx(1138.7012, abs=1e-9)
    assert gga["altHAE"] == pytest.approx(1138.7012 - 30.25, abs=1e-9)
    assert gga["quality"] == 4 and "time" not in gga  # no date known yet
    assert gst["sigma_lat"] == 0.006 and gst["sigma_lon"] == 0.005 and gst["sigma_alt"] == 0.0085
    assert rmc["time"] == "2020-02-25T15:52:10.350Z" and rmc["mode"] == "R"
    assert rmc["speed"] == pytest.approx(math.hypot(0.0097, 0.003), abs=0.0005 * KNOTS_TO_MPS)
    assert vtg["track"] == pytest.approx(rmc["track"])
    assert zda["time"] == rmc["time"]
    again = dec.feed(encode_gga(T + 0.05, LAT, LON, 1.0, 0.0, 4))
    assert again[0]["time"] == "2020-02-25T15:52:10.400Z"


def test_epoch_decoder_assembles_one_fix_per_epoch() -> None:
    dec = NmeaDecoder("gnss3")
    fixes = []
    rng = random.Random(5)
    stream = b"".join(_epoch(T + 0.05 * k, LAT + 1e-7 * k) for k in range(40))
    pos = 0
    while pos < len(stream):
        n = rng.randint(1, 120)
        fixes += dec.feed(stream[pos : pos + n], T + pos * 1e-5)
        pos += n
    fixes += dec.flush()
    assert len(fixes) == 40
    for k, f in enumerate(fixes):
        assert f.antenna == "gnss3" and f.quality == 4 and f.n_sats == 20
        assert f.t == pytest.approx(T + 0.05 * k, abs=1e-6)
        assert f.lat_deg == pytest.approx(LAT + 1e-7 * k, abs=2e-10)
        assert f.h_m == pytest.approx(1138.7012 - 30.25, abs=1e-9)
        assert f.sigma_enu_m == (0.005, 0.006, 0.0085)
        assert f.vel_en_mps is not None
        assert f.vel_en_mps[0] == pytest.approx(0.0097, abs=6e-4)
        assert f.vel_en_mps[1] == pytest.approx(-0.003, abs=6e-4)
    # From the second epoch on the fix leaves with the epoch's last sentence, not later.
    assert dec.stats.dropped == {}


def test_epoch_emitted_when_complete() -> None:
    dec = NmeaDecoder("a")
    assert dec.feed(_epoch(T), 1.0) == []
    # The first epoch is closed by the second's first sentence; from then on the decoder
    # knows the epoch's sentence set and emits each epoch with its last sentence.
    assert [f.t_rx for f in dec.feed(_epoch(T + 0.05), 2.0)] == [1.0, 2.0]
    assert len(dec.feed(_epoch(T + 0.10), 3.0)) == 1
    assert dec.feed(encode_gga(T + 0.15, LAT, LON, 1.0, 0.0, 4), 4.0) == []


def test_gga_only_dated_by_receive_time() -> None:
    dec = NmeaDecoder("a")
    fixes = []
    for k in range(3):
        fixes += dec.feed(encode_gga(T + k, LAT, LON, 10.0, 1.0, 4, talker="GB"), T + k + 0.03)
    assert [f.t for f in fixes] == pytest.approx([T, T + 1, T + 2], abs=1e-6)


def test_bad_frames_counted_by_reason() -> None:
    good = encode_gga(T, LAT, LON, 10.0, 1.0, 4)
    bad_cs = good.replace(b"*", b"*0").replace(b"\r\n", b"")[:-1] + b"\r\n"
    flipped = good.replace(b"2539", b"2538")
    no_cs = good.split(b"*")[0] + b"\r\n"
    dec = NmeaSentenceDecoder()
    out = dec.feed(b"noise\r\n" + bad_cs + flipped + no_cs + b"$" + b"A" * 2000 + b"\r\n" + good)
    assert len(out) == 1
    assert dec.stats.dropped == {"garbage": 1, "checksum": 2, "no_checksum": 1, "oversize": 1}


def test_no_fix_quality_zero_and_invalid_rmc() -> None:
    dec = NmeaSentenceDecoder()
    out = dec.feed(b"$GPGGA,,,,,,0,,,,M,,M,,*66\r\n" + encode_gga(T, LAT, LON, 1.0, 0.0, 0))
    assert all("lat" not in d for d in out)
    ep = NmeaDecoder("a")
    ep.feed(encode_gga(T, LAT, LON, 1.0, 0.0, 0), T)
    assert len(ep.feed(encode_gga(T + 1, LAT, LON, 1.0, 0.0, 4), T + 1)) == 1
    assert ep.stats.dropped == {"no_fix": 1}


def test_never_raises_on_random_bytes() -> None:
    rng = random.Random(6)
    good = _epoch(T)
    dec = NmeaDecoder("a")
    sdec = NmeaSentenceDecoder()
    for _ in range(300):
        chunk = bytearray(good)
        for _ in range(rng.randint(0, 6)):
            chunk[rng.randrange(len(chunk))] = rng.randrange(256)
        dec.feed(bytes(chunk), T)
        sdec.feed(bytes(chunk))
    assert dec.stats.bytes == sdec.stats.bytes == 300 * len(good)
