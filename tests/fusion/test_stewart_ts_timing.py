"""The total stations' timing bookkeeping: offsets, sigma widening, problems."""

from __future__ import annotations

import dataclasses

import numpy as np

from fusion.stewart_ts_timing import StationTiming
from tests.fusion.stewart_truth import reference_config


def test_angle_offsets_are_taken_relative_to_the_stations_mean() -> None:
    tm = StationTiming(reference_config())
    for i, st in enumerate(tm.cal.values()):
        st["angles"].x = 0.010 + 0.001 * i  # a common 10 ms and a small spread
        st["angles"].updates = 40
        st["range"].x = 0.2
    offsets = [tm.offset(c["angles"], "angles") for c in tm.cal.values()]
    assert abs(sum(offsets)) < 1e-12 and max(abs(o) for o in offsets) < 0.003
    assert tm.offset(tm["ts1"]["range"], "range") == 0.2  # distances as calibrated


def test_sigmas_widen_with_speed_and_a_wrong_delay_is_a_problem() -> None:
    cfg = reference_config()
    tm = StationTiming(cfg)
    tm.note_angle_sigma(0.002)
    still = tm.position_lag_var((0.0, 0.0, 0.0))
    moving = tm.position_lag_var((0.4, 0.0, 0.0))
    assert np.all(still == 0.0) and moving[0] > 0.0 and moving[1] == 0.0
    assert tm.widen_attitude((0.001, 0.001, 0.001)) == (0.001, 0.001, 0.001)  # at rest
    tm.note_motion(100.0, (0.4, 0.0, 0.0))
    att = tm.widen_attitude((0.001, 0.001, 0.001))
    assert att[0] > 0.001 and att[1] == 0.001  # horizontal motion: yaw only
    # held after the platform stops, fading over ts_timing_attitude_memory_s
    tau = cfg.ts_timing_attitude_memory_s
    tm.note_motion(100.0 + tau, (0.0, 0.0, 0.0))
    later = tm.widen_attitude((0.0, 0.0, 0.0))
    assert np.isclose(later[0] ** 2, (att[0] ** 2 - 0.001**2) * np.exp(-1.0))
    assert tm.problems(0.0) == []
    r = tm["ts3"]["range"]
    r.x, r.P, r.updates = 0.29, 0.028**2, 40
    tm.note_findings("ts3", 10.0)
    assert tm.problems(100.0) == []  # a fit not yet known to 20 ms is no finding
    r.P = 0.005**2
    tm.note_findings("ts3", 20.0)
    hold = cfg.timing_problem_hold_s
    assert tm.problems(20.0 + 0.5 * hold) == []  # not held long enough yet
    r.x = 0.0
    tm.note_findings("ts3", 21.0)  # the fit came back: the clock starts again
    r.x = 0.29
    tm.note_findings("ts3", 22.0)
    assert tm.problems(21.0 + hold) == []
    (p,) = tm.problems(22.0 + hold)
    st3 = next(s for s in cfg.stations if s.name == "ts3")
    assert (
        p.startswith("ts3: distances measured")
        and f"{1e3 * (st3.instrument_delay_s + 0.29):.0f}" in p
    )
    assert "timing.ts3" in tm.detail() and tm.detail()["timing.common"] == "no velocity change yet"


def test_a_dating_state_far_past_its_prior_names_the_station() -> None:
    """A station's angle dating state held at many sigma of its prior (what a coordinate
    error absorbs at 0.4 m/s) excludes it once its window's mean passes time_state_chi2;
    a state within its prior, or one excursion, does not. The distances' dating states are
    consider states (valued by the calibration, never estimated: an estimated one would
    hide a station's offset)."""
    off = dataclasses.replace(
        reference_config(), angle_time_states=False, range_time_consider=False
    )
    assert StationTiming(off).time_states() == ((), ())
    cfg = reference_config()
    tm = StationTiming(cfg)
    taus, sigs = tm.time_states()
    j = tm.time_state("ts2", "angles")
    assert j is not None and sigs[j] == cfg.angle_time_sigma_s and len(taus) == len(sigs)
    assert not tm.consider_states()[j]
    k = tm.time_state("ts2", "range")
    assert k is not None and tm.consider_states()[k] and sigs[k] == cfg.stations[1].delay_sigma_s
    prior = cfg.angle_time_sigma_s
    for _ in range(5 * cfg.time_state_window):  # well inside: never
        assert tm.state_fault("ts1", "angles", 1.5 * prior, 0.2 * prior**2) is None
    assert tm.state_fault("ts2", "angles", 20 * prior, 0.2 * prior**2) is None  # one alone
    for _ in range(cfg.time_state_window - 2):
        assert tm.state_fault("ts2", "angles", 5 * prior, 0.2 * prior**2) is None
    why = tm.state_fault("ts2", "angles", 5 * prior, 0.2 * prior**2)
    assert why is not None and why.startswith("its angles dated +10.0 ms off")


