"""Feeding a decoder its chunks in blocks of random sizes (for the feed_block tests)."""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence
from typing import TypeVar

T = TypeVar("T")


def fed_in_blocks(
    feed_block: Callable[[Sequence[bytes], Sequence[float]], list[T]],
    chunks: list[tuple[bytes, float]],
    rng: random.Random,
    sizes: tuple[int, ...],
) -> list[T]:
    """``chunks`` through ``feed_block`` in consecutive blocks, each of a size drawn from
    ``sizes`` with ``rng``; what the blocks gave, in order."""
    got: list[T] = []
    i = 0
    while i < len(chunks):
        k = rng.choice(sizes)
        part = chunks[i : i + k]
        got += feed_block([d for d, _ in part], [t for _, t in part])
        i += k
    return got
