"""Line framer."""

from __future__ import annotations

from adapters.framing import LineFramer


def test_lines_across_chunks() -> None:
    f = LineFramer(max_len=100)
    assert f.feed(b"ab") == []
    assert f.feed(b"c\r\nde\nf") == [b"abc", b"de"]
    assert f.pending() == 1 and f.feed(b"\n") == [b"f"]


def test_start_marker_and_garbage() -> None:
    f = LineFramer(max_len=100, start=b"$")
    assert f.feed(b"xx$GPA*00\r\njunk\r\n$trunc$GPB*11\r\n\r\n") == [b"$GPA*00", b"$GPB*11"]
    assert f.stats.dropped == {"garbage": 3}


def test_oversize_discarded_to_next_terminator() -> None:
    f = LineFramer(max_len=10)
    assert f.feed(b"0123456789abc") == []
    assert f.feed(b"def\nok\n") == [b"ok"]
    assert f.feed(b"0123456789abcdef\nok2\n") == [b"ok2"]
    assert f.stats.dropped == {"oversize": 2}
    f.feed(b"partial")
    f.reset()
    assert f.feed(b"x\n") == [b"x"]
