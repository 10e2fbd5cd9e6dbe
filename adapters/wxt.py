"""Vaisala WXT-style composite weather messages: encode and decode.

``0R0,Ta=15.2C,Ua=80.1P,Pa=898.2H\\r\\n``: address and command, then ``name=value unit``
pairs. Ta air temperature (C), Ua relative humidity (P), Pa pressure (H = hPa); other pairs
are ignored, ``#`` in place of a value means invalid.
"""

from __future__ import annotations

import math

from adapters.framing import LineFramer
from adapters.stats import DecoderStats
from fusion.types import WeatherSample

_RANGES = {"Ta": (-60.0, 70.0), "Ua": (0.0, 100.0), "Pa": (500.0, 1200.0)}
_UNITS = {"Ta": "C", "Ua": "P", "Pa": "H"}


def encode_wxt(
    temp_c: float, humidity_pct: float, pressure_hpa: float, address: str = "0"
) -> bytes:
    """Return one composite data message ``<a>R0,Ta=..C,Ua=..P,Pa=..H`` with CRLF."""
    return (
        f"{address}R0,Ta={temp_c:.1f}C,Ua={humidity_pct:.1f}P,Pa={pressure_hpa:.1f}H\r\n"
    ).encode("ascii")


class WxtDecoder:
    """Decode WXT messages into :class:`WeatherSample` s.

    A message that updates any of Ta, Ua, Pa gives a sample once all three are known; a
    value older than ``max_age_s`` is forgotten. Invalid (``#``) and out-of-range values are
    counted in ``stats.flagged`` and not used; a line that is not a WXT message is dropped.
    """

    def __init__(self, station: str, max_age_s: float = 60.0, max_len: int = 512) -> None:
        self.station = station
        self.max_age_s = max_age_s
        self.stats = DecoderStats()
        self.framer = LineFramer(max_len=max_len, stats=self.stats)
        self._vals: dict[str, tuple[float, float]] = {}

    def feed(self, data: bytes, t_rx: float) -> list[WeatherSample]:
        """Add ``data`` received at ``t_rx``; return the samples it completed."""
        self.stats.bytes += len(data)
        out: list[WeatherSample] = []
        for line in self.framer.feed(data):
            s = self._line(line, t_rx)
            if s is not None:
                out.append(s)
        return out

    def _line(self, line: bytes, t_rx: float) -> WeatherSample | None:
        try:
            text = line.decode("ascii").strip()
        except UnicodeDecodeError:
            self.stats.drop("malformed")
            return None
        if not text:
            return None
        parts = text.split(",")
        head = parts[0]
        if len(head) < 3 or head[1] != "R" or not head[0].isalnum():
            self.stats.drop("malformed")
            return None
        updated = False
        for p in parts[1:]:
            name, eq, raw = p.partition("=")
            if not eq or name not in _UNITS:
                continue
            if not raw or raw[0] == "#" or raw[-1] != _UNITS[name]:
                self.stats.flag(f"invalid_{name}")
                continue
            try:
                v = float(raw[:-1])
            except ValueError:
                self.stats.flag(f"invalid_{name}")
                continue
            lo, hi = _RANGES[name]
            if not math.isfinite(v) or not lo <= v <= hi:
                self.stats.flag(f"range_{name}")
                continue
            self._vals[name] = (v, t_rx)
            updated = True
        self.stats.frames += 1
        if not updated:
            return None
        vals = {k: v for k, (v, t) in self._vals.items() if t_rx - t <= self.max_age_s}
        if len(vals) < 3:
            return None
        self.stats.last_t = t_rx
        return WeatherSample(
            t=t_rx,
            temp_c=vals["Ta"],
            pressure_hpa=vals["Pa"],
            humidity_pct=vals["Ua"],
            station=self.station,
        )
