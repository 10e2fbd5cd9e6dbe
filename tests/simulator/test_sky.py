"""The astronomical check of the paper scenario (seed paper §2.2)."""

from __future__ import annotations

import numpy as np

from simulator.feed_support import FeedSupportTruth
from simulator.sky import az_za_from_unit, unit_from_az_za


def test_tracking_phase_matches_the_paper_to_a_tenth_of_a_degree(truth: FeedSupportTruth) -> None:
    ph = {p.name: p for p in truth.scn.phases()}["tracking"]
    t = np.arange(ph.start, ph.end + 1e-9, 1.0)
    az, za = truth.source_az_za(t)
    az_d, za_d = np.degrees(az), np.degrees(za)
    assert round(float(za_d.min()), 1) == 11.5
    assert round(float(za_d.max()), 1) == 12.9
    assert round(float(az_d.min()), 1) == 319.4
    assert round(float(az_d.max()), 1) == 326.6
    # setting source west of north: zenith angle grows, azimuth falls
    assert za_d[-1] > za_d[0] and az_d[-1] < az_d[0]


def test_unit_vector_round_trip() -> None:
    az = np.radians([0.0, 90.0, 200.0, 359.0])
    za = np.radians([1.0, 10.0, 35.0, 40.0])
    s = unit_from_az_za(az, za)
    assert np.allclose(s[1], [np.sin(za[1]), 0.0, np.cos(za[1])])
    az2, za2 = az_za_from_unit(s)
    assert np.allclose(az2, az) and np.allclose(za2, za)
