"""PoseDecimator: which estimates a run publishes, decided on estimate time."""

from __future__ import annotations

import itertools

from fusion.types import Mode, NavEstimate
from service.pipeline import PoseDecimator


def est(t: float, body: str = "cabin") -> NavEstimate:
    z = (0.0, 0.0, 0.0)
    return NavEstimate(
        t=t,
        body=body,
        pos_F=z,
        vel_F=z,
        quat_FB=(1.0, 0.0, 0.0, 0.0),
        ypr_deg=z,
        sigma_pos_m=z,
        sigma_att_deg=z,
        mode=Mode.GNSS_INS,
    )


def taken(d: PoseDecimator, times: list[float], body: str = "cabin") -> list[float]:
    return [t for t in times if d.take(est(t, body)) is not None]


def test_200hz_to_50hz_exactly() -> None:
    d = PoseDecimator(50.0)
    times = [1000.0 + i * 0.005 + (1e-6 if i % 3 else -1e-6) for i in range(400)]
    got = taken(d, times)
    assert len(got) == 100
    gaps = [b - a for a, b in itertools.pairwise(got)]
    assert min(gaps) > 0.0199 and max(gaps) < 0.0201
    assert d.seq["cabin"] == 100


def test_1000hz_and_bodies_are_independent() -> None:
    d = PoseDecimator(50.0)
    a = taken(d, [i * 0.001 for i in range(1000)], "cabin")
    b = taken(d, [i * 0.005 for i in range(200)], "stewart")
    assert len(a) == 50 and len(b) == 50


def test_gap_and_time_step_back_restart_the_grid() -> None:
    d = PoseDecimator(50.0)
    assert taken(d, [10.0, 10.005, 10.02]) == [10.0, 10.02]
    assert taken(d, [12.0, 12.005, 12.02]) == [12.0, 12.02]  # gap: restart at 12.0
    assert taken(d, [5.0, 5.01, 5.02]) == [5.0, 5.02]  # clock stepped back
    assert d.seq["cabin"] == 6


def test_slower_input_than_rate_publishes_every_estimate() -> None:
    d = PoseDecimator(50.0)
    times = [i * 0.1 for i in range(20)]
    assert taken(d, times) == times
