"""Read the fields of one checked NMEA sentence: a fast path, and pynmeagps for reference.

``parse_line(line, fast)`` checks framing and checksum (XOR between ``$`` and ``*``, two hex
digits) and returns a :class:`Sentence` in SI units (speed m/s, angles deg), or raises
:class:`BadSentenceError` whose message is the reason (``checksum``, ``no_checksum``,
``malformed``, ``unsupported``). The fast path reads GGA, GST, RMC, VTG, ZDA and HDT about
eight times faster than pynmeagps; the tests check both against gpsd.

A block of lines is read by table in :mod:`adapters.nmea_block`.
"""

from __future__ import annotations

import datetime as _dt
import functools
import math
from dataclasses import dataclass, field
from typing import Any

KNOTS_TO_MPS = 1852.0 / 3600.0
# the sentences read, each with the fields (after the address) parse_fast needs at the least
_MIN_FIELDS = {"GGA": 11, "RMC": 9, "GST": 8, "VTG": 7, "ZDA": 4, "HDT": 1}
FAST_TYPES = frozenset(_MIN_FIELDS)


def checksum_reference(body: bytes) -> int:
    """Return the XOR of ``body``, byte by byte, straight from the definition."""
    c = 0
    for b in body:
        c ^= b
    return c


def checksum(body: bytes) -> int:
    """Return the XOR of ``body`` (the bytes between ``$`` and ``*``).

    ``body`` read as one little-endian integer and folded onto itself: after
    ``x ^= x >> 8 * h`` for h = H/2, H/4, ..., 1 (H a power of two >= the length), the lowest
    byte is the XOR of all H bytes. Several times faster than the byte loop.
    """
    n = len(body)
    x = int.from_bytes(body, "little")
    if n > 64:
        if n > 128:
            h = 128
            while h < n:
                h <<= 1
            while h > 128:
                h >>= 1
                x ^= x >> (8 * h)
        x ^= x >> 512
    x ^= x >> 256
    x ^= x >> 128
    x ^= x >> 64
    x ^= x >> 32
    x ^= x >> 16
    x ^= x >> 8
    return x & 0xFF


# the two hex digits after "*", in any case, and their value (what int(.., 16) gives)
HEX2 = {
    (a + b).encode(): int(a + b, 16)
    for a in "0123456789abcdefABCDEF"
    for b in "0123456789abcdefABCDEF"
}


@dataclass(slots=True)
class Sentence:
    """One checked sentence's fields in SI units; None where the field was empty."""

    talker: str
    type: str
    tod: float | None = None
    date: _dt.date | None = None
    lat: float | None = None
    lon: float | None = None
    alt_msl: float | None = None
    geoid_sep: float | None = None
    quality: int | None = None
    n_sats: int | None = None
    hdop: float | None = None
    status: str | None = None
    mode: str | None = None
    speed: float | None = None
    track: float | None = None
    heading: float | None = None
    sigma_lat: float | None = None
    sigma_lon: float | None = None
    sigma_alt: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)


class BadSentenceError(ValueError):
    """A frame refused, with the reason as its message."""


def _f(s: str) -> float | None:
    if not s:
        return None
    v = float(s)
    if v - v != 0.0:  # inf or nan (v - v is 0.0 exactly for every finite v)
        raise BadSentenceError("malformed")
    return v


# "hhmm" of every valid hour and minute -> hh * 3600.0 + mm * 60.0
HHMM = {f"{h:02d}{m:02d}": h * 3600.0 + m * 60.0 for h in range(24) for m in range(60)}


def _tod(s: str) -> float | None:
    base = HHMM.get(s[:4])
    if base is None or not s[4:6].isdigit():
        return _tod_checked(s)  # empty, or refused there
    ss = float(s[4:])
    if not 0.0 <= ss < 61.0:
        raise BadSentenceError("malformed")
    return base + ss


