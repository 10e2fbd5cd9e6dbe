"""service.gcwatch: each garbage collection counted and timed under its generation."""

from __future__ import annotations

import gc
from collections.abc import Iterator

import pytest

from service.gcwatch import GcWatch


@pytest.fixture
def no_automatic_gc() -> Iterator[None]:
    """Only the collections a test asks for (the interpreter's own would add counts)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def _cycles(n: int) -> None:
    for _ in range(n):
        a: list[object] = []
        a.append(a)  # unreachable once the loop moves on: only the collector frees it


@pytest.mark.usefixtures("no_automatic_gc")
def test_each_collection_is_counted_under_its_generation_and_timed() -> None:
    w = GcWatch()
    w.install()
    try:
        gc.collect(0)
        gc.collect(1)
        gc.collect(1)
        _cycles(20000)
        gc.collect()
    finally:
        w.uninstall()
    d = w.as_dict()
    assert [d[f"gen{i}"]["collections"] for i in range(3)] == [1, 2, 1]
    g1, g2 = d["gen1"], d["gen2"]
    assert g1["total_s"] >= g1["longest_s"] > 0.0
    assert g2["total_s"] == g2["longest_s"] > 0.0  # one collection: its pause is both


@pytest.mark.usefixtures("no_automatic_gc")
def test_install_is_idempotent_and_uninstall_stops_the_count() -> None:
    w = GcWatch()
    w.install()
    w.install()  # hooked once: one count per collection
    try:
        gc.collect()
        assert w.as_dict()["gen2"]["collections"] == 1
    finally:
        w.uninstall()
    w.uninstall()  # already out: nothing to remove, no error
    gc.collect()
    assert w.as_dict()["gen2"]["collections"] == 1
    assert w._cb not in gc.callbacks


def test_two_watches_keep_their_own_accounts() -> None:
    a, b = GcWatch(), GcWatch()
    a.install()
    try:
        gc.collect()
    finally:
        a.uninstall()
    assert a.as_dict()["gen2"]["collections"] >= 1
    assert b.as_dict() == {
        f"gen{i}": {"collections": 0, "total_s": 0.0, "longest_s": 0.0} for i in range(3)
    }
