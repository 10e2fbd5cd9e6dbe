"""A-B rotator and Stewart leg encoder messages (JSON): encode and decode.

``{"t": <UTC POSIX s>, "ab_deg": [a, b], "legs_m": [l1, ..., l6]}``, one object per UDP
datagram or Zenoh sample, or one per line on a byte stream. Radians inside, degrees on the
wire.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

from adapters.stats import DecoderStats
from fusion.types import ActuatorSample

_isfinite, _radians = math.isfinite, math.radians
# json.loads(text) for text (what it does with no options), skipping its checks of the type
_json_text = json.JSONDecoder().decode


def _loads(raw: bytes) -> Any:
    """``json.loads(raw)``: a line opening with ``{"`` is UTF-8 for json.detect_encoding."""
    if raw.startswith(b'{"'):
        return _json_text(raw.decode("utf-8", "surrogatepass"))
    return json.loads(raw)


def encode_actuators(t: float, ab_rad: Sequence[float], legs_m: Sequence[float]) -> bytes:
    """Return the JSON message (with a trailing newline) for one actuator reading."""
    msg = {
        "t": float(t),
        "ab_deg": [math.degrees(float(a)) for a in ab_rad],
        "legs_m": [float(x) for x in legs_m],
    }
    return json.dumps(msg, separators=(",", ":")).encode() + b"\n"


class ActuatorDecoder:
    """Decode actuator JSON (datagrams or lines) into :class:`ActuatorSample` s.

    ``t`` comes from the message; ``use_rx_time`` dates samples by their receive time instead.
    """

    def __init__(self, max_len: int = 4096, use_rx_time: bool = False) -> None:
        self.stats = DecoderStats()
        self.max_len = max_len
        self.use_rx_time = use_rx_time
        self._buf = b""

    def feed(self, data: bytes, t_rx: float) -> list[ActuatorSample]:
        """Add a datagram or stream chunk received at ``t_rx``; return its samples."""
        self.stats.bytes += len(data)
        out: list[ActuatorSample] = []
        buf = self._buf + data
        *lines, rest = buf.split(b"\n")
        for line in lines:
            self._one(line, t_rx, out)
        if rest.strip():
            if self._try_whole(rest, t_rx, out):
                rest = b""
            elif len(rest) > self.max_len:
                self.stats.drop("oversize")
                rest = b""
        self._buf = rest
        return out

    def _try_whole(self, raw: bytes, t_rx: float, out: list[ActuatorSample]) -> bool:
        try:
            obj = _loads(raw)
        except (ValueError, UnicodeDecodeError):
            return False
        self._obj(obj, t_rx, out)
        return True

    def _one(self, line: bytes, t_rx: float, out: list[ActuatorSample]) -> None:
        line = line.strip()
        if not line:
            return
        if len(line) > self.max_len:
            self.stats.drop("oversize")
            return
        try:
            obj = _loads(line)
        except (ValueError, UnicodeDecodeError):
            self.stats.drop("malformed")
            return
        self._obj(obj, t_rx, out)

    def _obj(self, obj: Any, t_rx: float, out: list[ActuatorSample]) -> None:
        try:
            t = float(obj["t"])
            ab = [float(x) for x in obj["ab_deg"]]
            legs = [float(x) for x in obj["legs_m"]]
        except (KeyError, TypeError, ValueError):
            self.stats.drop("malformed")
            return
        if len(ab) != 2 or len(legs) != 6:
            self.stats.drop("malformed")
            return
        if not (_isfinite(t) and all(map(_isfinite, ab)) and all(map(_isfinite, legs))):
            self.stats.drop("nan")
            return
        a0, a1 = ab
        # all finite: any(abs(a) > 360) and any(not 0 < x < 100), by their extremes
        if abs(a0) > 360.0 or abs(a1) > 360.0 or not 0.0 < min(legs) <= max(legs) < 100.0:
            self.stats.drop("range")
            return
        tt = t_rx if self.use_rx_time else t
        stats = self.stats
        stats.frames += 1
        stats.last_t = tt
        l0, l1, l2, l3, l4, l5 = legs
        out.append(ActuatorSample(tt, (_radians(a0), _radians(a1)), (l0, l1, l2, l3, l4, l5)))
