"""The KVH 1750-style IMU frame: its layout, its CRC and its encoder.

Frame (36 bytes, big-endian, PROTOCOLS.md): header ``FE 81 FF 55``; gyro x, y, z delta angle
(rad) and accel x, y, z delta velocity (m/s) as float32; status (bits 0-2 gyro valid, 4-6
accel valid); sequence 0-127; int16 temperature; CRC-32/MPEG-2 of bytes 0-31. The decoder is
:class:`adapters.kvh.KvhDecoder`.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

from fusion.types import Vec3

HEADER = b"\xfe\x81\xff\x55"
FRAME_LEN = 36
STATUS_ALL_VALID = 0x77
SEQ_MOD = 128

_BODY = struct.Struct(">4s6fBBh")
# a frame's fields: header, gyro x, y, z, accel x, y, z, status, sequence, temperature
UNPACK = _BODY.unpack_from
_CRC = struct.Struct(">I")
# the frame as a numpy record, for a block of frames read at once (adapters.kvh_block)
FRAME_DTYPE = np.dtype(
    [
        ("head", ">u4"),
        ("v", ">f4", (6,)),
        ("status", "u1"),
        ("seq", "u1"),
        ("temp", ">i2"),
        ("crc", ">u4"),
    ]
)
assert FRAME_DTYPE.itemsize == FRAME_LEN
HEADER_U32 = int.from_bytes(HEADER, "big")


def _make_crc_table() -> list[int]:
    table = []
    for i in range(256):
        c = i << 24
        for _ in range(8):
            c = ((c << 1) ^ 0x04C11DB7) if c & 0x80000000 else (c << 1)
        table.append(c & 0xFFFFFFFF)
    return table


_CRC_TABLE = _make_crc_table()
# each byte with its bits reversed: CRC-32/MPEG-2 through zlib's reflected CRC-32
BITREV = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))
_zcrc = zlib.crc32


def crc32_mpeg2_reference(data: bytes) -> int:
    """Return CRC-32/MPEG-2 of ``data``, table-driven, straight from the definition."""
    crc = 0xFFFFFFFF
    table = _CRC_TABLE
    for b in data:
        crc = ((crc << 8) & 0xFFFFFFFF) ^ table[((crc >> 24) ^ b) & 0xFF]
    return crc


def crc32_mpeg2(data: bytes) -> int:
    """Return CRC-32/MPEG-2 of ``data`` (poly 0x04C11DB7, init 0xFFFFFFFF, no reflection).

    Computed with zlib's CRC-32 (same polynomial and init, but reflected, with a final xor)
    on bit-reversed bytes, then reflected back: about nine times faster than the table.
    """
    x = zlib.crc32(data.translate(BITREV)) ^ 0xFFFFFFFF
    return int.from_bytes(x.to_bytes(4, "little").translate(BITREV), "big")


def crc_ok(frame: bytes) -> bool:
    """``crc32_mpeg2(frame[:32])`` equals the 36-byte frame's CRC (bytes 32-35, big-endian).

    CRC-32/MPEG-2 has no final xor, so running it over the body followed by its own CRC
    leaves the register at 0, and only then (for any other 4 bytes the register is the
    difference times x^32 mod the polynomial, which is not 0). Through zlib on bit-reversed
    bytes (see :func:`crc32_mpeg2`), a register of 0 reads as 0xFFFFFFFF.
    """
    return _zcrc(frame.translate(BITREV)) == 0xFFFFFFFF


def encode_frame(
    dtheta: Vec3, dvel: Vec3, seq: int, status: int = STATUS_ALL_VALID, temp_c: int = 25
) -> bytes:
    """Return one 36-byte frame; ``seq`` is taken modulo 128."""
    body = _BODY.pack(
        HEADER,
        *map(float, dtheta),
        *map(float, dvel),
        status & 0xFF,
        seq % SEQ_MOD,
        max(-32768, min(32767, int(temp_c))),
    )
    return body + _CRC.pack(crc32_mpeg2(body))
