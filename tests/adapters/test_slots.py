"""Samples made through their slots equal the ones their dataclass __init__ makes."""

from __future__ import annotations

from dataclasses import dataclass, field

from adapters.kvh import _imu_sample
from adapters.nmea import _gnss_fix
from adapters.slots import slot_maker, slot_setters
from fusion.types import GnssFix, ImuSample


def test_imu_sample_through_slots() -> None:
    assert _imu_sample is not ImuSample  # the fast way is taken for the current ImuSample
    args = (1.5, 0.005, (1e-5, -2e-5, 3e-5), (0.0, 0.0, 0.049), 7, False, 2, "imu_cabin")
    a, b = _imu_sample(*args), ImuSample(*args)
    assert type(a) is ImuSample and a == b and repr(a) == repr(b) and hash(a) == hash(b)


def test_gnss_fix_through_slots() -> None:
    assert _gnss_fix is not GnssFix
    for sigma, vel in (((0.01, 0.02, 0.03), (0.1, -0.2)), (None, None)):
        args = (1.5e9, "gnss1", 25.6, 106.8, 1100.0, 4, sigma, vel, 24, 1.5e9 + 0.03)
        a, b = _gnss_fix(*args), GnssFix(*args)
        assert type(a) is GnssFix and a == b and repr(a) == repr(b) and hash(a) == hash(b)


@dataclass(frozen=True, slots=True)
class _Plain:
    x: float
    y: int = 0


@dataclass(frozen=True, slots=True)
class _Post:
    x: float

    def __post_init__(self) -> None:
        pass


@dataclass(frozen=True, slots=True)
class _NotInit:
    x: float
    y: list[int] = field(default_factory=list, init=False)


@dataclass(frozen=True)
class _NoSlots:
    x: float


def test_slot_setters_only_for_exactly_the_named_fields() -> None:
    setters = slot_setters(_Plain, ("x", "y"))
    assert setters is not None
    p = object.__new__(_Plain)
    setters[0](p, 1.0)
    setters[1](p, 2)
    assert p == _Plain(1.0, 2)
    assert slot_setters(_Plain, ("y", "x")) is None
    assert slot_setters(_Plain, ("x",)) is None
    assert slot_setters(_Post, ("x",)) is None
    assert slot_setters(_NotInit, ("x", "y")) is None
    assert slot_setters(_NotInit, ("x",)) is None
    assert slot_setters(_NoSlots, ("x",)) is None
    assert slot_setters(int, ()) is None


def test_slot_maker_falls_back_to_the_class() -> None:
    make = slot_maker(_Plain, ("x", "y"))
    assert make is not _Plain and make(1.0, 2) == _Plain(1.0, 2)
    assert slot_maker(_Plain, ("x",)) is _Plain
    assert slot_maker(_Post, ("x",)) is _Post
