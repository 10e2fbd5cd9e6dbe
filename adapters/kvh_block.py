"""A block of whole KVH frames read column-wise, for :meth:`adapters.kvh.KvhDecoder.feed_block`.

``numpy.frombuffer`` on the joined bytes gives the headers, values, status and sequence
numbers; the range, finiteness and status checks are array operations; the CRCs are checked
on one bit-reversed copy of the block. What only the sequence, the token bucket and the clock
decide stays with the decoder, frame by frame.
"""

from __future__ import annotations

import zlib
from typing import NamedTuple

import numpy as np

from adapters.kvh_frame import BITREV, FRAME_DTYPE, FRAME_LEN, HEADER_U32, STATUS_ALL_VALID
from fusion.types import Vec3

# blocks shorter than this go record by record (numpy's fixed cost per call)
MIN_BLOCK = 8


class FrameColumns(NamedTuple):
    """One entry per frame of a block."""

    good: list[bool]  # header and CRC right
    clean: list[bool]  # values finite and in range, status all valid
    seqs: list[int]
    dtheta: list[Vec3]
    dvel: list[Vec3]


def read_block(joined: bytes, max_dtheta: float, max_dvel: float) -> FrameColumns:
    """The frames of ``joined`` (a whole number of 36-byte frames), checked as
    :class:`adapters.kvh.KvhDecoder` checks one (increments within ``max_dtheta`` and
    ``max_dvel``)."""
    n = len(joined) // FRAME_LEN
    a = np.frombuffer(joined, FRAME_DTYPE)
    v = a["v"].astype(np.float64)
    # the decoder's checks of the values, in arrays: finite, in range, all valid
    clean = (
        np.isfinite(v).all(axis=1)
        & (np.abs(v[:, :3]) <= max_dtheta).all(axis=1)
        & (np.abs(v[:, 3:]) <= max_dvel).all(axis=1)
        & ((a["status"] & STATUS_ALL_VALID) == STATUS_ALL_VALID)
    ).tolist()
    mv = memoryview(joined.translate(BITREV))  # for crc_ok on each frame in place
    zcrc = zlib.crc32
    good = [
        h and zcrc(mv[k : k + FRAME_LEN]) == 0xFFFFFFFF
        for h, k in zip(
            (a["head"] == HEADER_U32).tolist(),
            range(0, FRAME_LEN * n, FRAME_LEN),
            strict=True,
        )
    ]
    cols = v.T.tolist()
    return FrameColumns(
        good,
        clean,
        a["seq"].tolist(),
        list(zip(cols[0], cols[1], cols[2], strict=True)),
        list(zip(cols[3], cols[4], cols[5], strict=True)),
    )
