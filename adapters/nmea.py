"""NMEA 0183 GNSS sentences: a per-sentence decoder (gpsd TPV names), an epoch decoder.

The encoders are in :mod:`adapters.nmea_encode` (importable from here too). Framing is ours
(:class:`adapters.framing.LineFramer`, lines from the last ``$``), checksums are always checked.
Fields of single sentences are read either by pynmeagps (``fast=False``) or by the fast path
(:mod:`adapters.nmea_fields`) for the sentences FeedNav uses (GGA, GST, RMC, VTG, ZDA, HDT); the
tests check that both agree with gpsd's decoding of real receivers' logs.

:class:`NmeaSentenceDecoder` gives one dict per sentence (``feednav decode nmea``);
:class:`NmeaDecoder` assembles GGA + GST + RMC/VTG (+ ZDA) of one UTC time into one
:class:`fusion.types.GnssFix`, emitted as soon as the epoch holds every sentence type the
previous epoch had, or when the next epoch's first sentence arrives.

Epochs may arrive out of order (UDP): an epoch older than the newest one is assembled and
emitted all the same (its fix carries its own time, flagged ``reordered``), and the epoch
before the newest stays open for a sentence of it that comes after the next epoch's first.
"""

from __future__ import annotations

import datetime as _dt
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from adapters.framing import LineFramer
from adapters.nmea_block import parse_block
from adapters.nmea_encode import (
    UNIX_EPOCH,
    encode_gga,
    encode_gst,
    encode_rmc,
    encode_vtg,
    encode_zda,
)
from adapters.nmea_fields import (
    FAST_TYPES,
    KNOTS_TO_MPS,
    BadSentenceError,
    Sentence,
    check_frame,
    checksum,
    parse_fast,
    parse_line,
    parse_pynmeagps,
)
from adapters.stats import DecoderStats
from fusion.types import GnssFix

__all__ = [
    "FAST_TYPES",
    "KNOTS_TO_MPS",
    "BadSentenceError",
    "NmeaDecoder",
    "NmeaSentenceDecoder",
    "Sentence",
    "UtcDater",
    "check_frame",
    "checksum",
    "encode_gga",
    "encode_gst",
    "encode_rmc",
    "encode_vtg",
    "encode_zda",
    "iso_utc",
    "parse_fast",
    "parse_line",
    "parse_pynmeagps",
]

MAX_SENTENCE = 512
# blocks shorter than this go record by record (the table's fixed cost per block)
MIN_BLOCK = 8
# NMEA 0183 talkers of GNSS receivers (GPS, GLONASS, Galileo, BeiDou both ways, QZSS,
# NavIC, combined); the epoch decoder refuses fixes from any other talker.
GNSS_TALKERS = frozenset({"GP", "GL", "GA", "GB", "BD", "GQ", "GI", "GN"})
_EPOCH_ORDINAL = UNIX_EPOCH.date().toordinal()
_radians, _sin, _cos = math.radians, math.sin, math.cos
_DAY = 86400.0


# ------------------------------------------------------------------------------------- dating


class UtcDater:
    """Turn a sentence's time of day into POSIX seconds, using the last date seen.

    Dates come from RMC and ZDA; before the first one (or without any), the receive time's
    UTC day is used when ``t_rx`` is a real time, else the time of day cannot be dated.
    """

    def __init__(self) -> None:
        self.day_start: float | None = None
        self.last_dated: float | None = None

    def note_date(self, date: _dt.date, tod: float | None) -> None:
        """Remember a sentence's date (and time of day)."""
        self.day_start = (date.toordinal() - _EPOCH_ORDINAL) * _DAY
        self.last_dated = self.day_start + (tod if tod is not None else 0.0)

    def utc(self, tod: float, t_rx: float) -> float | None:
        """Return POSIX seconds for ``tod``, or None when no date is known."""
        if self.day_start is not None and self.last_dated is not None:
            t = self.day_start + tod
            if t < self.last_dated - _DAY / 2:
                t += _DAY
            elif t > self.last_dated + _DAY / 2:
                t -= _DAY
            return t
        if t_rx > 1e8:
            t = math.floor(t_rx / _DAY) * _DAY + tod
            if t > t_rx + _DAY / 2:
                t -= _DAY
            elif t < t_rx - _DAY / 2:
                t += _DAY
            return t
        return None


