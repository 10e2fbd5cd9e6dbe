"""Progress of long runs: a bar with rate and time left on a terminal, one line otherwise.

Library functions report ``progress(done, total)``; the command module owns the display::

    with Progress("replay", unit="s") as bar:
        replay(..., progress=bar)

On a terminal the bar is redrawn in place at most ``redraw_hz`` times a second; when the
output is a pipe or a file nothing is printed until the end, then one summary line.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import sys
import time
from collections import deque
from collections.abc import Callable, Iterator
from types import TracebackType
from typing import TextIO

RATE_WINDOW_S = 5.0


def format_duration(s: float) -> str:
    """``h:mm:ss`` (or ``m:ss`` under an hour); ``--:--`` when unknown."""
    if not math.isfinite(s) or s < 0:
        return "--:--"
    whole = round(s)
    h, rem = divmod(whole, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"


def _bytes(x: float) -> str:
    for scale, prefix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(x) >= scale:
            return f"{x / scale:.1f} {prefix}B"
    return f"{x:.0f} B"


def format_amount(x: float, unit: str) -> str:
    if unit == "s":
        return format_duration(x)
    if unit == "B":
        return _bytes(x)
    if abs(x) >= 1e6:
        return f"{x / 1e6:.2f}M{unit and ' ' + unit}"
    if abs(x) >= 1e4:
        return f"{x / 1e3:.1f}k{unit and ' ' + unit}"
    return f"{x:g}{unit and ' ' + unit}" if x == int(x) else f"{x:.1f}{unit and ' ' + unit}"


def format_rate(rate: float, unit: str) -> str:
    if not math.isfinite(rate):
        return "-"
    if unit == "s":
        return f"{rate:.1f}x real time"
    if unit == "B":
        return f"{_bytes(rate)}/s"
    if rate >= 1e4:
        return f"{rate / 1e3:.1f}k {unit}/s"
    return f"{rate:.1f} {unit}/s"


class Progress:
    """A ``progress(done, total)`` callback that draws itself on ``stream``.

    ``unit`` names what done/total count; "s" (scenario or recording seconds) shows the
    amounts as durations and the rate as a multiple of real time.
    """

    def __init__(
        self,
        label: str,
        unit: str = "",
        stream: TextIO | None = None,
        tty: bool | None = None,
        redraw_hz: float = 10.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.label = label
        self.unit = unit
        self.stream = stream if stream is not None else sys.stderr
        if tty is None:
            isatty = getattr(self.stream, "isatty", None)
            tty = bool(isatty()) if callable(isatty) else False
        self.tty = tty
        self.clock = clock
        self.min_redraw_s = 1.0 / redraw_hz
        self.done = 0.0
        self.total = 0.0
        self.started = clock()
        self._last_draw = -math.inf
        self._window: deque[tuple[float, float]] = deque()
        self._width = 0
        self._closed = False
        self.calls = 0

    # ---- the callback ----

    def __call__(self, done: float, total: float) -> None:
        now = self.clock()
        self.calls += 1
        self.done = float(done)
        self.total = float(total)
        self._window.append((now, self.done))
        while len(self._window) > 2 and now - self._window[0][0] > RATE_WINDOW_S:
            self._window.popleft()
        if self.tty and not self._closed and now - self._last_draw >= self.min_redraw_s:
            self._last_draw = now
            self._draw(self.line(now))

    # ---- figures ----

    def rate(self) -> float:
        """Recent rate: done per second over the last few seconds."""
        if len(self._window) < 2:
            return math.nan
        (t0, d0), (t1, d1) = self._window[0], self._window[-1]
        return (d1 - d0) / (t1 - t0) if t1 > t0 else math.nan

    def mean_rate(self, now: float | None = None) -> float:
        elapsed = (self.clock() if now is None else now) - self.started
        return self.done / elapsed if elapsed > 0 else math.nan

    def time_left(self) -> float:
        r = self.rate()
        if self.total <= 0 or not math.isfinite(r) or r <= 0:
            return math.nan
        return max(self.total - self.done, 0.0) / r

    def line(self, now: float | None = None) -> str:
        """The bar as one line, fitted to the terminal width."""
        now = self.clock() if now is None else now
        amount = format_amount(self.done, self.unit)
        if self.total > 0:
            amount += f"/{format_amount(self.total, self.unit)}"
        rate = format_rate(self.rate(), self.unit)
        tail = f" {amount}  {rate}  elapsed {format_duration(now - self.started)}"
        if self.total > 0:
            frac = min(max(self.done / self.total, 0.0), 1.0)
            tail = f" {100 * frac:5.1f}%{tail}  left {format_duration(self.time_left())}"
            columns = self._columns()
            bar_w = max(columns - len(self.label) - len(tail) - 4, 10)  # 1 spare column
            full = int(frac * bar_w)
            return f"{self.label} [{'#' * full}{'.' * (bar_w - full)}]{tail}"
        return f"{self.label}{tail}"

    def summary(self, now: float | None = None) -> str:
        now = self.clock() if now is None else now
        elapsed = now - self.started
        amount = format_amount(self.done, self.unit)
        if self.total > 0 and self.done < self.total:
            amount += f" of {format_amount(self.total, self.unit)}"
        rate = format_rate(self.mean_rate(now), self.unit)
        return f"{self.label}: {amount} in {format_duration(elapsed)} ({rate})"

    def _columns(self) -> int:
        try:
            columns = os.get_terminal_size(self.stream.fileno()).columns
        except (AttributeError, OSError, ValueError):
            columns = 0
        return columns or shutil.get_terminal_size((80, 24)).columns

    # ---- lifecycle ----

    def _draw(self, text: str) -> None:
        pad = max(self._width - len(text), 0)
        self._width = len(text)
        self.stream.write("\r" + text + " " * pad)
        self.stream.flush()

    def close(self) -> None:
        """Finish: on a terminal end the bar's line, otherwise print the summary line."""
        if self._closed:
            return
        self._closed = True
        now = self.clock()
        if self.tty:
            self._draw(self.summary(now))  # the bar's line becomes the summary
            self.stream.write("\n")
        else:
            self.stream.write(self.summary(now) + "\n")
        self.stream.flush()

    def __enter__(self) -> Progress:
        return self

    def __exit__(
        self,
        _exc_type: type[BaseException] | None,
        _exc: BaseException | None,
        _tb: TracebackType | None,
    ) -> None:
        self.close()


def progress_for(label: str, unit: str = "", quiet: bool = False) -> Progress | None:
    """A Progress on stderr, or None when ``quiet`` (pass it on as the callback)."""
    return None if quiet else Progress(label, unit)


@contextlib.contextmanager
def progress_bar(label: str, unit: str = "", quiet: bool = False) -> Iterator[Progress | None]:
    """``progress_for`` for a command's run: the bar is closed when the block ends, however
    it ends (after what the block printed of its own)."""
    bar = progress_for(label, unit, quiet)
    try:
        yield bar
    finally:
        if bar is not None:
            bar.close()
