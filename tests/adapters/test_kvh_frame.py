"""The KVH frame: CRC-32/MPEG-2 (fast and reference), the layout, the CRC residue check."""

from __future__ import annotations

import random
import struct

import pytest

from adapters import kvh_frame


def test_crc_check_value() -> None:
    assert kvh_frame.crc32_mpeg2(b"123456789") == 0x0376E6E7
    assert kvh_frame.crc32_mpeg2_reference(b"123456789") == 0x0376E6E7


def test_fast_crc_equals_reference() -> None:
    rng = random.Random(0)
    for n in (0, 1, 31, 32, 100):
        for _ in range(50):
            d = bytes(rng.randrange(256) for _ in range(n))
            assert kvh_frame.crc32_mpeg2(d) == kvh_frame.crc32_mpeg2_reference(d)


def test_frame_layout() -> None:
    f = kvh_frame.encode_frame(
        (1e-4, -2e-4, 3e-4), (0.01, 0.02, -0.049), seq=130, status=0x77, temp_c=-7
    )
    assert len(f) == kvh_frame.FRAME_LEN and f[:4] == kvh_frame.HEADER
    assert f[28] == 0x77 and f[29] == 2
    assert struct.unpack(">h", f[30:32])[0] == -7
    assert struct.unpack(">I", f[32:])[0] == kvh_frame.crc32_mpeg2(f[:32])
    gx = struct.unpack(">f", f[4:8])[0]
    assert gx == pytest.approx(1e-4, rel=1e-6)


def test_crc_residue_check_equals_the_crc_comparison() -> None:
    rng = random.Random(8)
    for i in range(3000):
        body = kvh_frame.HEADER + rng.randbytes(28)
        crc = kvh_frame.crc32_mpeg2_reference(body)
        if i % 3 == 0:
            tail = struct.pack(">I", crc)
        elif i % 3 == 1:
            tail = struct.pack(">I", crc ^ (1 << rng.randrange(32)))
        else:
            tail = rng.randbytes(4)
        frame = body + tail
        assert kvh_frame.crc_ok(frame) == (struct.unpack(">I", tail)[0] == crc)
