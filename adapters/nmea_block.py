"""A block of NMEA lines read by table: what ``parse_line`` gives each, several at once.

``parse_block(lines)`` reads the GGA, GST and RMC lines of the block, each type's lines
joined, through one regular expression each (the fields' layout, one ``findall`` per type),
their checksums as one ``numpy`` XOR per type; the result for a line is what
:func:`adapters.nmea_fields.parse_line` gives it, or None where the line is not in the common
layout the table describes (any other line, or in doubt), left to ``parse_line``.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from itertools import repeat

import numpy as np

from adapters.nmea_fields import HEX2, HHMM, KNOTS_TO_MPS, Sentence, date_ddmmyy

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
_HHMM_B = {k.encode(): v for k, v in HHMM.items()}
_HEX2_B = dict(HEX2)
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
    """``nmea_fields._latlon``'s ``deg + mins / 60.0``, negated for ``neg``, as IEEE doubles
    in numpy (the same operations, so the same values); None when one is beyond ``limit``."""
    n = len(deg)
    x = np.fromiter(map(int, deg), np.float64, n) + (
        np.fromiter(map(float, mins), np.float64, n) / 60.0
    )
    if (x > limit).any():
        return None
    out: list[float] = np.where(np.array(hemi) == neg, -x, x).tolist()
    return out


def _one_by_one(
    cols: Callable[[list[tuple[bytes, ...]]], list[Sentence | None]],
    rows: list[tuple[bytes, ...]],
) -> list[Sentence | None]:
    """A block in doubt (a time, position or date out of range somewhere): each row read on
    its own by ``cols``, so only the rows out of range come back None."""
    if len(rows) == 1:
        return [None]
    return [cols([g])[0] for g in rows]


def _gga_cols(rows: list[tuple[bytes, ...]]) -> list[Sentence | None]:
    tk, hhmm, ss, lad, lam, ns, lod, lom, ew, q, nsat, hdop, alt, sep, _ = zip(*rows, strict=True)
    tod = _tods(hhmm, ss)
    lat = _angles(lad, lam, ns, b"S", 90.0)
    lon = _angles(lod, lom, ew, b"W", 180.0)
    if tod is None or lat is None or lon is None:
        return _one_by_one(_gga_cols, rows)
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
        return _one_by_one(_gst_cols, rows)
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
        dates = [date_ddmmyy(d.decode("ascii")) for d in ddmmyy]
    except ValueError:
        dates = None
    if tod is None or lat is None or lon is None or dates is None:
        return _one_by_one(_rmc_cols, rows)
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
