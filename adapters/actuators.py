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
            obj = json.loads(raw)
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
            obj = json.loads(line)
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
        if not all(math.isfinite(x) for x in (t, *ab, *legs)):
            self.stats.drop("nan")
            return
        if any(abs(a) > 360.0 for a in ab) or any(not 0.0 < x < 100.0 for x in legs):
            self.stats.drop("range")
            return
        tt = t_rx if self.use_rx_time else t
        self.stats.frames += 1
        self.stats.last_t = tt
        out.append(
            ActuatorSample(
                t=tt,
                ab_rad=(math.radians(ab[0]), math.radians(ab[1])),
                legs_m=(legs[0], legs[1], legs[2], legs[3], legs[4], legs[5]),
            )
        )
