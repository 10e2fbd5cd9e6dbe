"""Read the fields of one checked NMEA sentence: a fast path, and pynmeagps for reference.

``parse_line(line, fast)`` checks framing and checksum (XOR between ``$`` and ``*``, two hex
digits) and returns a :class:`Sentence` in SI units (speed m/s, angles deg), or raises
:class:`BadSentenceError` whose message is the reason (``checksum``, ``no_checksum``,
``malformed``, ``unsupported``). The fast path reads GGA, GST, RMC, VTG, ZDA and HDT about
eight times faster than pynmeagps; the tests check both against gpsd.

``parse_block(lines)`` reads a block of lines by table: the GGA, GST and RMC lines of the
block, each type's lines joined, through one regular expression each (the fields' layout,
one ``findall`` per type), their checksums as one ``numpy`` XOR per type; the result for a
line is what ``parse_line`` gives it, or None where the line is not in the common layout
the table describes (any other line, or in doubt), left to ``parse_line``.
"""

from __future__ import annotations

import datetime as _dt
import functools
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from itertools import repeat
from typing import Any

import numpy as np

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
_HEX2 = {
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
_HHMM = {f"{h:02d}{m:02d}": h * 3600.0 + m * 60.0 for h in range(24) for m in range(60)}


def _tod(s: str) -> float | None:
    base = _HHMM.get(s[:4])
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
def _date_ddmmyy(s: str) -> _dt.date | None:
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
    given = _HEX2.get(line[star + 1 : star + 3])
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
        s.date = _date_ddmmyy(f[8])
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


# ------------------------------------------------------------------------ block reading
# A field layout the fast path reads exactly as parse_fast does (every field parse_fast
# checks or converts is matched here in a form it accepts, so the conversions below give
# its values; the fields it ignores are matched as anything but , * $); a line out of
# layout is left to parse_line.
_TALKER = rb"([A-OQ-Z][A-Z])"  # two letters, not P (proprietary): check_frame's split
_TOD = rb"(\d{4})([0-5]\d\.\d+)"  # hhmm (checked by table) and ss.s < 60
_LAT = rb"(\d\d)([0-5]\d\.\d+),([NS])"
_LON = rb"(\d{3})([0-5]\d\.\d+),([EW])"
_NUM = rb"(\d+\.\d+)"
_SNUM = rb"(-?\d+\.\d+)"
_ANY = rb"[^*$,\n]*"
_REST = rb"(?:," + _ANY + rb")*"
_CK = rb"\*([0-9A-Fa-f]{2})$"
_LAYOUTS = {
    b"GGA": re.compile(
        rb"^\$" + _TALKER + rb"GGA," + _TOD + b"," + _LAT + b"," + _LON
        + rb",(\d),(\d+)," + _NUM + b"," + _SNUM + b"," + _ANY + b"," + _SNUM + _REST + _CK,
        re.M,
    ),
    b"GST": re.compile(
        rb"^\$" + _TALKER + rb"GST," + _TOD + rb",(\d+\.\d+|)," + _ANY + b"," + _ANY + b","
        + _ANY + b"," + _NUM + b"," + _NUM + b"," + _NUM + _REST + _CK,
        re.M,
    ),
    b"RMC": re.compile(
        rb"^\$" + _TALKER + rb"RMC," + _TOD + rb",([AV])," + _LAT + b"," + _LON + b","
        + _NUM + b"," + _NUM + rb",(\d{6})," + _ANY + b"," + _ANY + rb",([A-Z]?)" + _REST + _CK,
        re.M,
    ),
}  # fmt: skip
_HHMM_B = {k.encode(): v for k, v in _HHMM.items()}
_HEX2_B = dict(_HEX2)
_TALKERS: dict[bytes, str] = {}


def _talker(b: bytes) -> str:
    t = _TALKERS.get(b)
    if t is None:
        t = _TALKERS[b] = b.decode("ascii")
    return t


def _checksums_ok(text: bytes, lines: Sequence[bytes], given: Sequence[bytes]) -> list[bool]:
    """For each line of ``text`` (``lines`` joined with ``\\n``, each ``$...*HH``): its XOR
    between ``$`` and ``*`` equals the hex digits ``given``, all lines in one reduceat."""
    m = len(lines)
    lens = np.fromiter(map(len, lines), np.int64, m)
    starts = np.zeros(m, np.int64)
    np.cumsum(lens[:-1] + 1, out=starts[1:])
    idx = np.empty(2 * m, np.int64)
    idx[0::2] = starts + 1
    idx[1::2] = starts + lens - 3
    x = np.bitwise_xor.reduceat(np.frombuffer(text, np.uint8), idx)[0::2].tolist()
    hexes = _HEX2_B
    return [c == hexes[h] for c, h in zip(x, given, strict=True)]


def _when_where(
    hhmm: bytes, lad: bytes, lam: bytes, ns: bytes, lod: bytes, lom: bytes, ew: bytes
) -> tuple[float, float, float] | None:
    """The hour and minute's seconds of the day and the signed degrees of latitude and
    longitude, from the table's fields (None: a time or position out of range)."""
    base = _HHMM_B.get(hhmm)
    if base is None:
        return None
    lat = int(lad) + float(lam) / 60.0
    lon = int(lod) + float(lom) / 60.0
    if lat > 90.0 or lon > 180.0:
        return None
    return (base, -lat if ns == b"S" else lat, -lon if ew == b"W" else lon)


def _gga(g: tuple[bytes, ...]) -> Sentence | None:
    tk, hhmm, ss, lad, lam, ns, lod, lom, ew, q, nsat, hdop, alt, sep, _ = g
    tll = _when_where(hhmm, lad, lam, ns, lod, lom, ew)
    if tll is None:
        return None
    base, lat, lon = tll
    return Sentence(
        _talker(tk), "GGA", base + float(ss), None, lat, lon, float(alt), float(sep),
        int(q), int(nsat), float(hdop),
    )  # fmt: skip


def _gst(g: tuple[bytes, ...]) -> Sentence | None:
    tk, hhmm, ss, rms, s_lat, s_lon, s_alt, _ = g
    base = _HHMM_B.get(hhmm)
    if base is None:
        return None
    s = Sentence(_talker(tk), "GST", base + float(ss))
    s.extra["rms"] = float(rms) if rms else None
    s.sigma_lat = float(s_lat)
    s.sigma_lon = float(s_lon)
    s.sigma_alt = float(s_alt)
    return s


def _rmc(g: tuple[bytes, ...]) -> Sentence | None:
    tk, hhmm, ss, status, lad, lam, ns, lod, lom, ew, kn, track, ddmmyy, mode, _ = g
    tll = _when_where(hhmm, lad, lam, ns, lod, lom, ew)
    if tll is None:
        return None
    base, lat, lon = tll
    try:
        date = _date_ddmmyy(ddmmyy.decode("ascii"))
    except ValueError:
        return None  # parse_line's to refuse
    s = Sentence(_talker(tk), "RMC", base + float(ss), date, lat, lon)
    s.status = "A" if status == b"A" else "V"
    s.speed = float(kn) * KNOTS_TO_MPS
    s.track = float(track)
    s.mode = mode.decode("ascii") if mode else None
    return s


_BUILD: dict[bytes, Callable[[tuple[bytes, ...]], Sentence | None]] = {
    b"GGA": _gga,
    b"GST": _gst,
    b"RMC": _rmc,
}
_NONE = repeat(None)
_STATUS = {b"A": "A", b"V": "V"}
_MODES: dict[bytes, str | None] = {b"": None}


def _mode(b: bytes) -> str | None:
    m = _MODES.get(b, b"")
    if m == b"":
        m = _MODES[b] = b.decode("ascii")
    return m if isinstance(m, str) else None


def _tods(hhmm: Sequence[bytes], ss: Sequence[bytes]) -> list[float] | None:
    bases = list(map(_HHMM_B.get, hhmm))
    if None in bases:
        return None
    out: list[float] = (np.array(bases) + np.fromiter(map(float, ss), np.float64, len(ss))).tolist()
    return out


def _angles(
    deg: Sequence[bytes], mins: Sequence[bytes], hemi: Sequence[bytes], neg: bytes, limit: float
) -> list[float] | None:
    """``_latlon``'s ``deg + mins / 60.0``, negated for ``neg``, as IEEE doubles in numpy
    (the same operations, so the same values); None when one is beyond ``limit``."""
    n = len(deg)
    x = np.fromiter(map(int, deg), np.float64, n) + (
        np.fromiter(map(float, mins), np.float64, n) / 60.0
    )
    if (x > limit).any():
        return None
    out: list[float] = np.where(np.array(hemi) == neg, -x, x).tolist()
    return out


def _gga_cols(rows: list[tuple[bytes, ...]]) -> list[Sentence | None]:
    tk, hhmm, ss, lad, lam, ns, lod, lom, ew, q, nsat, hdop, alt, sep, _ = zip(*rows, strict=True)
    tod = _tods(hhmm, ss)
    lat = _angles(lad, lam, ns, b"S", 90.0)
    lon = _angles(lod, lom, ew, b"W", 180.0)
    if tod is None or lat is None or lon is None:
        return [_gga(g) for g in rows]  # the ones in doubt, row by row
    return list(
        map(
            Sentence, map(_talker, tk), repeat("GGA"), tod, _NONE, lat, lon, map(float, alt),
            map(float, sep), map(int, q), map(int, nsat), map(float, hdop),
        )
    )  # fmt: skip


def _gst_cols(rows: list[tuple[bytes, ...]]) -> list[Sentence | None]:
    tk, hhmm, ss, rms, s_lat, s_lon, s_alt, _ = zip(*rows, strict=True)
    tod = _tods(hhmm, ss)
    if tod is None:
        return [_gst(g) for g in rows]
    extra = [{"rms": float(r) if r else None} for r in rms]
    nones = [_NONE] * 13  # date .. heading
    return list(
        map(
            Sentence, map(_talker, tk), repeat("GST"), tod, *nones, map(float, s_lat),
            map(float, s_lon), map(float, s_alt), extra,
        )
    )  # fmt: skip


def _rmc_cols(rows: list[tuple[bytes, ...]]) -> list[Sentence | None]:
    tk, hhmm, ss, status, lad, lam, ns, lod, lom, ew, kn, track, ddmmyy, mode, _ = zip(
        *rows, strict=True
    )
    tod = _tods(hhmm, ss)
    lat = _angles(lad, lam, ns, b"S", 90.0)
    lon = _angles(lod, lom, ew, b"W", 180.0)
    try:
        dates = [_date_ddmmyy(d.decode("ascii")) for d in ddmmyy]
    except ValueError:
        dates = None
    if tod is None or lat is None or lon is None or dates is None:
        return [_rmc(g) for g in rows]
    nones = [_NONE] * 5  # alt_msl .. hdop
    return list(
        map(
            Sentence, map(_talker, tk), repeat("RMC"), tod, dates, lat, lon, *nones,
            map(_STATUS.__getitem__, status), map(_mode, mode),
            [float(k) * KNOTS_TO_MPS for k in kn], map(float, track),
        )
    )  # fmt: skip


_BUILD_COLS: dict[bytes, Callable[[list[tuple[bytes, ...]]], list[Sentence | None]]] = {
    b"GGA": _gga_cols,
    b"GST": _gst_cols,
    b"RMC": _rmc_cols,
}


def parse_block(lines: Sequence[bytes]) -> list[Sentence | None]:
    """``parse_line(line)`` of each line (no terminator) in the common layouts, by table;
    None where the line is out of layout, or would be refused: ``parse_line`` decides."""
    out: list[Sentence | None] = [None] * len(lines)
    by_type: dict[bytes, list[int]] = {}
    for i, line in enumerate(lines):
        idx = by_type.get(line[3:6])
        if idx is None:
            by_type[line[3:6]] = [i]
        else:
            idx.append(i)
    for typ, idx in by_type.items():
        layout = _LAYOUTS.get(typ)
        if layout is None:
            continue
        group = [lines[i] for i in idx]
        text = b"\n".join(group)
        # (check_frame refuses non-ASCII, the patterns' "anything" does not)
        is_ascii = text.isascii()
        found: list[tuple[bytes, ...] | None] = list(layout.findall(text)) if is_ascii else []
        if len(found) != len(group):  # some lines out of layout: which, line by line
            found = [
                m.groups() if line.isascii() and (m := layout.match(line)) else None
                for line in group
            ]
            keep = [k for k, g in enumerate(found) if g is not None]
            if not keep:
                continue
            sub = [group[k] for k in keep]
            oks = dict(
                zip(
                    keep,
                    _checksums_ok(b"\n".join(sub), sub, [g[-1] for g in found if g]),
                    strict=True,
                )
            )
        else:
            oks = dict(enumerate(_checksums_ok(text, group, [g[-1] for g in found if g])))
        rows: list[tuple[bytes, ...]] = []
        where: list[int] = []
        for k, (i, g) in enumerate(zip(idx, found, strict=True)):
            if g is not None and oks[k]:
                rows.append(g)
                where.append(i)
        if rows:
            for i, s in zip(where, _BUILD_COLS[typ](rows), strict=True):
                out[i] = s
    return out
