"""Stewart navigator against a compact synthetic truth: TS/SINS, kinematic fallback, counters."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fusion.stewart_navigator import StewartNavigator
from fusion.types import Mode, TsObservation
from tests.fusion.stewart_run import RunResult, rms, run
from tests.fusion.stewart_truth import T0, reference_config


@pytest.fixture(scope="module")
def ts_run() -> RunResult:
    return run(100.0)


@pytest.fixture(scope="module")
def fog_run() -> RunResult:
    # total stations lost from 70 s to 150 s (fog), back afterwards
    return run(190.0, ts_gap=(70.0, 150.0))


def test_ts_ins_reaches_the_accuracy(ts_run: RunResult) -> None:
    r = ts_run
    m = np.array(r.modes)
    assert m[0] == Mode.ALIGNING
    sel = (m == Mode.TS_INS) & (r.t > 30.0)
    assert sel.sum() > 1000
    pos = rms(r.err_pos[sel])
    att = rms(r.err_att_deg[sel])
    assert np.all(pos < 1.5e-3), pos
    assert np.all(att < 0.03), att
    # honest sigmas: the reported 1-sigma is of the size of the error (within a factor 3)
    sig = np.array([e.sigma_pos_m for e in r.estimates])[sel].mean(axis=0)
    assert np.all(sig < 3 * pos) and np.all(sig > pos / 3), (sig, pos)
    st = r.nav.status()
    assert st.mode == Mode.TS_INS
    assert set(st.sources) >= {"ts1", "ts2", "ts3", "ts4", "ts5", "ts6", "chain"}
    for n in ("ts1", "ts6"):
        c = st.counters[n]
        assert c.used > 30 and c.rejected_gate <= 1 and c.refused_quality == 0
    assert st.nis_mean is not None and 0.5 < st.nis_mean < 2.0


def test_kinematic_fallback_holds_and_switches_do_not_jump(fog_run: RunResult) -> None:
    r = fog_run
    m = np.array(r.modes)
    kin = (m == Mode.KINEMATIC) & (r.t > 70.0)
    assert kin.sum() > 1000
    assert np.all(m[(r.t > 80.0) & (r.t < 150.0)] == Mode.KINEMATIC)
    assert np.all(m[r.t > 155.0] == Mode.TS_INS)
    pos = rms(r.err_pos[kin])
    att = rms(r.err_att_deg[kin])
    assert np.all(pos < 3e-3), pos
    assert np.all(att < 0.1), att
    est = r.estimates[int(np.argmax(kin))]
    assert est.sources == ("chain",)
    # the published pose never steps by more than 1 mm around a change of mode
    step = np.linalg.norm(np.diff(r.err_pos, axis=0), axis=1)
    changes = np.where(m[1:] != m[:-1])[0]
    assert len(changes) >= 3  # aligning -> ts_ins -> kinematic -> ts_ins
    for i in changes[1:]:
        near = np.abs(r.t[1:] - r.t[i + 1]) < 10.0
        assert step[near].max() < 1e-3, (r.t[i + 1], step[near].max())


def test_without_the_chain_calibration_the_cabin_error_shows() -> None:
    """The chain position carries the cabin's slow error; calibration against TS removes it."""
    from tests.fusion.stewart_truth import Truth

    class BiasedCabin(Truth):
        def cabin_estimates(self, t_end, rate=50.0, seed=14, **kw):  # type: ignore[no-untyped-def]
            out = super().cabin_estimates(t_end, rate, seed, pos_slow_m=1e-9, pos_white_m=5e-4)
            return [
                dataclasses.replace(e, pos_F=(e.pos_F[0] + 0.006, e.pos_F[1], e.pos_F[2]))
                for e in out
            ]

    # a persistent cabin bias: the calibration's fading time (cabin_error_tau_s) set long
    cal = run(
        90.0,
        ts_gap=(50.0, 200.0),
        truth=BiasedCabin(),
        cfg=reference_config(cabin_error_tau_s=1e4),
    )
    raw = run(
        90.0,
        ts_gap=(50.0, 200.0),
        truth=BiasedCabin(),
        cfg=reference_config(calibrate_chain=False),
    )
    for r, lo, hi in ((cal, 0.0, 2e-3), (raw, 4e-3, 8e-3)):
        sel = (np.array(r.modes) == Mode.KINEMATIC) & (r.t > 60.0)
        assert sel.sum() > 500
        ex = abs(float(np.mean(r.err_pos[sel, 0])))
        assert lo <= ex < hi, ex


