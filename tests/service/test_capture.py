"""Capture files: header, append, torn last line ignored, SIGKILL leaves complete records."""

from __future__ import annotations

import base64
import binascii
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from service.capture import (
    CaptureReader,
    CaptureRecord,
    CaptureWriter,
    _writer_layout,
    read_record,
)


def test_write_read_round_trip(tmp_path: Path) -> None:
    p = tmp_path / "c.jsonl"
    w = CaptureWriter(p, {"a": 1}, flush_interval_s=0.1)
    chunks = [
        (100.0 + i * 0.01, f"s{i % 3}", "tx" if i % 4 == 0 else "rx", bytes([i]) * i)
        for i in range(1, 50)
    ]
    for t, s, d, b in chunks:
        w.write(t, s, d, b)
    w.write(1.0, "empty", "rx", b"")  # nothing to record
    w.close()
    w.write(2.0, "late", "rx", b"x")  # after close: ignored, no exception
    head = json.loads(p.read_text().splitlines()[0])
    assert head["capture"] == 1 and head["config"] == {"a": 1} and head["started"].endswith("Z")
    r = CaptureReader.open(p)
    got = [(x.t, x.stream, x.dir, x.data) for x in r.records()]
    assert got == chunks
    assert r.skipped == {}
    assert w.stats.records == len(chunks) and w.stats.fsyncs >= 2


def test_torn_last_line_and_garbage_are_skipped(tmp_path: Path) -> None:
    p = tmp_path / "c.jsonl"
    w = CaptureWriter(p, {}, fsync=False)
    w.write(1.0, "a", "rx", b"one")
    w.write(2.0, "a", "rx", b"two")
    w.close()
    with p.open("ab") as f:
        f.write(b'{"t": 3.0, "stream": "a", "dir": "rx", "data": "!!!"}\n')
        f.write(b'{"t": 4.0, "stream": "a", "dir": "rx", "data": "dGhy')
    r = CaptureReader.open(p)
    assert [x.data for x in r.records()] == [b"one", b"two"]
    assert r.skipped == {"bad_record": 1, "torn_last_line": 1}


def test_not_a_capture_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "x.jsonl"
    p.write_text('{"t": 1}\n')
    try:
        CaptureReader.open(p)
    except ValueError as err:
        assert "not a FeedNav capture" in str(err)
    else:
        raise AssertionError("accepted a file without header")


WRITER = """
import sys, time
from service.capture import CaptureWriter
w = CaptureWriter(sys.argv[1], {"k": 9}, flush_interval_s=10.0)
i = 0
while True:
    w.write(time.time(), "imu", "rx", i.to_bytes(4, "big") * 9)
    i += 1
    if i == 200:
        print("ready", flush=True)
"""


def test_sigkill_leaves_every_complete_record(tmp_path: Path) -> None:
    p = tmp_path / "k.jsonl"
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(p)],
        stdout=subprocess.PIPE,
        cwd=Path(__file__).resolve().parents[2],
    )
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == b"ready"
    time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    proc.stdout.close()
    r = CaptureReader.open(p)
    recs = list(r.records())
    assert len(recs) >= 200
    assert set(r.skipped) <= {"torn_last_line"}
    for i, rec in enumerate(recs):
        assert rec.data == i.to_bytes(4, "big") * 9


def test_last_time_reads_the_tail(tmp_path: Path) -> None:
    p = tmp_path / "c.jsonl"
    w = CaptureWriter(p, {"pad": "x" * 70000}, fsync=False)
    assert CaptureReader.open(p).last_time() is None
    for i in range(3000):
        w.write(10.0 + i, "s", "rx", b"abc" * 10)
    w.close()
    assert CaptureReader.open(p).last_time() == 3009.0
    with p.open("ab") as f:
        f.write(b'{"t": 99999.0, "stream": "s", "dir": "rx", "da')
    assert CaptureReader.open(p).last_time() == 3009.0


def _json_record(line: bytes) -> tuple[float, str, str, bytes] | None:
    """The format's definition: what json.loads + b64decode(validate=True) give."""
    try:
        rec = json.loads(line)
        d = base64.b64decode(rec["data"], validate=True)
        return (float(rec["t"]), str(rec["stream"]), str(rec.get("dir", "rx")), d)
    except (ValueError, KeyError, TypeError, binascii.Error):
        return None


