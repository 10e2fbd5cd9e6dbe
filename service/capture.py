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
    last_fsync: float | None = None


def capture_name(instance: str, now: float | None = None) -> str:
    ts = datetime.fromtimestamp(time.time() if now is None else now, UTC)
    return f"{instance}-{ts.strftime('%Y%m%dT%H%M%S.%fZ')}.jsonl"


def encode_record(t: float, stream: str, direction: str, data: bytes) -> bytes:
    rec = {"t": t, "stream": stream, "dir": direction, "data": base64.b64encode(data).decode()}
    return (json.dumps(rec, separators=(",", ":")) + "\n").encode()


# a line exactly as encode_record writes it: a JSON number, names without escapes, base64
_WRITER_LINE = re.compile(
    rb'\{"t":(-?(?:0|[1-9][0-9]*)(?:\.[0-9]+)?(?:[eE][-+]?[0-9]+)?),'
    rb'"stream":"([A-Za-z0-9_.@:/+-]*)","dir":"([A-Za-z0-9_.@:/+-]*)",'
    rb'"data":"([A-Za-z0-9+/=]*)"\}\n'
)


def _fast_record(line: bytes, names: dict[bytes, str]) -> CaptureRecord | None:
    """A line exactly as ``encode_record`` writes it, read without the JSON parser (the same
    record ``json.loads`` gives); None for anything else (other layouts, escapes)."""
    m = _WRITER_LINE.fullmatch(line)
    if m is None:
        return None
    num, sb, db, b64 = m.groups()
    stream = names.get(sb)
    if stream is None:
        stream = names[sb] = sb.decode("ascii")
    direction = names.get(db)
    if direction is None:
        direction = names[db] = db.decode("ascii")
    # what base64.b64decode(..., validate=True) does
    return CaptureRecord(float(num), stream, direction, binascii.a2b_base64(b64, strict_mode=True))


# the names part of such a line: ,"stream":"S","dir":"D
_WRITER_NAMES = re.compile(rb',"stream":"([A-Za-z0-9_.@:/+-]*)","dir":"([A-Za-z0-9_.@:/+-]*)')
_DATA_KEY = b'","data":"'
_new_tuple = tuple.__new__
_a2b = binascii.a2b_base64


def _quick_record(line: bytes, keys: dict[bytes, tuple[str, str]]) -> CaptureRecord | None:
    """What ``_fast_record`` gives for a line in the writer's layout whose time is written
    as digits with an optional fraction (the writer's times), read without the regex; None
    for any other line, or when in doubt (``_fast_record`` then decides).

    ``keys`` holds the ``,"stream":"S","dir":"D`` parts met so far, each checked once.
    """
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
        m = _WRITER_NAMES.fullmatch(line, i, j)
        if m is None:
            return None
        names = keys[line[i:j]] = (m[1].decode("ascii"), m[2].decode("ascii"))
    try:
        # strict: only base64 characters (so no quote), the pattern's [A-Za-z0-9+/=]*
        data = _a2b(line[j + 10 : -3], strict_mode=True)
    except binascii.Error:
        return None
    return _new_tuple(CaptureRecord, (float(num), names[0], names[1], data))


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
            self.stats.last_fsync = time.time()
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
        names: dict[bytes, str] = {}  # stream and direction names met so far
        keys: dict[bytes, tuple[str, str]] = {}  # their ,"stream":..,"dir":.. parts
        quick = _quick_record
        fast = _fast_record
        with self.path.open("rb") as f:
            f.readline()
            for line in f:
                out = quick(line, keys)
                if out is None:
                    if not line.endswith(b"\n"):
                        self._skip("torn_last_line")
                        break
                    try:
                        out = fast(line, names)
                        if out is None:  # not in the writer's own layout: the JSON parser
                            rec = json.loads(line)
                            data = base64.b64decode(rec["data"], validate=True)
                            out = CaptureRecord(
                                float(rec["t"]),
                                str(rec["stream"]),
                                str(rec.get("dir", "rx")),
                                data,
                            )
                    except (ValueError, KeyError, TypeError, binascii.Error):
                        self._skip("bad_record")
                        continue
                yield out

    def size(self) -> int:
        return self.path.stat().st_size

    def last_time(self) -> float | None:
        """The time of the last complete record (read from the file's tail)."""
        with self.path.open("rb") as f:
            f.seek(0, os.SEEK_END)
            end = f.tell()
            f.seek(max(0, end - 65536))
            tail = f.read()
        for line in reversed(tail.split(b"\n")[1:-1] if end > 65536 else tail.split(b"\n")[:-1]):
            try:
                rec = json.loads(line)
                if isinstance(rec, dict) and "stream" in rec:
                    return float(rec["t"])
            except (ValueError, KeyError, TypeError):
                continue
        return None
