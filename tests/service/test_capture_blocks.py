"""``CaptureReader.blocks`` (a regular expression over a block of lines) gives what
``read_record`` gives line by line: the same records, the same skipped lines."""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from service.capture import CaptureReader, CaptureRecord, CaptureWriter, read_record


def _line_by_line(path: Path) -> tuple[list[CaptureRecord], dict[str, int]]:
    """``records()`` as it was: ``read_record`` on each line of the file."""
    keys: dict[bytes, tuple[str, str]] = {}
    out: list[CaptureRecord] = []
    skipped: dict[str, int] = {}
    with path.open("rb") as f:
        f.readline()
        for line in f:
            rec = read_record(line, keys)
            if rec is not None:
                out.append(rec)
                continue
            reason = "bad_record" if line.endswith(b"\n") else "torn_last_line"
            skipped[reason] = skipped.get(reason, 0) + 1
    return out, skipped


def _capture(path: Path, seed: int, odd_share: float, torn: bool) -> None:
    rng = random.Random(seed)
    w = CaptureWriter(path, {"a": 1}, fsync=False)
    for i in range(3000):
        t = rng.choice([1582615810.0 + i * 1e-3, float(i), 0.5, 1e-7, 1e22])
        stream = rng.choice(["imu_cabin", "gnss1", "a@b", "x/y+z.-:_", ""])
        w.write(t, stream, rng.choice(["rx", "tx"]), rng.randbytes(rng.randrange(40)))
    w.close()
    lines = path.read_bytes().splitlines(keepends=True)
    body = lines[1:]
    odd = [
        b'{"t": 3.5, "stream": "gnss1", "dir": "rx", "data": "QUJD"}\n',
        b'{"t":7,"stream":"gnss1","dir":"rx","data":"QQ==QQ=="}\n',
        b'{"t":01,"stream":"a","dir":"b","data":"QQ=="}\n',
        b'{"t":0.5,"stream":"a","dir":"b","data":"QQ="}\n',
        b'{"t":5,"stream":"a","dir":"b","data":"QUJD"}\r\n',
        b'{"t":5,"stream":"a\rb","dir":"b","data":"QUJD"}\n',
        b"\n",
        b"garbage\n",
    ]
    for k in range(len(body)):
        if rng.random() < odd_share:
            body[k] = rng.choice(odd)
    data = lines[0] + b"".join(body)
    if torn:
        data += b'{"t":9,"stream":"a","dir":"rx","da'
    path.write_bytes(data)


@pytest.mark.parametrize(("odd_share", "torn"), [(0.0, False), (0.002, True), (0.05, False)])
def test_blocks_give_the_records_of_line_by_line(
    tmp_path: Path, odd_share: float, torn: bool
) -> None:
    p = tmp_path / "c.jsonl"
    _capture(p, 5, odd_share, torn)
    want, skipped = _line_by_line(p)
    assert len(want) > 2500
    for size in (1, 100, 4096, 1 << 18):
        r = CaptureReader.open(p)
        blocks = list(r.blocks(size))
        assert [x for b in blocks for x in b] == want, size
        assert r.skipped == skipped, size
    r = CaptureReader.open(p)
    assert list(r.records()) == want and r.skipped == skipped
