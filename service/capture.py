"""Capture files (DESIGN §7): the raw bytes a run exchanged, as JSON Lines.

The writer appends each record to the file with one ``write`` system call, so a process
killed with SIGKILL leaves every record it wrote in the kernel's page cache (readable up
to the last complete line); it ``fsync``s every ``flush_interval_s`` so a power cut loses
at most that much. The reader ignores a torn or unparsable line and counts it.
"""

from __future__ import annotations

import base64
import binascii
import json
import os
import re
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, NamedTuple

CAPTURE_VERSION = 1


class CaptureRecord(NamedTuple):
    t: float
    stream: str
    dir: str
    data: bytes


@dataclass
class CaptureStats:
    records: int = 0
    bytes: int = 0
    fsyncs: int = 0
    errors: int = 0


def capture_name(instance: str, now: float | None = None) -> str:
    ts = datetime.fromtimestamp(time.time() if now is None else now, UTC)
    return f"{instance}-{ts.strftime('%Y%m%dT%H%M%S.%fZ')}.jsonl"


def encode_record(t: float, stream: str, direction: str, data: bytes) -> bytes:
    rec = {"t": t, "stream": stream, "dir": direction, "data": base64.b64encode(data).decode()}
    return (json.dumps(rec, separators=(",", ":")) + "\n").encode()


# the names part of a line in the writer's layout: ,"stream":"S","dir":"D
_WRITER_NAMES = re.compile(rb',"stream":"([A-Za-z0-9_.@:/+-]*)","dir":"([A-Za-z0-9_.@:/+-]*)')
_DATA_KEY = b'","data":"'
# a whole line in the writer's layout: the time, the names part (as above) and the data
_WRITER_LINE = re.compile(
    rb'^\{"t":((?:0|[1-9][0-9]*)(?:\.[0-9]+)?)'
    rb'(,"stream":"[A-Za-z0-9_.@:/+-]*","dir":"[A-Za-z0-9_.@:/+-]*)'
    rb'","data":"([A-Za-z0-9+/=]*)"\}\n',
    re.MULTILINE,
)
BLOCK_BYTES = 1 << 18  # CaptureReader.blocks: bytes of lines read at a time
_new_tuple = tuple.__new__
_a2b = binascii.a2b_base64
_RECORD_ERRORS = (ValueError, KeyError, TypeError, binascii.Error)


def read_record(line: bytes, keys: dict[bytes, tuple[str, str]]) -> CaptureRecord | None:
    """The record on one complete line (with its newline), or None when it holds none.

    The one reader of the format, and it gives what ``json.loads`` and
    ``base64.b64decode(..., validate=True)`` give. A line as ``encode_record`` writes it (a
    time of digits with an optional fraction, names without escapes) is read without the
    JSON parser; any other line (other layouts, key orders, escapes, exponents) goes
    through ``json.loads``.

    ``keys`` caches the ``,"stream":"S","dir":"D`` parts met so far, each checked once.
    """
    out = _writer_layout(line, keys)
    if out is not None or not line.endswith(b"\n"):  # no newline: a torn line, no record
        return out
    try:
        rec = json.loads(line)
        data = base64.b64decode(rec["data"], validate=True)
        return CaptureRecord(float(rec["t"]), str(rec["stream"]), str(rec.get("dir", "rx")), data)
    except _RECORD_ERRORS:
        return None


def _writer_layout(line: bytes, keys: dict[bytes, tuple[str, str]]) -> CaptureRecord | None:
    """``read_record`` for a line in the writer's layout; None for any other, or in doubt."""
    if not (line.startswith(b'{"t":') and line.endswith(b'"}\n')):
        return None
    i = line.find(b",", 5)
    num = line[5:i]
    # the JSON number pattern, in its common form: 0|[1-9][0-9]*, then .[0-9]+ or nothing
    whole, dot, frac = num.partition(b".")
    if not (
        whole.isdigit() and (whole[0] != 0x30 or len(whole) == 1) and (frac.isdigit() or not dot)
    ):
        return None
    j = line.find(_DATA_KEY, i)
    if j < 0 or len(line) - j < 13:  # the data's quotes must not overlap the key's
        return None
    names = keys.get(line[i:j])
    if names is None:
        try:
            names = _names(line[i:j], keys)
        except ValueError:
            return None
    try:
        # strict: only base64 characters (so no quote), b64decode(validate=True)'s alphabet
        data = _a2b(line[j + 10 : -3], strict_mode=True)
    except binascii.Error:
        return None
    return _new_tuple(CaptureRecord, (float(num), names[0], names[1], data))


def _names(part: bytes, keys: dict[bytes, tuple[str, str]]) -> tuple[str, str]:
    """(stream, dir) of a ``,"stream":"S","dir":"D`` part, kept in ``keys``; ValueError if
    it is not one."""
    m = _WRITER_NAMES.fullmatch(part)
    if m is None:
        raise ValueError("not the writer's names")
    names = keys[part] = (m[1].decode("ascii"), m[2].decode("ascii"))
    return names


