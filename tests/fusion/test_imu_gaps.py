"""IMU samples the navigators refuse, and the frames lost before a sample (fusion.imu_gaps)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fusion.imu_gaps import held_rates, refusal
from fusion.types import ImuSample

S = ImuSample(t=100.0, dt=0.005, dtheta=(1e-6, -2e-6, 3e-6), dvel=(1e-4, 2e-4, 0.049))


def test_a_usable_sample_is_not_refused() -> None:
    assert refusal(S, None) is None
    assert refusal(S, S.t - S.dt) is None


@pytest.mark.parametrize(
    "change",
    [
        {"valid": False},
        {"dvel": (1e-4, math.nan, 0.049)},
        {"dtheta": (math.inf, 0.0, 0.0)},
        {"dt": math.nan},
        {"t": math.nan},
    ],
)
def test_a_flagged_or_non_finite_sample_is_invalid(change: dict[str, object]) -> None:
    assert refusal(dataclasses.replace(S, **change), None) == "invalid"  # type: ignore[arg-type]


def test_a_sample_not_after_the_newest_is_too_old() -> None:
    assert refusal(S, S.t) == "too_old"
    assert refusal(S, S.t + 1.0) == "too_old"
    # an invalid sample is invalid, whatever its time
    assert refusal(dataclasses.replace(S, valid=False), S.t + 1.0) == "invalid"


def test_held_rates_spans_the_lost_frames_at_the_sample_rates() -> None:
    lost = dataclasses.replace(S, gap=3)
    h = held_rates(lost)
    assert h.dt == pytest.approx(4 * S.dt)
    np.testing.assert_allclose(h.dtheta, 4 * np.array(S.dtheta), rtol=1e-15)
    np.testing.assert_allclose(h.dvel, 4 * np.array(S.dvel), rtol=1e-15)
    # the rates are those of the sample itself
    np.testing.assert_allclose(np.array(h.dvel) / h.dt, np.array(S.dvel) / S.dt, rtol=1e-12)
    assert (h.t, h.gap, h.seq) == (lost.t, lost.gap, lost.seq)
    assert held_rates(S) == S  # nothing lost: the sample as it is