def test_counters_gate_refused_rc_and_too_old() -> None:
    def tamper(o: TsObservation) -> TsObservation | None:
        k = int((o.t - T0) / 2.4)  # cycle number
        if o.station == "ts3" and k % 5 == 0:
            return dataclasses.replace(o, slope_m=o.slope_m + 0.05)  # a 5 cm blunder
        if o.station == "ts4" and k % 4 == 0:
            return dataclasses.replace(o, rc=1285)  # no distance: refused
        if o.station == "ts2" and k % 7 == 0:
            return dataclasses.replace(o, t=o.t - 2.0)  # far too old
        return o

    r = run(60.0, ts_filter=tamper)
    st = r.nav.status()
    assert st.counters["ts3"].rejected_gate >= 3
    assert st.counters["ts4"].refused_quality >= 3
    assert st.counters["ts2"].too_old >= 2
    sel = r.t > 30.0
    assert np.all(rms(r.err_pos[sel]) < 1.5e-3)


def test_missing_weather_is_survivable_and_said() -> None:
    r = run(60.0, weather=False)
    assert r.nav.status().detail["ppm"] == "none"
    sel = r.t > 30.0
    assert np.all(rms(r.err_pos[sel]) < 3e-3)


def test_imu_silence_makes_the_pose_invalid_and_bad_input_is_counted() -> None:
    nav = StewartNavigator(reference_config())
    assert nav.estimate() is None
    assert nav.status().mode == Mode.INVALID
    nav.feed_ts(TsObservation(T0, "ts9", 0.0, 1.0, 100.0))
    nav.feed_ts(TsObservation(T0, "ts1", math.nan, 1.0, 100.0))
    nav.feed_ts(TsObservation(T0, "ts1", 0.1, 1.0, 100.0, rc=1292))
    st = nav.status()
    assert st.counters["ts9"].refused_quality == 1
    assert st.counters["ts1"].refused_quality == 2
    r = run(25.0)
    nav = r.nav
    assert r.estimates[-1].mode == Mode.TS_INS
    from fusion.types import WeatherSample

    nav.feed_weather(WeatherSample(T0 + 25.5, 15.0, 890.0, 70.0))
    assert nav.estimate().mode == Mode.INVALID  # type: ignore[union-attr]
    assert nav.status().mode == Mode.INVALID


def test_starts_on_the_total_stations_alone_without_a_cabin_pose() -> None:
    r = run(50.0, cabin=False)
    m = np.array(r.modes)
    assert r.t[0] < 5.0  # started on the first TS cycle with all three prisms
    sel = (m == Mode.TS_INS) & (r.t > 25.0)
    assert sel.sum() > 500
    assert np.all(rms(r.err_pos[sel]) < 1.5e-3)
    assert np.all(rms(r.err_att_deg[sel]) < 0.03)
    assert "chain" not in r.estimates[-1].sources


def test_wrong_station_coordinate_and_uncorrected_ppm_show_in_the_residuals() -> None:
    # the truth's stations are the configured ones (both api_schema.defaults); ts2's 15 mm off
    base = reference_config()
    exact = base.stations
    moved = tuple(
        dataclasses.replace(e, pos_F=(e.pos_F[0] + 0.015, e.pos_F[1], e.pos_F[2]))
        if e.name == "ts2"
        else e
        for e in exact
    )
    good = run(40.0, cfg=dataclasses.replace(base, stations=exact)).nav.status()
    bad = run(40.0, cfg=dataclasses.replace(base, stations=moved)).nav.status()
    raw = run(
        40.0,
        cfg=dataclasses.replace(base, stations=exact, no_weather_ppm_sigma=0.0),
        weather=False,
    ).nav.status()
    nis = lambda st, k: float(st.detail[f"nis.{k}"])  # noqa: E731
    assert all(nis(good, f"ts{i}") < 3.0 for i in range(1, 7))
    assert nis(bad, "ts2") > 20.0 and bad.counters["ts2"].rejected_gate > 5
    # the first distances weigh little until the station's timing is calibrated; then the
    # gate refuses them, and the integrity monitor excludes the station and names it
    assert bad.counters["ts2"].used <= 3 and bad.mode == Mode.TS_INS
    assert any(p.startswith("ts2: excluded") for p in bad.problems), bad.problems
    assert not any("excluded" in p for p in good.problems), good.problems
    # every station sees the uncorrected atmosphere: no single one is to blame
    assert not any("excluded" in p for p in raw.problems), raw.problems
    assert max(nis(bad, f"ts{i}") for i in (1, 3, 4, 5, 6)) < nis(bad, "ts2") / 5
    # 38 ppm left in every distance (6-12 mm): every station's residuals say so
    assert all(nis(raw, f"ts{i}") > 5.0 for i in range(1, 7))


