"""Counters every decoder keeps: frames, bytes, drops by reason, last sample time."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(slots=True)
class DecoderStats:
    """What a decoder has seen since it was made.

    ``frames`` counts decoded frames (sentences, samples, replies), ``bytes`` every byte fed,
    ``dropped`` refused frames by reason, ``flagged`` frames passed on with a remark (e.g. a
    sequence gap), ``last_t`` the time of the newest sample handed out.
    """

    frames: int = 0
    bytes: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    flagged: dict[str, int] = field(default_factory=dict)
    last_t: float | None = None

    def drop(self, reason: str, n: int = 1) -> None:
        """Count ``n`` refused frames for ``reason``."""
        self.dropped[reason] = self.dropped.get(reason, 0) + n

    def flag(self, reason: str, n: int = 1) -> None:
        """Count ``n`` remarks for ``reason`` (the frame itself was used)."""
        self.flagged[reason] = self.flagged.get(reason, 0) + n

    def as_dict(self) -> dict[str, Any]:
        """Return a JSON-ready copy."""
        return {
            "frames": self.frames,
            "bytes": self.bytes,
            "dropped": dict(self.dropped),
            "flagged": dict(self.flagged),
            "last_t": self.last_t,
        }
