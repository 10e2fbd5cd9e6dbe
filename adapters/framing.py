"""Cut a byte stream into lines, counting garbage and oversize lines."""

from __future__ import annotations

from adapters.stats import DecoderStats


class LineFramer:
    """Split arbitrary chunks into complete lines.

    A line ends with ``terminator`` (``\\n``; a trailing ``\\r`` is stripped). With ``start``
    set (e.g. ``b"$"``), a line begins at the last ``start`` in it and whatever came before is
    counted as ``garbage``; a line without ``start`` is garbage as a whole. A line longer than
    ``max_len`` bytes is discarded up to its terminator and counted as ``oversize``. Counts go
    to ``stats.dropped`` (of the owner's stats when one is passed in).
    """

    def __init__(
        self,
        max_len: int = 1024,
        start: bytes | None = None,
        terminator: bytes = b"\n",
        stats: DecoderStats | None = None,
    ) -> None:
        self.max_len = max_len
        self.start = start
        self.terminator = terminator
        self.stats = stats if stats is not None else DecoderStats()
        self._buf = bytearray()
        self._discarding = False

    def feed(self, data: bytes) -> list[bytes]:
        """Add ``data``; return the lines it completed, without terminator."""
        buf = self._buf
        term = self.terminator
        if not buf and not self._discarding:
            n = len(data) - len(term)
            if n >= 0 and data.find(term) == n:
                # exactly one whole line (a datagram, a serial read): the loop below, less
                # copying
                if n and data[n - 1] == 13:  # a trailing "\r"
                    n -= 1
                line = bytes(data[:n])
                if n > self.max_len:
                    self.stats.drop("oversize")
                    return []
                start = self.start
                if start is not None and line.rfind(start) != 0:
                    line = self._trim(line)
                return [line] if line else []
        out: list[bytes] = []
        buf += data
        pos = 0
        while True:
            idx = buf.find(term, pos)
            if idx < 0:
                break
            line = bytes(buf[pos:idx])
            pos = idx + len(term)
            if self._discarding:
                self._discarding = False
                continue
            if line.endswith(b"\r"):
                line = line[:-1]
            if len(line) > self.max_len:
                self.stats.drop("oversize")
                continue
            line = self._trim(line)
            if line:
                out.append(line)
        del buf[:pos]
        if len(buf) > self.max_len:
            if not self._discarding:
                self.stats.drop("oversize")
            self._discarding = True
            buf.clear()
        return out

    def _trim(self, line: bytes) -> bytes:
        if self.start is None:
            return line
        s = line.rfind(self.start)
        if s < 0:
            if line.strip():
                self.stats.drop("garbage")
            return b""
        if s > 0:
            if line[:s].strip():
                self.stats.drop("garbage")
            return line[s:]
        return line

    def idle(self) -> bool:
        """No partial line is buffered and none is being discarded: a chunk that is one
        whole line is that line (``feed``'s first path)."""
        return not self._buf and not self._discarding

    def pending(self) -> int:
        """Return the number of buffered bytes not yet part of a line."""
        return len(self._buf)

    def reset(self) -> None:
        """Forget any partial line (after a reconnect)."""
        self._buf.clear()
        self._discarding = False
