"""A sensor's raw chunk on ``<prefix>/raw/<sensor>``: what a gateway read or wrote, with its time.

A gateway (``feednav gateway``) puts every chunk its sensor links move, exactly as the
capture file records it (DESIGN §7), as one Zenoh sample (``application/octet-stream``):

    offset  size  field
    0       4     magic b"FNR1"
    4       8     t: host receive (rx) or send (tx) time at the gateway, UTC POSIX s,
                  IEEE-754 double, big-endian
    12      1     direction: b"r" (read from the sensor) or b"t" (written to it: GeoCOM requests)
    13      4     seq: the gateway's counter of this sensor's chunks, big-endian uint32 (from 0
                  when the gateway starts; wraps)
    17      4     gateway: a random number the gateway draws when it starts, big-endian uint32
    21      4     order: the gateway's counter of all its chunks, over every sensor, big-endian
                  uint32 (from 0; wraps): the order of its capture file
    25      ...   the chunk's bytes, unchanged

A fusion instance whose sensor reads ``transport = "zenoh:<key>"`` decodes these bytes with the
time ``t`` as if it had read them itself, in the gateway's ``order`` (Zenoh keeps the order of
one key, not across keys), so its capture holds the gateway's records in the gateway's order.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

MAGIC = b"FNR1"
_HEAD = struct.Struct(">4sdcIII")
HEADER_SIZE = _HEAD.size
_DIRS = {"rx": b"r", "tx": b"t"}
_NAMES = {b"r": "rx", b"t": "tx"}


class RawChunk(NamedTuple):
    t: float
    direction: str  # "rx" or "tx", as in the capture
    seq: int  # per sensor; -1: not from a gateway
    data: bytes
    gateway: int = -1  # -1: not from a gateway
    order: int = 0


def encode_raw(
    t: float, direction: str, seq: int, data: bytes, gateway: int = 0, order: int = 0
) -> bytes:
    """The sample payload of one chunk."""
    m = 0xFFFFFFFF
    return _HEAD.pack(MAGIC, t, _DIRS[direction], seq & m, gateway & m, order & m) + data


def decode_raw(payload: bytes) -> RawChunk | None:
    """The chunk in a sample payload; None for anything that is not one."""
    if len(payload) < HEADER_SIZE or not payload.startswith(MAGIC):
        return None
    _, t, d, seq, gateway, order = _HEAD.unpack_from(payload)
    direction = _NAMES.get(d)
    if direction is None or t != t:  # NaN
        return None
    return RawChunk(t, direction, seq, bytes(payload[HEADER_SIZE:]), gateway, order)