def iso_utc(t: float) -> str:
    """Return ``t`` as ISO UTC with milliseconds and a Z, like gpsd."""
    ms = round(t * 1000.0)
    d = UNIX_EPOCH + _dt.timedelta(milliseconds=ms)
    return d.strftime("%Y-%m-%dT%H:%M:%S.") + f"{ms % 1000:03d}Z"


def _valid_position(s: Sentence) -> bool:
    if s.lat is None or s.lon is None:
        return False
    if s.type == "GGA":
        # gpsd too takes a GGA with no satellites used as no fix (Hemisphere does this).
        return bool(s.quality) and bool(s.n_sats)
    if s.type == "RMC":
        return s.status == "A"
    return True


# ------------------------------------------------------------------------------------ decoders


# the Sentence fields a TPV dict has as they are: (gpsd's key, the field), in gpsd's order;
# gpsd spells two of them otherwise
_GPSD_KEY = {"geoid_sep": "geoidSep", "n_sats": "nSat"}
_TPV_FIELDS = tuple(
    (_GPSD_KEY.get(name, name), name)
    for name in [
        "geoid_sep",
        "quality",
        "n_sats",
        "hdop",
        "status",
        "mode",
        "speed",
        "track",
        "heading",
        "sigma_lat",
        "sigma_lon",
        "sigma_alt",
    ]
)


class NmeaSentenceDecoder:
    """Decode a byte stream into one dict per sentence, with gpsd's TPV field names.

    Keys (when the sentence has them): ``sentence``, ``talker``, ``time`` (ISO UTC),
    ``lat``, ``lon`` (deg), ``altHAE``, ``altMSL``, ``geoidSep`` (m), ``quality``, ``nSat``,
    ``hdop``, ``status``, ``mode``, ``speed`` (m/s), ``track``, ``heading`` (deg),
    ``sigma_lat``, ``sigma_lon``, ``sigma_alt`` (m). Positions of GGA with quality 0 or no
    satellites used and of RMC with status V are left out, as gpsd does.
    """

    def __init__(self, fast: bool = True, max_len: int = MAX_SENTENCE) -> None:
        self.fast = fast
        self.stats = DecoderStats()
        self.framer = LineFramer(max_len=max_len, start=b"$", stats=self.stats)
        self.dater = UtcDater()

    def feed(self, data: bytes, t_rx: float = 0.0) -> list[dict[str, Any]]:
        """Add ``data``; return one dict per complete, checked sentence."""
        self.stats.bytes += len(data)
        out: list[dict[str, Any]] = []
        for line in self.framer.feed(data):
            try:
                s = parse_line(line, self.fast)
            except BadSentenceError as e:
                if str(e) == "unsupported":
                    self.stats.flag("ignored")
                else:
                    self.stats.drop(str(e))
                continue
            self.stats.frames += 1
            out.append(self._to_dict(s, t_rx))
        return out

    def _to_dict(self, s: Sentence, t_rx: float) -> dict[str, Any]:
        if s.date is not None:
            self.dater.note_date(s.date, s.tod)
        d: dict[str, Any] = {"sentence": s.type, "talker": s.talker}
        if s.tod is not None:
            t = self.dater.utc(s.tod, t_rx)
            if t is not None:
                d["time"] = iso_utc(t)
                self.stats.last_t = t
        if _valid_position(s):
            d["lat"], d["lon"] = s.lat, s.lon
            if s.alt_msl is not None:
                d["altMSL"] = s.alt_msl
                if s.geoid_sep is not None:
                    d["altHAE"] = s.alt_msl + s.geoid_sep
        for key, name in _TPV_FIELDS:
            v = getattr(s, name)
            if v is not None:
                d[key] = v
        return d


@dataclass(slots=True)
class _Epoch:
    tod: float
    types: set[str] = field(default_factory=set)
    gga: Sentence | None = None
    gst: Sentence | None = None
    vel: Sentence | None = None
    t_rx: float = 0.0
    done: bool = False


# epochs assembled at once (the newest, the one before it, older ones that arrived late)
MAX_OPEN_EPOCHS = 4
_HALF_DAY = _DAY / 2


def _newer(a: float, b: float) -> bool:
    """Time of day ``a`` is after ``b`` (within half a day, across midnight)."""
    return 0.0 < (a - b) % _DAY < _HALF_DAY