def test_ins_only_then_invalid_when_every_aiding_is_lost() -> None:
    cfg = reference_config(ins_only_limit_s=8.0)
    r = run(60.0, cfg=cfg, ts_gap=(35.0, 100.0), chain_gap=(45.0, 100.0))
    m = np.array(r.modes)
    assert np.all(m[(r.t > 42.0) & (r.t < 45.0)] == Mode.KINEMATIC)
    assert np.all(m[(r.t > 48.0) & (r.t < 52.0)] == Mode.INS_ONLY)
    assert np.all(m[r.t > 55.0] == Mode.INVALID)
    # coasting on the SINS alone for a few seconds stays within a few millimetres
    sel = (m == Mode.INS_ONLY) & (r.t < 50.0)
    assert np.all(np.abs(r.err_pos[sel]) < 5e-3)
    assert r.estimates[-1].sources == ()


def test_a_repeated_reply_is_not_a_new_measurement() -> None:
    once = run(30.0)
    thrice = run(30.0, ts_repeat=2)
    np.testing.assert_array_equal(once.err_pos, thrice.err_pos)
    st = thrice.nav.status()
    assert all(once.nav.counters[k].used == c.used for k, c in st.counters.items())
    assert "repeated replies 0" not in st.detail["timing.ts1"]


def test_a_distance_delay_configured_wrong_is_calibrated_and_named() -> None:
    # ts3's distances dated 0.29 s later than they were taken (a delay configured 0.29 s
    # short); its angles are right
    def late(o: TsObservation) -> TsObservation:
        if o.station != "ts3":
            return o
        return dataclasses.replace(o, t_dist=o.t + 0.29)

    r = run(90.0, ts_filter=late, ts_latency_s=0.35)  # replies 0.35 s after the measurement
    cal = r.nav.timing["ts3"]["range"]
    assert abs(cal.x - 0.29) < max(3 * cal.sigma, 0.01) and cal.sigma < 0.02, (cal.x, cal.sigma)
    assert all(abs(r.nav.timing[f"ts{i}"]["range"].x) < 0.03 for i in (1, 2, 4, 5, 6))
    st = r.nav.status()
    assert any(p.startswith("ts3: distances measured") for p in st.problems), st.problems
    good = np.array([m == Mode.TS_INS for m in r.modes])
    assert good.sum() > 100
    assert np.max(np.abs(r.err_pos[good])) < 3e-3  # never outside the requirement in ts_ins


def test_a_sigma_widened_past_the_ts_ins_limit_comes_back_when_the_motion_ends() -> None:
    """The stations' timing widening (held with a memory, faded as fresh angles come) may
    make the Stewart invalid while the platform moves fast; as the motion slows it fades
    and ts_ins comes back. It faded only in ts_ins once, so that the first such invalid
    lasted for good (fault-ts-position: from 140 s to the end of the run)."""
    cfg = reference_config(ts_timing_attitude_memory_s=1.0, ts_ins_max_sigma_attitude_deg=0.009)
    r = run(60.0, cfg=cfg)
    m = np.array(r.modes)
    after = r.t > 20.0
    first_invalid = np.flatnonzero(after & (m == Mode.INVALID))
    assert first_invalid.size, "the limit must be passed at the faster moments"
    back = m[first_invalid[0] :] == Mode.TS_INS
    assert back.any(), "never back to ts_ins"
    assert back.mean() > 0.3, back.mean()