class CaptureWriter:
    """Append-only capture file; ``write`` is cheap and never raises."""

    def __init__(
        self,
        path: str | Path,
        config: dict[str, Any],
        flush_interval_s: float = 0.2,
        fsync: bool = True,
        started: float | None = None,
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.flush_interval_s = flush_interval_s
        self.fsync_enabled = fsync
        self.stats = CaptureStats()
        self._fd: int | None = os.open(
            self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND | os.O_CLOEXEC, 0o644
        )
        t0 = time.time() if started is None else started
        header = {
            "capture": CAPTURE_VERSION,
            "started": datetime.fromtimestamp(t0, UTC).isoformat().replace("+00:00", "Z"),
            "config": config,
        }
        self._write_all((json.dumps(header, separators=(",", ":")) + "\n").encode())
        self.sync()

    @property
    def closed(self) -> bool:
        return self._fd is None

    def _write_all(self, line: bytes) -> None:
        if self._fd is None:
            return
        try:
            view = memoryview(line)
            while view:
                n = os.write(self._fd, view)
                view = view[n:]
        except OSError:
            self.stats.errors += 1

    def write(self, t: float, stream: str, direction: str, data: bytes) -> None:
        """Append one chunk as received (``dir="rx"``) or sent (``"tx"``) at host time t."""
        if self._fd is None or not data:
            return
        line = encode_record(t, stream, direction, data)
        self._write_all(line)
        self.stats.records += 1
        self.stats.bytes += len(line)

    def sync(self) -> None:
        """Push everything written so far to the disk (blocking: call via to_thread)."""
        fd = self._fd
        if fd is None or not self.fsync_enabled:
            return
        try:
            os.fsync(fd)
            self.stats.fsyncs += 1
        except OSError:
            self.stats.errors += 1

    def close(self) -> None:
        if self._fd is None:
            return
        self.sync()
        fd, self._fd = self._fd, None
        os.close(fd)

    def info(self) -> dict[str, object]:
        return {
            "path": str(self.path),
            "records": self.stats.records,
            "bytes": self.stats.bytes,
            "fsyncs": self.stats.fsyncs,
            "errors": self.stats.errors,
            "open": self._fd is not None,
        }


@dataclass
class CaptureReader:
    """Read a capture: ``header`` then ``records()``; bad lines are skipped and counted."""

    path: Path
    header: dict[str, Any] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)

    @classmethod
    def open(cls, path: str | Path) -> CaptureReader:
        r = cls(Path(path))
        with r.path.open("rb") as f:
            first = f.readline()
        try:
            head = json.loads(first)
        except ValueError:
            head = None
        if not isinstance(head, dict) or head.get("capture") != CAPTURE_VERSION:
            raise ValueError(f"{path}: not a FeedNav capture (no header line)")
        r.header = head
        return r

    @property
    def config(self) -> dict[str, Any]:
        cfg = self.header.get("config")
        return cfg if isinstance(cfg, dict) else {}

    def _skip(self, reason: str) -> None:
        self.skipped[reason] = self.skipped.get(reason, 0) + 1

    def records(self) -> Iterator[CaptureRecord]:
        for block in self.blocks():
            yield from block

    def blocks(self, size: int = BLOCK_BYTES) -> Iterator[list[CaptureRecord]]:
        """``records()`` in lists: the records of about ``size`` bytes of lines at a time.

        A block whose every line is in the writer's layout is read with one regular
        expression over its bytes (each line matched whole, the times converted and the
        data decoded in one pass); a block with any other line is read line by line with
        ``read_record``, so every line gives what it gives there.
        """
        keys: dict[bytes, tuple[str, str]] = {}  # the ,"stream":..,"dir":.. parts met so far
        with self.path.open("rb") as f:
            f.readline()
            rest = b""
            while chunk := f.read(size):
                end = chunk.rfind(b"\n") + 1
                if end == 0:
                    rest += chunk
                    continue
                buf = rest + chunk[:end] if rest else chunk[:end]
                rest = chunk[end:]
                yield self._block(buf, keys)
            if rest:
                # a line without its newline: read_record gives it no record
                out = read_record(rest, keys)
                if out is not None:  # (never: a torn line)
                    yield [out]
                else:
                    self._skip("torn_last_line")

    def _block(self, buf: bytes, keys: dict[bytes, tuple[str, str]]) -> list[CaptureRecord]:
        """The records of ``buf``, whole lines (each with its newline)."""
        found = _WRITER_LINE.findall(buf)
        if len(found) == buf.count(b"\n"):  # every line matched: the writer's layout
            try:
                return [
                    _new_tuple(
                        CaptureRecord,
                        (float(t), *(keys.get(n) or _names(n, keys)), _a2b(d, strict_mode=True)),
                    )
                    for t, n, d in found
                ]
            except ValueError:
                pass  # (a data field that is not strict base64: the lines tell which)
        out: list[CaptureRecord] = []
        for line in buf[:-1].split(b"\n"):
            rec = read_record(line + b"\n", keys)
            if rec is None:
                self._skip("bad_record")
            else:
                out.append(rec)
        return out

    def size(self) -> int:
        return self.path.stat().st_size

    def last_time(self) -> float | None:
        """The time of the last complete record (read from the file's tail)."""
        with self.path.open("rb") as f:
            f.seek(0, os.SEEK_END)
            end = f.tell()
            f.seek(max(0, end - 65536))
            tail = f.read()
        keys: dict[bytes, tuple[str, str]] = {}
        lines = tail.split(b"\n")[1 if end > 65536 else 0 : -1]
        for line in reversed(lines):
            rec = read_record(line + b"\n", keys)
            if rec is not None:
                return rec.t
        return None