def _tod_checked(s: str) -> float | None:
    if not s:
        return None
    if len(s) < 6 or not s[:6].isdigit():
        raise BadSentenceError("malformed")
    hh, mm, ss = int(s[0:2]), int(s[2:4]), float(s[4:])
    if hh > 23 or mm > 59 or not 0.0 <= ss < 61.0:
        raise BadSentenceError("malformed")
    return hh * 3600.0 + mm * 60.0 + ss


# the degrees of a latitude or longitude as written ("7", "07", "007" ... "180") -> int
_DEG = {f"{d:0{w}d}": d for w in (1, 2, 3) for d in range(181)}


def _latlon(v: str, hemi: str, deg_digits: int, limit: float) -> float | None:
    if not v:
        return None
    dot = v.find(".")
    split = (dot if dot >= 0 else len(v)) - 2
    if split < 1 or split > deg_digits:
        raise BadSentenceError("malformed")
    d = v[:split]
    deg = _DEG.get(d)
    if deg is None:  # beyond 180, or what else int() takes ("+7", " 7")
        deg = int(d)
    mins = float(v[split:])
    if not 0.0 <= mins < 60.0:
        raise BadSentenceError("malformed")
    x = deg + mins / 60.0
    if hemi == "S" or hemi == "W":
        x = -x
    elif hemi != "N" and hemi != "E":
        raise BadSentenceError("malformed")
    if abs(x) > limit:
        raise BadSentenceError("malformed")
    return x


@functools.lru_cache(maxsize=16)  # a receiver sends the same date all day
def date_ddmmyy(s: str) -> _dt.date | None:
    if not s:
        return None
    if len(s) != 6 or not s.isdigit():
        raise BadSentenceError("malformed")
    yy = int(s[4:6])
    return _dt.date(2000 + yy if yy < 80 else 1900 + yy, int(s[2:4]), int(s[0:2]))


def check_frame(line: bytes) -> tuple[str, str, list[str]]:
    """Check framing and checksum of one line; return (talker, type, fields after the address)."""
    if not line.startswith(b"$") or len(line) < 7:
        raise BadSentenceError("malformed")
    star = line.rfind(b"*")
    if star < 0:
        raise BadSentenceError("no_checksum")
    given = HEX2.get(line[star + 1 : star + 3])
    if given is None:  # not two hex digits: what else int() takes (" 7", "+7", "7")
        try:
            given = int(line[star + 1 : star + 3], 16)
        except ValueError:
            raise BadSentenceError("checksum") from None
    body = line[1:star]
    if len(line) != star + 3 or given != checksum(body):
        raise BadSentenceError("checksum")
    try:
        text = body.decode("ascii")
    except UnicodeDecodeError:
        raise BadSentenceError("malformed") from None
    parts = text.split(",")
    addr = parts[0]
    if addr.startswith("P") or len(addr) != 5:
        return addr[:1], addr, parts[1:]
    return addr[:2], addr[2:], parts[1:]


def parse_fast(talker: str, typ: str, f: list[str]) -> Sentence:
    """Read the fields of a checked GGA/GST/RMC/VTG/ZDA/HDT sentence."""
    need = _MIN_FIELDS.get(typ)
    if need is None:
        raise BadSentenceError("unsupported")
    n = len(f)
    if n < need:
        raise BadSentenceError("malformed")
    s = Sentence(talker, typ)
    if typ == "GGA":
        s.tod = _tod(f[0])
        s.lat = _latlon(f[1], f[2], 2, 90.0)
        s.lon = _latlon(f[3], f[4], 3, 180.0)
        q, ns = f[5], f[6]
        s.quality = int(q) if q else None
        s.n_sats = int(ns) if ns else None
        s.hdop = _f(f[7])
        s.alt_msl = _f(f[8])
        s.geoid_sep = _f(f[10])
    elif typ == "RMC":
        s.tod = _tod(f[0])
        s.status = f[1] or None
        s.lat = _latlon(f[2], f[3], 2, 90.0)
        s.lon = _latlon(f[4], f[5], 3, 180.0)
        kn = _f(f[6])
        s.speed = None if kn is None else kn * KNOTS_TO_MPS
        s.track = _f(f[7])
        s.date = date_ddmmyy(f[8])
        s.mode = f[11] if n > 11 and f[11] else None
    elif typ == "GST":
        s.tod = _tod(f[0])
        s.extra["rms"] = _f(f[1])
        s.sigma_lat = _f(f[5])
        s.sigma_lon = _f(f[6])
        s.sigma_alt = _f(f[7])
    elif typ == "VTG":
        s.track = _f(f[0])
        kn = _f(f[4])
        if kn is not None:
            s.speed = kn * KNOTS_TO_MPS
        else:
            kmh = _f(f[6])
            s.speed = None if kmh is None else kmh / 3.6
        s.mode = f[8] if n > 8 and f[8] else None
    elif typ == "ZDA":
        s.tod = _tod(f[0])
        if f[1] and f[2] and f[3]:
            s.date = _dt.date(int(f[3]), int(f[2]), int(f[1]))
    else:  # HDT
        s.heading = _f(f[0])
    return s