def test_reader_agrees_with_the_json_parser(tmp_path: Path) -> None:
    """Lines in the writer's layout skip the JSON parser; any other line goes through it,
    and every line gives what json.loads + b64decode(validate=True) give."""
    p = tmp_path / "c.jsonl"
    w = CaptureWriter(p, {"a": 1}, fsync=False)
    w.write(1.25, "imu_cabin", "rx", b"\x00\xff\x10")
    w.write(2.0, "actuators@zenoh", "rx", b"{}")
    w.close()
    odd = [
        b'{"t": 3.5, "stream": "gnss1", "dir": "rx", "data": "QUJD"}\n',  # spaces
        b'{"stream":"gnss1","t":4,"dir":"tx","data":"QUJD"}\n',  # other order, int time
        b'{"t":5,"stream":"gn\\u0073s1","dir":"rx","data":"QUJD"}\n',  # escape
        b'{"t":6,"stream":"gnss1","dir":"rx","data":"QU JD"}\n',  # not base64
        b'{"t":7,"stream":"gnss1","dir":"rx","data":"QQ==QQ=="}\n',  # data after padding
        b'{"t":1e400x,"stream":"gnss1","dir":"rx","data":"QUJD"}\n',  # not a number
        b'{"t":nan,"stream":"gnss1","dir":"rx","data":"QUJD"}\n',
        b'{"t":8,"stream":"gnss1","dir":"rx","data":"QUJD","t":9}\n',  # repeated key
        b'{"t":10,"stream":"g\\"x","dir":"rx","data":"QUJD"}\n',
        b'{"t":1.5e9,"stream":"gnss1","dir":"rx","data":"QUJD"}\n',  # exponent
    ]
    with p.open("ab") as f:
        f.writelines(odd)
    want = [_json_record(line) for line in p.read_bytes().splitlines(keepends=True)[1:]]
    r = CaptureReader.open(p)
    got = [(x.t, x.stream, x.dir, x.data) for x in r.records()]
    assert got == [x for x in want if x is not None]
    assert len(got) == 2 + 6 and r.skipped == {"bad_record": 4}


def test_reader_fuzzed_gives_the_json_record_or_none(tmp_path: Path) -> None:
    """``read_record`` on writer lines and on lines with one byte changed, dropped or
    added: the JSON parser's record, or None where the JSON parser finds none."""
    import random

    p = tmp_path / "c.jsonl"
    w = CaptureWriter(p, {}, fsync=False)
    rng = random.Random(3)
    for i in range(200):
        t = rng.choice([1582615810.0 + i * 1e-3, float(i), 0.5, 1e-7, 1e22, -3.25])
        w.write(
            t, rng.choice(["imu_cabin", "a@b", "x/y+z.-:_", ""]), "rx", rng.randbytes(i % 9 + 1)
        )
    w.close()
    lines = p.read_bytes().splitlines(keepends=True)[1:]
    lines += [
        b'{"t":1,"stream":"a","dir":"b","data":"}\n',  # the data's opening quote only
        b'{"t":01,"stream":"a","dir":"b","data":"QQ=="}\n',
        b'{"t":1.,"stream":"a","dir":"b","data":"QQ=="}\n',
        b'{"t":0.5,"stream":"a","dir":"b","data":"QQ="}\n',
        b'{"t":0.5,"stream":"a","dir":"b","data":"Q\\/=="}\n',
        b'{"t":5,"stream":"a,b","dir":"b","data":"QUJD"}\n',
        b'{"t":5,"stream":"a","dir":"b","data":"QUJD","data":"QUJD"}\n',
        b'{"t":5,"stream":"a","dir":"b","data":"QUJD"}\r\n',
    ]
    for _ in range(3000):  # one byte changed, dropped or added
        m = bytearray(rng.choice(lines))
        i = rng.randrange(len(m) - 1)
        k = rng.randrange(3)
        if k == 0:
            m[i] = rng.choice(b'{}":,019.eE-+ aQ=/\\')
        elif k == 1:
            del m[i]
        else:
            m[i:i] = bytes([rng.choice(b'{}":,019.eE-+ aQ=/\\')])
        lines.append(bytes(m))
    keys: dict[bytes, tuple[str, str]] = {}
    found = quick = 0
    for line in lines:
        quick += _writer_layout(line, keys) is not None  # read without the JSON parser
        got = read_record(line, keys)
        want = _json_record(line)
        if got is None:
            assert want is None, line
            continue
        found += 1
        assert tuple(got) == want and type(got) is CaptureRecord and type(got.t) is float, line
    assert found > 300 and quick > 100
    # a line without its newline is torn, even when its JSON is complete
    assert read_record(lines[0].rstrip(b"\n"), keys) is None
