"""GNSS intake: quality policy, sigmas, epochs due when complete or at the horizon."""

from __future__ import annotations

import dataclasses

import pytest

from fusion.gnss_epochs import EpochQueue, GnssPolicy, fix_sigma
from fusion.types import GnssFix

FIX = GnssFix(t=100.0, antenna="a", lat_deg=25.6, lon_deg=106.8, h_m=1200.0, quality=4)


@pytest.mark.parametrize(
    ("quality", "policy", "min_q", "want"),
    [
        (4, "downweight", 4, (0.004, 0.005, 0.006)),
        (5, "refuse", 4, None),
        (5, "downweight", 4, (0.1, 0.1, 0.1)),
        (5, "accept", 4, (0.004, 0.005, 0.006)),
        (2, "downweight", 4, None),
        (2, "downweight", 1, (0.004, 0.005, 0.006)),
        (0, "accept", 1, None),
        (4, "accept", 5, None),
    ],
)
def test_quality_policy(quality: int, policy: str, min_q: int, want: object) -> None:
    f = dataclasses.replace(FIX, quality=quality, sigma_enu_m=(0.004, 0.005, 0.006))
    assert fix_sigma(f, GnssPolicy(float_policy=policy, min_quality=min_q)) == want


def test_sigma_floor_and_default() -> None:
    p = GnssPolicy()
    assert fix_sigma(dataclasses.replace(FIX, sigma_enu_m=(1e-5, 0.01, 0.02)), p) == (
        0.001,
        0.01,
        0.02,
    )
    assert fix_sigma(dataclasses.replace(FIX, sigma_enu_m=(float("nan"), 0.0, 1.0)), p) == (
        p.default_sigma_enu_m
    )


def test_epochs_due_when_complete_or_at_the_horizon() -> None:
    q = EpochQueue(GnssPolicy(latency_horizon_s=0.4, gnss_timeout_s=1.0))
    for name in ("a", "b", "c"):
        assert q.add(dataclasses.replace(FIX, antenna=name, t=99.95), 100.0) is None
    # epoch 100.0: only two of the three active antennas so far
    assert q.add(dataclasses.replace(FIX, antenna="a"), 100.1) is None
    assert q.add(dataclasses.replace(FIX, antenna="b"), 100.1) is None
    got = q.due(100.1)
    assert [t for t, _ in got] == [99.95]
    assert q.next_check == pytest.approx(100.4)
    assert q.due(100.3) == []
    got = q.due(100.41)
    assert [(t, sorted(ep)) for t, ep in got] == [(100.0, ["a", "b"])]
    # refused: too old, non-finite, tagged after reception beyond the horizon
    assert q.add(dataclasses.replace(FIX, t=99.0), 100.5) == "too_old"
    assert q.add(dataclasses.replace(FIX, h_m=float("inf")), 100.5) == "quality"
    assert q.add(dataclasses.replace(FIX, t=101.0, t_rx=100.5), 100.5) == "quality"
    assert q.latest_position() is None
