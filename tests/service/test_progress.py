"""Progress bar on a real pseudo-terminal, one summary line on a pipe."""

from __future__ import annotations

import fcntl
import io
import os
import re
import select
import struct
import termios

import pytest

from service.progress import Progress, format_amount, format_duration, format_rate, progress_for


class FakeClock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def read_all(fd: int) -> str:
    out = b""
    while select.select([fd], [], [], 0.2)[0]:
        chunk = os.read(fd, 65536)
        if not chunk:
            break
        out += chunk
    return out.decode()


def test_not_a_terminal_prints_one_summary_line():
    clock = FakeClock()
    out = io.StringIO()
    with Progress("replay", unit="s", stream=out, clock=clock) as bar:
        assert not bar.tty
        for k in range(1, 601):
            clock.t += 0.01
            bar(k, 600)
        assert out.getvalue() == ""
    text = out.getvalue()
    assert text.count("\n") == 1 and "\r" not in text
    # 600 s of recording in 6 s of wall time: 100x real time
    assert text == "replay: 10:00 in 0:06 (100.0x real time)\n"


def test_summary_says_when_the_run_stopped_early():
    clock = FakeClock()
    out = io.StringIO()
    bar = Progress("evaluate", unit="samples", stream=out, clock=clock)
    clock.t += 2.0
    bar(500, 2000)
    bar.close()
    bar.close()  # idempotent
    assert out.getvalue() == "evaluate: 500 samples of 2000 samples in 0:02 (250.0 samples/s)\n"


def test_terminal_shows_bar_with_rate_and_time_left_on_a_pty():
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 30, 100, 0, 0))
    try:
        stream = os.fdopen(slave, "w", buffering=1, closefd=False)
        clock = FakeClock()
        bar = Progress("simulate", unit="s", stream=stream, clock=clock, redraw_hz=10)
        assert bar.tty, "a pseudo-terminal is a terminal"
        for k in range(1, 301):
            clock.t += 0.02  # 50x real time
            bar(k, 600)
        text = read_all(master)
        bar.close()
        text += read_all(master)
        stream.close()
    finally:
        os.close(slave)
        os.close(master)
    frames = text.split("\r")
    # redrawn in place at most 10 times per (fake) second: 6 s -> about 60 redraws
    assert 30 <= len([f for f in frames if "[" in f]) <= 62
    last_bar = [f for f in frames if "[" in f][-1]
    m = re.fullmatch(
        r"simulate \[(#+)(\.+)\]  (\d+\.\d)% (\d+):(\d\d)/10:00  50\.0x real time"
        r"  elapsed 0:06  left 0:0([67])",  # about 300 s to go at 50x
        last_bar.rstrip(),
    )
    assert m, last_bar
    assert len(last_bar.rstrip()) == 99, "fits the 100 columns of the terminal"
    assert 49.0 <= float(m[3]) <= 50.0
    assert len(m[1]) == pytest.approx(len(m[1] + m[2]) * float(m[3]) / 100, abs=1)
    assert text.rstrip().endswith("simulate: 5:00 of 10:00 in 0:06 (50.0x real time)")
    assert text.endswith("\n")


def test_time_left_uses_the_recent_rate():
    clock = FakeClock()
    bar = Progress("x", stream=io.StringIO(), clock=clock)
    for k in range(100):  # slow start: 10/s
        clock.t += 0.1
        bar(k, 1000)
    for k in range(100, 700, 10):  # then 100/s
        clock.t += 0.1
        bar(k, 1000)
    assert bar.rate() == pytest.approx(100.0, rel=0.01)
    assert bar.time_left() == pytest.approx((1000 - 690) / 100.0, rel=0.02)


def test_unknown_total_and_formats():
    clock = FakeClock()
    bar = Progress("decode", unit="frames", stream=io.StringIO(), tty=True, clock=clock)
    bar(10, 0)
    clock.t += 1.0
    bar(20000, 0)
    line = bar.line()
    assert "%" not in line and "[" not in line and "20.0k frames" in line
    assert format_duration(3725) == "1:02:05"
    assert format_amount(12_345_678, "B") == "12.3 MB"
    assert format_rate(2.5e6, "B") == "2.5 MB/s"
    assert format_duration(float("nan")) == "--:--"
    assert progress_for("x", quiet=True) is None
    assert isinstance(progress_for("x"), Progress)
