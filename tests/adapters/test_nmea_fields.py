"""Field reading of single NMEA sentences: both readers, edge cases, reasons."""

from __future__ import annotations

import pytest

from adapters.nmea_fields import BadSentenceError, checksum, parse_line


def _s(body: str) -> bytes:
    return b"$" + body.encode() + b"*%02X" % checksum(body.encode())


GOOD_GGA = "GNGGA,120000,4500.0,N,00000.0,E,1,5,1,1,M,1,M,,"
GGA_FIELDS = ("type", "tod", "lat", "ns", "lon", "ew", "quality", "sats", "hdop")
GGA_FIELDS += ("alt", "alt_m", "sep", "sep_m", "age", "station")


def _gga(**bad: str) -> bytes:
    """GOOD_GGA with the fields ``bad`` (named as in GGA_FIELDS) in place of its own."""
    fields = dict(zip(GGA_FIELDS, GOOD_GGA.split(","), strict=True)) | bad
    return _s(",".join(fields.values()))


@pytest.mark.parametrize("fast", [True, False])
def test_hemispheres_and_units(fast: bool) -> None:
    s = parse_line(_s("GBGGA,000001.00,0130.0,S,00030.0,W,5,12,0.8,-5.5,M,10.0,M,,"), fast)
    assert (s.talker, s.type, s.quality, s.n_sats) == ("GB", "GGA", 5, 12)
    assert s.lat == pytest.approx(-1.5) and s.lon == pytest.approx(-0.5)
    assert s.alt_msl == -5.5 and s.geoid_sep == 10.0 and s.tod == 1.0
    r = parse_line(_s("BDRMC,235959.99,A,0000.0,N,18000.0,E,1.0,359.9,311299,,,F"), fast)
    assert r.speed == pytest.approx(1852 / 3600) and r.track == 359.9 and r.mode == "F"
    assert r.date is not None and r.date.isoformat() == "1999-12-31"
    v = parse_line(_s("GPVTG,,T,,M,,N,3.6,K,A"), fast)
    assert v.speed == pytest.approx(1.0) and v.track is None
    z = parse_line(_s("GNZDA,120000.00,29,02,2024,00,00"), fast)
    assert z.date is not None and z.date.isoformat() == "2024-02-29"


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        (_gga(tod="1200", lat="9130.0"), "malformed"),
        (_gga(lat="4560.0"), "malformed"),
        (_gga(ns="X"), "malformed"),
        (_gga(tod="250000"), "malformed"),
        (_s("GNGGA,120000,4500.0,N"), "malformed"),
        (_s("GNRMC,120000,A,4500.0,N,00000.0,E,1.0,,321399,,,A"), "malformed"),
        (_s("GNGSV,1,1,00"), "unsupported"),
        (_s("PUBX,00,1"), "unsupported"),
        (b"$GNGGA,1*ZZ", "checksum"),
        (b"$GNGGA,1*0", "checksum"),
        (b"$GNGGA,120000", "no_checksum"),
        (b"GNGGA*00", "malformed"),
        # the XOR of "GNGGA,1P" is 5: what int(.., 16) takes is taken (then the fields fail)
        (b"$GNGGA,1P*05", "malformed"),
        (b"$GNGGA,1P*+5", "malformed"),
        (b"$GNGGA,1P* 5", "malformed"),
        (b"$GNGGA,1P*5 ", "malformed"),
        (b"$GNGGA,1P*5", "checksum"),  # one digit: the length is wrong
        (_gga(tod="2400"), "malformed"),
        (_gga(tod="1260"), "malformed"),
        (_gga(tod="12000x"), "malformed"),
        (_gga(tod="120061.0"), "malformed"),
        (_gga(alt="inf"), "malformed"),
        (_gga(sep="nan"), "malformed"),
    ],
)
def test_refusals(line: bytes, reason: str) -> None:
    with pytest.raises(BadSentenceError, match=f"^{reason}$"):
        parse_line(line, True)


def test_folded_checksum_equals_the_byte_loop() -> None:
    import random

    from adapters.nmea_fields import checksum_reference

    rng = random.Random(5)
    for n in [*range(300), 511, 512, 513, 1024, 1025, 5000]:
        body = rng.randbytes(n)
        assert checksum(body) == checksum_reference(body), n


def test_an_empty_gga_is_read() -> None:
    s = parse_line(_s("GNGGA,,,,,,,,,,,,,,"), True)
    assert s.type == "GGA" and s.tod is None and s.lat is None


def test_time_of_day_table_equals_the_arithmetic() -> None:
    from adapters.nmea_fields import _tod, _tod_checked

    for hh in range(24):
        for mm in range(60):
            for ss in ("00", "59.99", "60.5", "07.123456"):
                s = f"{hh:02d}{mm:02d}{ss}"
                assert _tod(s) == _tod_checked(s)