def test_a_common_dating_error_found_widens_the_attitude_as_much() -> None:
    """Once the stations' common dating error is found against the chain (fault-ts-newest:
    178 ms), each station's calibration may hold any share of it: the attitude the motion
    turns is widened by that error as well, not by the calibrations' own sigmas alone."""
    plain, found = StationTiming(reference_config()), StationTiming(reference_config())
    for tm in (plain, found):
        for c in tm.cal.values():
            c["angles"].P = c["range"].P = 0.002**2
    rng = np.random.default_rng(1)
    for k in range(240):  # chain - filter = v e with e = 0.18 s, the velocity changing
        v = np.array([0.4 * np.sin(0.02 * k), 0.1, 0.0])
        found.common.add(v * 0.18 + rng.normal(0.0, 1e-4, 3), v, 1e-8)
    assert found.common.detected and not plain.common.detected
    for tm in (plain, found):
        tm.note_motion(100.0, (0.01, 0.0, 0.0))  # tracking: 10 mm/s
    yaw_plain = plain.widen_attitude((0.0, 0.0, 0.0))[0]
    yaw_found = found.widen_attitude((0.0, 0.0, 0.0))[0]
    lb = 2.0 * found.prism_baseline
    assert np.isclose(yaw_found, np.degrees(0.01 * found.common.sigma / lb), rtol=1e-3)
    assert yaw_found > 50 * yaw_plain > 0.0


def test_an_unchecked_age_is_in_the_sigma_until_the_chain_has_seen_the_velocity_change() -> None:
    """Stations whose whole measurements come undated (``age_unknown``): the dating they all
    share is the configured delay, which nothing has checked. The position sigma carries the
    stations' dating prior along the velocity until the chain has seen the velocity change,
    then the chain fit's own sigma (or the error it found); stations that date their
    measurements carry none of it."""
    from fusion.types import TsObservation

    cfg = reference_config()
    tm = StationTiming(cfg)
    for c in tm.cal.values():
        c["angles"].P = c["range"].P = 0.002**2
    v = (0.02, 0.0, 0.0)  # tracking, 20 mm/s
    dated = tm.position_lag_var(v)
    assert tm.common_var() == 0.0
    obs = TsObservation(t=1.0, station=cfg.stations[0].name, hz_rad=1.0, v_rad=1.2, slope_m=100.0)
    assert tm.note_reply(cfg.stations[0].name, dataclasses.replace(obs, age_unknown=True))
    prior = cfg.stations[0].delay_sigma_s
    assert tm.common_var() == prior**2
    undated = tm.position_lag_var(v)
    assert np.isclose(np.sqrt(undated[0] - dated[0]), 0.02 * prior)  # 6 mm at 0.3 s
    assert "timing.age_unchecked" in tm.detail()
    # the chain sees the velocity change and no common error: its fit's sigma is left
    rng = np.random.default_rng(2)
    for k in range(240):
        vk = np.array([0.4 * np.sin(0.02 * k), 0.1, 0.0])
        tm.common.add(rng.normal(0.0, 1e-4, 3), vk, 1e-8)
    assert not tm.common.detected and tm.common.sigma_fit is not None
    assert tm.common_var() == tm.common.sigma_fit**2 < 0.001**2
    # a repeat is counted and says nothing fresh; a dated reply clears the station
    rep = dataclasses.replace(obs, angles_fresh=False, dist_fresh=False)
    assert not tm.note_reply(cfg.stations[0].name, rep) and tm.repeats[cfg.stations[0].name] == 1
    assert tm.common_var() == 0.0 and "timing.age_unchecked" not in tm.detail()