class NmeaDecoder:
    """Assemble one antenna's sentences of each UTC epoch into :class:`GnssFix` es.

    Epochs without a usable GGA (no position, or quality 0) are dropped as ``no_fix``; a
    GGA that cannot be dated is dropped as ``no_date``; a sentence whose talker is not a
    GNSS one (:data:`GNSS_TALKERS`) as ``talker``. :meth:`flush` emits a pending epoch.

    An epoch is emitted as soon as it holds every sentence type the previous complete epoch
    had; an incomplete one when a newer epoch completes, or when the epoch after the next
    starts (the first epoch, before the sentence set is known: when the next one starts). A
    fix older than one already emitted is flagged ``reordered``; a sentence of an epoch that
    was already closed is dropped as ``late``.
    """

    def __init__(self, antenna: str, fast: bool = True, max_len: int = MAX_SENTENCE) -> None:
        self.antenna = antenna
        self.fast = fast
        self.stats = DecoderStats()
        self.framer = LineFramer(max_len=max_len, start=b"$", stats=self.stats)
        self.dater = UtcDater()
        self._cur: _Epoch | None = None  # the newest open epoch
        self._open: list[_Epoch] = []  # open epochs, the newest last
        self._closed: deque[float] = deque(maxlen=8)  # times of day of recently closed ones
        self._expected: set[str] | None = None
        self._pending_vel: Sentence | None = None
        self._newest_t = -math.inf  # the newest fix emitted

    def reset(self) -> None:
        """Forget partial lines and the open epochs (after a reconnect)."""
        self.framer.reset()
        self._cur = None
        self._open = []
        self._pending_vel = None

    def feed(self, data: bytes, t_rx: float) -> list[GnssFix]:
        """Add ``data`` received at ``t_rx``; return the fixes of the epochs it completed."""
        stats = self.stats
        stats.bytes += len(data)
        out: list[GnssFix] = []
        for line in self.framer.feed(data):
            try:
                s = parse_line(line, self.fast)
            except BadSentenceError as e:
                if str(e) == "unsupported":
                    stats.flag("ignored")
                else:
                    stats.drop(str(e))
                continue
            if s.talker not in GNSS_TALKERS:
                stats.drop("talker")  # not a satellite receiver's sentence
                continue
            stats.frames += 1
            self._add(s, t_rx, out)
        return out

    def feed_block(self, datas: Sequence[bytes], t_rxs: Sequence[float]) -> list[list[GnssFix]]:
        """``[self.feed(d, t) for d, t in zip(datas, t_rxs)]``, the sentences read by table.

        A chunk that is one whole ``\r\n``-terminated sentence (a datagram, as captured)
        while the framer holds nothing is read with the block's others by
        :func:`adapters.nmea_fields.parse_block`; the epochs are assembled from those
        sentences in the chunks' order as ``feed`` does. Any other chunk, and a sentence
        the table leaves out, goes through ``feed`` in its turn.
        """
        n = len(datas)
        if n < MIN_BLOCK or not self.fast or len(t_rxs) != n:
            return [self.feed(d, t) for d, t in zip(datas, t_rxs, strict=True)]
        max_len = self.framer.max_len
        lines = [
            d[:-2] if d.endswith(b"\r\n") and d.find(b"\n") == len(d) - 1 else b"" for d in datas
        ]
        sentences = parse_block(lines)
        framer = self.framer
        stats = self.stats
        out: list[list[GnssFix]] = []
        idle = framer.idle()  # (only feed changes it)
        for d, t_rx, line, s in zip(datas, t_rxs, lines, sentences, strict=True):
            if s is None or len(line) > max_len or not idle:
                out.append(self.feed(d, t_rx))
                idle = framer.idle()
                continue
            stats.bytes += len(d)
            fixes: list[GnssFix] = []
            if s.talker not in GNSS_TALKERS:
                stats.drop("talker")
            else:
                stats.frames += 1
                self._add(s, t_rx, fixes)
            out.append(fixes)
        return out

    def flush(self) -> list[GnssFix]:
        """Emit the open epoch, if it has not been emitted yet."""
        out: list[GnssFix] = []
        if self._open:
            newest = self._open[-1].tod
            for ep in sorted(self._open, key=lambda e: -((newest - e.tod) % _DAY)):
                self._finish(ep, out)
        self._open = []
        self._cur = None
        return out

    def _add(self, s: Sentence, t_rx: float, out: list[GnssFix]) -> None:
        typ = s.type
        tod = s.tod
        if s.date is not None:
            self.dater.note_date(s.date, tod)
        cur = self._cur
        if tod is None:
            if typ != "VTG":
                return
            if cur is None or cur.done:
                self._pending_vel = s
                return
        elif cur is None or abs(tod - cur.tod) > 1e-3:
            ep = self._other_epoch(tod, out)
            if ep is None:
                return
            cur = ep
        types = cur.types
        types.add(typ)
        cur.t_rx = t_rx
        if typ == "GGA":
            cur.gga = s
        elif typ == "GST":
            cur.gst = s
        elif typ == "RMC" or typ == "VTG":
            speed = s.speed
            usable = speed is not None and (s.track is not None or speed == 0.0)
            if usable and (cur.vel is None or typ == "RMC"):
                cur.vel = s
            if typ == "RMC" and s.status != "A":
                cur.vel = None
        if not cur.done:
            expected = self._expected
            if expected is not None and expected <= types:
                self._emit(cur, out)
                if len(self._open) > 1:
                    # the epochs before it have had their time
                    for ep in self._open[:]:
                        if ep is not cur and _newer(cur.tod, ep.tod):
                            self._close(ep, out, learn=False)

    def _other_epoch(self, tod: float, out: list[GnssFix]) -> _Epoch | None:
        """The epoch of a sentence that is not the newest epoch's: an open one, a new newest
        one (closing the older epochs but the one before it), or an older one arriving late
        (None when that epoch was closed already)."""
        cur = self._cur
        opened = self._open
        if cur is None or _newer(tod - 1e-3, cur.tod):
            # the usual case: the next epoch
            keep = cur if self._expected is not None else None
            for old in opened[:]:
                if old is not keep:
                    self._close(old, out)
            ep = self._cur = _Epoch(tod)
            if self._pending_vel is not None:
                ep.vel = self._pending_vel
                ep.types.add("VTG")
                self._pending_vel = None
            opened.append(ep)
            return ep
        for ep in opened:
            if abs(tod - ep.tod) <= 1e-3:
                return ep
        for t in self._closed:
            if abs(tod - t) <= 1e-3:
                self.stats.drop("late")
                return None
        ep = _Epoch(tod)  # an epoch older than the newest, arriving late
        opened.insert(len(opened) - 1, ep)
        if len(opened) > MAX_OPEN_EPOCHS:
            newest = opened[-1].tod
            self._close(max(opened, key=lambda e: (newest - e.tod) % _DAY), out)
        return ep

    def _close(self, ep: _Epoch, out: list[GnssFix], learn: bool = True) -> None:
        self._open.remove(ep)
        self._closed.append(ep.tod)
        self._finish(ep, out, learn)

    def _finish(self, ep: _Epoch, out: list[GnssFix], learn: bool = True) -> None:
        # the sentence set of an epoch closed in turn is what the next ones should hold (not
        # that of one closed early because a newer epoch came complete without it)
        if ep.gga is not None and learn:
            self._expected = set(ep.types)
        if not ep.done:
            self._emit(ep, out)

    def _emit(self, ep: _Epoch, out: list[GnssFix]) -> None:
        ep.done = True
        g = ep.gga
        if g is None:
            self.stats.drop("no_gga")
            return
        if not _valid_position(g) or g.lat is None or g.lon is None or g.alt_msl is None:
            self.stats.drop("no_fix")
            return
        t = self.dater.utc(ep.tod, ep.t_rx)
        if t is None:
            self.stats.drop("no_date")
            return
        sigma = None
        gst = ep.gst
        if gst is not None:
            s_lat, s_lon, s_alt = gst.sigma_lat, gst.sigma_lon, gst.sigma_alt
            if s_lat is not None and s_lon is not None and s_alt is not None:
                sigma = (float(s_lon or 0.0), float(s_lat or 0.0), float(s_alt or 0.0))
        vel = None
        v = ep.vel
        if v is not None:
            speed = v.speed
            if speed is not None:
                tr = _radians(v.track or 0.0)
                vel = (speed * _sin(tr), speed * _cos(tr))
        fix = GnssFix(
            t,
            self.antenna,
            g.lat,
            g.lon,
            g.alt_msl + (g.geoid_sep or 0.0),
            int(g.quality or 0),
            sigma,
            vel,
            g.n_sats or 0,
            ep.t_rx,
        )
        if t < self._newest_t - 1e-4:
            self.stats.flag("reordered")  # older than a fix already emitted
        else:
            self._newest_t = t
            self.stats.last_t = t
        out.append(fix)
