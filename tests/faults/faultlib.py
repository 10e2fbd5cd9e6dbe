"""Fault injectors for the plant's streams, and the accuracy checks of published poses."""

from __future__ import annotations

import math
import struct
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from adapters.kvh import encode_frame
from adapters.nmea_fields import checksum
from tests.faults.plant import Plant

# DESIGN §1, per axis; a single published sample is held to it (the plant does not move).
ACCURACY_M = {"cabin": 0.015, "stewart": 0.003}
ACCURACY_DEG = 0.1
VALID_MODES = {"gnss_ins", "ts_ins", "kinematic", "ins_only"}


class Injector:
    """A mutation of one stream that fires on every ``every``-th frame, ``budget`` times.

    ``kinds`` are applied in turn; each is ``(reason, fn)`` with ``fn(frame) -> (chunks,
    replaced)``: the datagrams to send instead of the frame, and whether the frame itself
    was destroyed. ``counts[reason]`` and ``replaced`` say what was injected.
    """

    def __init__(
        self,
        kinds: list[tuple[str, Callable[[bytes], tuple[list[bytes], bool]]]],
        every: int = 1,
        budget: int = 10**9,
    ) -> None:
        self.kinds = kinds
        self.every = every
        self.budget = budget
        self.counts: dict[str, int] = {}
        self.replaced = 0
        self.n = 0
        self.lock = threading.Lock()
        self.armed = False

    def __call__(self, frame: bytes) -> list[bytes]:
        with self.lock:
            self.n += 1
            if not self.armed or self.budget <= 0 or self.n % self.every:
                return [frame]
            done = sum(self.counts.values())
            reason, fn = self.kinds[done % len(self.kinds)]
            chunks, replaced = fn(frame)
            self.counts[reason] = self.counts.get(reason, 0) + 1
            self.replaced += int(replaced)
            self.budget -= 1
            return chunks


# ---------------------------------------------------------------- KVH frame mutations


def kvh_seq(frame: bytes) -> int:
    return frame[29]


def kvh_garbage(frame: bytes) -> tuple[list[bytes], bool]:
    return [b"\x00\x13junk!\x7f" + frame], False


def kvh_bad_crc(frame: bytes) -> tuple[list[bytes], bool]:
    b = bytearray(frame)
    b[10] ^= 0x40
    return [bytes(b)], True


def kvh_nan(frame: bytes) -> tuple[list[bytes], bool]:
    return [encode_frame((math.nan, 0.0, 0.0), (0.0, 0.0, 0.049), kvh_seq(frame))], True


def kvh_inf(frame: bytes) -> tuple[list[bytes], bool]:
    return [encode_frame((0.0, 0.0, 0.0), (0.0, math.inf, 0.049), kvh_seq(frame))], True


def kvh_gyro_range(frame: bytes) -> tuple[list[bytes], bool]:
    return [encode_frame((1.0, 0.0, 0.0), (0.0, 0.0, 0.049), kvh_seq(frame))], True


def kvh_accel_range(frame: bytes) -> tuple[list[bytes], bool]:
    return [encode_frame((0.0, 0.0, 0.0), (0.0, 0.0, 10.0), kvh_seq(frame))], True


class Splitter:
    """Send each frame as two datagrams, cut at the next byte boundary in turn.

    Frames are grouped by their first six bytes (the KVH header, or ``$GNGGA``...), each
    group with its own counter, so every boundary of every kind of frame comes round.
    ``cuts[kind]`` holds the cut positions used, ``shortest[kind]`` the shortest frame.
    """

    def __init__(self) -> None:
        self.k: dict[bytes, int] = {}
        self.cuts: dict[bytes, set[int]] = {}
        self.shortest: dict[bytes, int] = {}
        self.armed = False

    def __call__(self, frame: bytes) -> list[bytes]:
        if not self.armed or len(frame) < 2:
            return [frame]
        kind = frame[:6] if frame.startswith(b"$") else frame[:4]
        k = self.k.get(kind, 0)
        self.k[kind] = k + 1
        cut = k % (len(frame) - 1) + 1
        self.cuts.setdefault(kind, set()).add(cut)
        self.shortest[kind] = min(self.shortest.get(kind, len(frame)), len(frame))
        return [frame[:cut], frame[cut:]]

    def covered(self) -> dict[bytes, bool]:
        """For each kind of frame: was it cut at every boundary of its shortest length?"""
        return {k: set(range(1, self.shortest[k])) <= c for k, c in self.cuts.items()}


# ---------------------------------------------------------------- NMEA mutations


def nmea_type(line: bytes) -> str:
    return line[3:6].decode(errors="replace")


def resign(body: bytes) -> bytes:
    """``$body*CS\\r\\n`` with a correct checksum."""
    return b"$" + body + b"*%02X\r\n" % checksum(body)


def nmea_fields(line: bytes) -> list[bytes]:
    return line[1 : line.rindex(b"*")].split(b",")