def _opt(v: Any) -> Any:
    return None if v == "" else v


def parse_pynmeagps(line: bytes, talker: str, typ: str) -> Sentence:
    """Read the fields of a checked sentence with pynmeagps."""
    from pynmeagps import NMEAReader

    if typ not in FAST_TYPES:
        raise BadSentenceError("unsupported")
    try:
        m = NMEAReader.parse(line + b"\r\n")
    except Exception:
        raise BadSentenceError("malformed") from None
    s = Sentence(talker, typ)

    def tod_of(t: Any) -> float | None:
        t = _opt(t)
        if t is None:
            return None
        return float(t.hour * 3600.0 + t.minute * 60.0 + t.second + t.microsecond * 1e-6)

    if typ == "GGA":
        s.tod = tod_of(m.time)
        s.lat, s.lon = _opt(m.lat), _opt(m.lon)
        s.quality = _opt(m.quality)
        s.n_sats = _opt(m.numSV)
        s.hdop = _opt(m.HDOP)
        s.alt_msl = _opt(m.alt)
        s.geoid_sep = _opt(m.sep)
    elif typ == "RMC":
        s.tod = tod_of(m.time)
        s.status = _opt(m.status)
        s.lat, s.lon = _opt(m.lat), _opt(m.lon)
        kn = _opt(m.spd)
        s.speed = None if kn is None else kn * KNOTS_TO_MPS
        s.track = _opt(m.cog)
        s.date = _opt(m.date)
        s.mode = _opt(getattr(m, "posMode", None))
    elif typ == "VTG":
        s.track = _opt(m.cogt)
        kn = _opt(m.sogn)
        if kn is not None:
            s.speed = kn * KNOTS_TO_MPS
        else:
            kmh = _opt(m.sogk)
            s.speed = None if kmh is None else kmh / 3.6
        s.mode = _opt(getattr(m, "posMode", None))
    elif typ == "GST":
        s.tod = tod_of(m.time)
        s.extra["rms"] = _opt(m.rangeRms)
        s.sigma_lat, s.sigma_lon, s.sigma_alt = _opt(m.stdLat), _opt(m.stdLong), _opt(m.stdAlt)
    elif typ == "ZDA":
        s.tod = tod_of(m.time)
        d, mo, y = _opt(m.day), _opt(m.month), _opt(m.year)
        if d and mo and y:
            s.date = _dt.date(int(y), int(mo), int(d))
    elif typ == "HDT":
        s.heading = _opt(getattr(m, "headingT", None))
    for name in ("lat", "lon", "alt_msl", "speed", "track"):
        v = getattr(s, name)
        if v is not None and not math.isfinite(float(v)):
            raise BadSentenceError("malformed")
    return s


def parse_line(line: bytes, fast: bool = True) -> Sentence:
    """Check and read one sentence (no terminator); raise BadSentenceError with a reason."""
    talker, typ, fields = check_frame(line)
    try:
        if fast:
            return parse_fast(talker, typ, fields)
        return parse_pynmeagps(line, talker, typ)
    except BadSentenceError:
        raise
    except (ValueError, IndexError, OverflowError):
        raise BadSentenceError("malformed") from None