def test_kinematic_attitude_sigma_covers_the_chains_slow_error(fog_run: RunResult) -> None:
    """With the chain alone the attitude is the chain's, whose error is the cabin's and as
    slow: the published attitude sigma carries it (the filter, which took each chain pose
    as independent, believed it had averaged it away: pitch RMS/sigma 4.6 in fog)."""
    r = fog_run
    m = np.array(r.modes)
    kin = (m == Mode.KINEMATIC) & (r.t > 90.0)
    sig = np.array([e.sigma_att_deg for e in r.estimates])[kin]
    z = r.err_att_deg[kin] / sig
    ratio = np.sqrt(np.mean(z**2, axis=0))
    assert np.all(ratio < 1.5), ratio
    assert np.mean(np.abs(z) > 3.0) < 0.01, np.mean(np.abs(z) > 3.0, axis=0)


def test_angle_dating_states_keep_the_accuracy_and_honest_sigmas(ts_run: RunResult) -> None:
    """With each station's angle dating error a state of the filter (``angle_time_states``,
    angles measured at the call), the Stewart reaches the same accuracy as with the
    calibrations applied from outside, its sigmas stay of the size of its error, the
    filter carries the states, and no clean station is excluded."""
    cfg = dataclasses.replace(reference_config(), angle_time_states=True)
    r = run(100.0, cfg, ts_filter=lambda o: dataclasses.replace(o, angles_at_call=True))
    # one angle state per station, and one consider state per station for the distances
    assert r.nav.filter is not None and r.nav.filter.n_states == 15 + 2 * len(cfg.stations)
    m = np.array(r.modes)
    sel = (m == Mode.TS_INS) & (r.t > 30.0)
    ref = (np.array(ts_run.modes) == Mode.TS_INS) & (ts_run.t > 30.0)
    assert sel.sum() > 1000
    pos, att = rms(r.err_pos[sel]), rms(r.err_att_deg[sel])
    assert np.all(pos < 1.5e-3) and np.all(att < 0.03), (pos, att)
    assert np.all(pos < 1.5 * rms(ts_run.err_pos[ref]) + 1e-4)
    sig = np.array([e.sigma_pos_m for e in r.estimates])[sel].mean(axis=0)
    assert np.all(sig < 3 * pos) and np.all(sig > pos / 3), (sig, pos)
    sig_a = np.array([e.sigma_att_deg for e in r.estimates])[sel].mean(axis=0)
    assert np.all(sig_a < 3 * att + 1e-4) and np.all(sig_a > att / 3), (sig_a, att)
    assert not r.nav.integrity.exclusions()


def test_a_filter_its_innovations_contradict_widens_its_sigmas_and_says_so() -> None:
    """Stations configured with a quarter of their real noise: the filter's own sigmas are
    too small and its innovations say so (the mean NIS per dof over the window 1.7, 0.4 with
    the data sheet's noise); the published sigmas are widened by the square root of that
    mean and ``/health`` names it. With the data sheet's noise there is neither."""
    base = reference_config()
    half = tuple(
        dataclasses.replace(
            s, angle_sigma_arcsec=0.25 * s.angle_sigma_arcsec,
            distance_sigma_mm=0.25 * s.distance_sigma_mm,
            distance_sigma_ppm=0.25 * s.distance_sigma_ppm,
        )
        for s in base.stations
    )  # fmt: skip
    good = run(40.0, cfg=base).nav
    bad = run(40.0, cfg=dataclasses.replace(base, stations=half)).nav
    st_good, st_bad = good.status(), bad.status()
    assert good.whole_filter.scale == 1.0
    assert not any("innovations" in p for p in st_good.problems), st_good.problems
    k = bad.whole_filter.scale
    assert bad.whole_filter.mean is not None and bad.whole_filter.mean > 1.5 and k > 1.2
    assert any(p.startswith("stewart: innovations") for p in st_bad.problems), st_bad.problems
    assert bad.filter is not None and st_bad.sigma_pos_m is not None
    own = bad.filter.sigma_pos_m()  # E, N, U of the IMU, as the published sigmas are
    assert st_bad.sigma_pos_m[0] >= 0.99 * k * float(own[0])