class NmeaInjector(Injector):
    """An injector on NMEA sentences.

    ``gga=True``: fires on GGA sentences only (every ``every``-th epoch). ``gga=False`` and
    ``epochs=True``: the decision is taken at each GGA and applies to every sentence of that
    epoch (so an epoch is broken whole). Otherwise every ``every``-th sentence.
    """

    def __init__(
        self,
        kinds: list[tuple[str, Callable[[bytes], tuple[list[bytes], bool]]]],
        every: int = 1,
        budget: int = 10**9,
        gga: bool = True,
        epochs: bool = False,
    ) -> None:
        super().__init__(kinds, every, budget)
        self.gga = gga
        self.epochs = epochs
        self._in_epoch = False
        self._epoch_n = 0

    def __call__(self, frame: bytes) -> list[bytes]:
        is_gga = nmea_type(frame) == "GGA"
        if self.epochs:
            if is_gga:
                self._epoch_n += 1
                self._in_epoch = self.armed and self.budget > 0 and self._epoch_n % self.every == 0
            if not self._in_epoch:
                return [frame]
            with self.lock:
                reason, fn = self.kinds[0]
                chunks, replaced = fn(frame)
                self.counts[reason] = self.counts.get(reason, 0) + 1
                self.replaced += int(replaced)
                if nmea_type(frame) == "RMC":
                    self.budget -= 1
                return chunks
        if self.gga and not is_gga:
            return [frame]
        return super().__call__(frame)


def nmea_bad_checksum(line: bytes) -> tuple[list[bytes], bool]:
    star = line.rindex(b"*")
    cs = int(line[star + 1 : star + 3], 16) ^ 0x5A
    return [line[: star + 1] + b"%02X\r\n" % cs], True


def nmea_garbage_line(line: bytes) -> tuple[list[bytes], bool]:
    return [b"\x01\x02 noise between sentences \xff\r\n", line], False


def nmea_garbage_prefix(line: bytes) -> tuple[list[bytes], bool]:
    return [b"zz#" + line], False


def nmea_truncated(line: bytes) -> tuple[list[bytes], bool]:
    return [line[:30] + b"\r\n"], True


def nmea_oversized(line: bytes) -> tuple[list[bytes], bool]:
    return [b"$GNTXT," + b"A" * 900 + b"\r\n", line], False


def nmea_talker(line: bytes) -> tuple[list[bytes], bool]:
    body = b"XX" + line[3 : line.rindex(b"*")]
    return [resign(body)], True


def _gga_field(line: bytes, idx: int, value: bytes) -> bytes:
    f = nmea_fields(line)
    f[idx] = value
    return resign(b",".join(f))


def nmea_nan_lat(line: bytes) -> tuple[list[bytes], bool]:
    return [_gga_field(line, 2, b"nan")], True


def nmea_inf_alt(line: bytes) -> tuple[list[bytes], bool]:
    return [_gga_field(line, 9, b"inf")], True


def nmea_lat_range(line: bytes) -> tuple[list[bytes], bool]:
    return [_gga_field(line, 2, b"9912.00000000")], True


# ---------------------------------------------------------------- pose checks


def pose_error(p: dict[str, Any], plant: Plant) -> tuple[np.ndarray, float]:
    """(position error (3,), yaw error deg) of a published pose against the plant's truth."""
    tr = plant.truth
    truth = tr.pos_c if p["body"] == "cabin" else tr.pos_s
    pos = np.array([p["position"][k] for k in "xyz"])
    yaw_true = math.degrees(math.atan2(tr.mat_Fc[1, 0], tr.mat_Fc[0, 0]))
    dyaw = (p["attitude"]["yaw"] - yaw_true + 180.0) % 360.0 - 180.0
    return pos - truth, dyaw


def honest(p: dict[str, Any], plant: Plant, factor: float = 1.0) -> str | None:
    """None if the pose is within the requirement or its mode says it is not valid."""
    if p["mode"] not in VALID_MODES:
        return None
    err, dyaw = pose_error(p, plant)
    lim = ACCURACY_M[p["body"]] * factor
    att = [p["attitude"]["pitch"], p["attitude"]["roll"]]
    if np.max(np.abs(err)) > lim or abs(dyaw) > ACCURACY_DEG or max(map(abs, att)) > ACCURACY_DEG:
        return (
            f"{p['body']} {p['mode']} seq {p['seq']}: error {np.round(err * 1e3, 2)} mm, "
            f"yaw {dyaw:.4f} deg, pitch/roll {att} deg; sigma "
            f"{[round(v * 1e3, 2) for v in _xyz(p['sigma_position'])]} mm, "
            f"sources {p.get('sources')}, aiding age {p.get('aiding_age')}, t {p['t']:.3f}"
        )
    return None


def _xyz(v: Any) -> list[float]:
    return [float(v[k]) for k in ("x", "y", "z")] if isinstance(v, dict) else [float(x) for x in v]


def dishonest(poses: list[dict[str, Any]], plant: Plant, factor: float = 1.0) -> list[str]:
    return [m for p in poses if (m := honest(p, plant, factor)) is not None]


def unpack_u32(b: bytes) -> int:
    return int(struct.unpack(">I", b)[0])
