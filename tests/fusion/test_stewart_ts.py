"""The Stewart navigator's total stations: screening, weather, measurement, polar start."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.testing import assert_allclose

from fusion.earth import FastFrame
from fusion.rotation import mat_from_ypr
from fusion.stewart_ts import REDUCED_RC, TsAiding
from fusion.ts_measurements import observe
from fusion.types import SourceCounters, TsObservation, WeatherSample
from tests.fusion.stewart_truth import reference_config


def _aiding() -> tuple[TsAiding, dict[str, SourceCounters]]:
    cfg = reference_config()
    ts = TsAiding(cfg, FastFrame(cfg.origin_ecef))
    return ts, {n: SourceCounters() for n in ts.stations}


def _obs(**kw: Any) -> TsObservation:
    return replace(TsObservation(10.0, "ts1", 1.0, 0.5, 150.0), **kw)


def test_screen_refuses_unknown_stations_bad_codes_and_impossible_values() -> None:
    ts, counters = _aiding()
    assert ts.screen(_obs(station="nope"), counters) is None
    assert counters["nope"].refused_quality == 1
    assert ts.screen(_obs(rc=1), counters) is None
    assert ts.screen(_obs(slope_m=-1.0), counters) is None
    assert ts.screen(_obs(v_rad=math.pi), counters) is None
    assert ts.screen(_obs(hz_rad=math.nan), counters) is None
    assert counters["ts1"].refused_quality == 4
    got = ts.screen(_obs(rc=REDUCED_RC[0]), counters)
    assert got is not None and got[0].name == "ts1" and got[1] is counters["ts1"]


def test_weather_sets_the_ppm_for_its_age_and_the_model_says_when_there_is_none() -> None:
    ts, _ = _aiding()
    lever = np.zeros(3)
    st = ts.stations["ts1"]
    assert ts.ppm_at(10.0) is None
    m = ts.model(_obs(), st, lever)
    assert m.ppm_atm is None and m.ppm_sigma == ts.cfg.no_weather_ppm_sigma
    c = SourceCounters()
    ts.feed_weather(WeatherSample(10.0, 20.0, 900.0, 50.0), c)
    assert c.used == 1 and c.last_t == 10.0 and ts.ppm is not None
    assert ts.ppm_at(10.0 + ts.cfg.weather_max_age_s) == ts.ppm
    assert ts.ppm_at(10.0 + ts.cfg.weather_max_age_s + 1.0) is None
    m = ts.model(_obs(rc=REDUCED_RC[1]), st, lever)
    assert m.ppm_atm == ts.ppm and m.ppm_sigma == 0.0
    assert m.sigma_scale == ts.cfg.reduced_accuracy_scale


def test_polar_fixes_of_three_prisms_place_and_orient_the_platform() -> None:
    ts, _ = _aiding()
    pos = np.array([3.0, -2.0, -160.0])
    mat = mat_from_ypr(0.3, 0.05, -0.02)
    assert ts.init_pose(10.0) is None
    for st in ts.stations.values():
        prism_F = pos + mat @ np.asarray(ts.cfg.prisms_s[st.prism], dtype=float)
        hz, v, d = observe(st, prism_F)
        ts.keep_for_init(st, TsObservation(10.0, st.name, hz, v, d))
    got = ts.init_pose(10.0)
    assert got is not None
    assert_allclose(got[0], pos, atol=1e-9)
    assert_allclose(got[1], mat, atol=1e-9)
    assert ts.init_pose(10.0 + ts.cfg.ts_init_window_s + 1.0) is None  # the fixes are too old
