"""CabinNavigator on the compact truth: accuracy, outage, lost receiver group, float fixes,
latency, consistency (NEES), divergence reset, timeouts."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.stats
from numpy.typing import NDArray

from fusion.cabin_config import CabinNavigatorConfig
from fusion.error_model import initial_covariance
from fusion.navigator import CabinNavigator
from fusion.rotation import mat_from_quat, quat_from_rotvec_t, quat_mult_t
from fusion.types import GnssFix, ImuSample, Mode, NavEstimate

from . import fusion_scenario as fs

Array = NDArray[np.float64]


def _run(sc: fs.Scenario, nav: CabinNavigator | None = None, hook=None):
    nav = nav or CabinNavigator(sc.cfg)
    out: list[NavEstimate] = []
    for _, ev in sc.events:
        if isinstance(ev, ImuSample):
            e = nav.feed_imu(ev)
            if e is not None:
                out.append(e)
                if hook is not None:
                    hook(nav, e)
        else:
            assert isinstance(ev, GnssFix)
            nav.feed_gnss(ev)
    return nav, out


def _rms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(x**2, axis=0))


@pytest.fixture(scope="module")
def nominal():
    sc = fs.make(140.0, seed=1, rate_hz=100.0, gnss_velocity=True)
    return sc, *_run(sc)


def test_six_antennas_meet_the_accuracy_target(nominal) -> None:
    sc, nav, out = nominal
    modes = [e.mode for e in out]
    assert modes[0] == Mode.ALIGNING and modes[-1] == Mode.GNSS_INS
    _, dp, da = fs.errors(sc.truth, out)
    sel = np.array([m == Mode.GNSS_INS for m in modes])
    assert sel.sum() > 100 * 100
    assert np.all(_rms(dp[sel]) < 0.005), _rms(dp[sel])
    assert np.all(_rms(da[sel]) < 0.03), _rms(da[sel])
    st = nav.status()
    assert st.resets == 0 and st.mode == Mode.GNSS_INS
    assert len(out[-1].sources) == 6
    assert all(st.counters[n].used > 2500 for n in sc.cfg.antennas_c)
    assert nav.filt is not None and nav.filt.gate_rejections.get("gnss_vel", 0) < 10
    # stated sigmas are not wildly optimistic on time-correlated antenna errors (the white-
    # noise consistency is checked by NEES below); one 140 s realisation of 60 s
    # Gauss-Markov errors is a handful of independent samples, hence the loose bound
    sig = np.array([e.sigma_pos_m for e in out])[sel]
    assert np.all(np.mean(np.abs(dp[sel]) < 3 * sig, axis=0) > 0.75)
    siga = np.array([e.sigma_att_deg for e in out])[sel]
    assert np.all(np.mean(np.abs(da[sel]) < 3 * siga, axis=0) > 0.75)


def test_gnss_outage_coasts_ins_only_within_limits() -> None:
    sc = fs.make(95.0, seed=2, rate_hz=100.0, outage=(70.0, 80.0))
    _, out = _run(sc)
    t, dp, da = fs.errors(sc.truth, out)
    rel = t - sc.truth.t[0]
    gap = (rel > 71.5) & (rel < 80.0)
    assert all(out[i].mode == Mode.INS_ONLY for i in np.flatnonzero(gap))
    assert out[-1].mode == Mode.GNSS_INS
    win = (rel > 70.0) & (rel < 80.0)
    assert np.max(np.abs(dp[win])) < 0.015
    assert np.max(np.abs(da[win])) < 0.1


def test_one_receiver_group_lost() -> None:
    leica = ("gnss2", "gnss4", "gnss6")
    sc = fs.make(130.0, seed=3, rate_hz=100.0, lost=leica, lost_after=60.0)
    nav, out = _run(sc)
    t, dp, da = fs.errors(sc.truth, out)
    rel = t - sc.truth.t[0]
    after = rel > 62.0
    assert all(out[i].mode == Mode.GNSS_INS for i in np.flatnonzero(after))
    assert out[-1].sources == ("gnss1", "gnss3", "gnss5")
    # the requirement (DESIGN §1: 15 mm, 0.1 deg); three antennas see the time-correlated
    # antenna errors in the tilt with half the lever of six (about 0.04 deg 1-sigma)
    assert np.all(_rms(dp[after]) < 0.015) and np.all(_rms(da[after]) < 0.1)
    assert np.all(_rms(dp[after]) < 0.008) and np.all(_rms(da[after]) < 0.06)
    st = nav.status()
    assert st.detail["group_leica"] == "lost"
    assert st.detail["antennas_lost"] == "gnss2,gnss4,gnss6"


@pytest.mark.parametrize("policy", ["downweight", "refuse"])
def test_float_fixes_downweighted_or_refused(policy: str) -> None:
    sc = fs.make(85.0, seed=4, rate_hz=100.0, float_episode=("gnss1", 50.0, 80.0))
    cfg = dataclasses.replace(sc.cfg, float_policy=policy)
    nav, out = _run(sc, CabinNavigator(cfg))
    t, dp, da = fs.errors(sc.truth, out)
    rel = t - sc.truth.t[0]
    ep = (rel > 50.0) & (rel < 80.0)
    assert np.max(np.abs(dp[ep])) < 0.012
    assert np.max(np.abs(da[ep])) < 0.06
    c = nav.status().counters["gnss1"]
    if policy == "refuse":
        assert c.refused_quality >= 500
    else:
        assert c.refused_quality == 0


def _nees_run(sc: fs.Scenario, cfg: CabinNavigatorConfig, every_s: float) -> Array:
    """NEES of the IMU position and attitude against the filter's own P, every ``every_s``."""
    tr = sc.truth
    nees: list[float] = []
    k = round(every_s * 100)

    def hook(nav: CabinNavigator, e: NavEstimate) -> None:
        if e.mode != Mode.GNSS_INS or round(e.t * 100) % k:
            return
        f = nav.filt
        assert f is not None
        st = f.state()
        p_true, C_true = tr.imu_pose(np.array([e.t - tr.t[0] + 0.01]))
        p_est = tr.frame.geodetic_to_F(st.lat, st.lon, st.h)
        C_est = tr.frame.mat_Fn(st.lat, st.lon) @ st.mat_ni
        E = C_true[0] @ C_est.T
        phi = 0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
        err = np.concatenate([phi, p_est - p_true[0]])
        T = np.zeros((6, f.n_states))
        T[0:3, 0:3] = np.eye(3)
        T[3:6, 6:9] = st.mat_pos_m()
        P6 = T @ f.P @ T.T
        nees.append(float(err @ np.linalg.solve(P6, err)))

    _run(sc, CabinNavigator(cfg), hook)
    return np.array(nees)


def test_filter_is_consistent_on_white_gnss_noise() -> None:
    """NEES of the IMU position and attitude against the filter's own P."""
    sc = fs.make(110.0, seed=5, rate_hz=100.0, correlated=False)
    cfg = dataclasses.replace(sc.cfg, gnss_error_model="white")
    x = _nees_run(sc, cfg, 2.0)
    assert len(x) > 35
    # mean NEES inside its two-sided 99.9 % chi-square band; the samples are 2 s apart and the
    # errors stay correlated for about 10 s, so one in five counts as independent
    n_eff = len(x) / 5.0
    lo, hi = (scipy.stats.chi2.ppf(q, 6 * n_eff) / n_eff for q in (0.0005, 0.9995))
    assert lo < float(np.mean(x)) < hi, (np.mean(x), lo, hi)


def test_gauss_markov_antenna_states_are_consistent_on_correlated_gnss_errors() -> None:
    """Half of each antenna's error a 60 s Gauss-Markov process (seed paper Table 2 split):
    with a state per antenna and axis the NEES sits in its chi-square band; applied as white
    noise (the model before) the same data give a NEES two orders of magnitude too high."""
    runs = [fs.make(240.0, seed=seed, rate_hz=100.0, correlated=True) for seed in (1, 4)]
    x = np.concatenate([_nees_run(sc, sc.cfg, 2.0) for sc in runs])
    assert len(x) > 200
    # the tilt error follows the accelerometer bias and the antennas' 60 s errors: about
    # one independent sample per minute of each run
    n_eff = 2 * 4.0
    lo, hi = (scipy.stats.chi2.ppf(q, 6 * n_eff) / n_eff for q in (0.0005, 0.9995))
    assert lo < float(np.mean(x)) < hi, (np.mean(x), lo, hi)
    white = _nees_run(runs[0], dataclasses.replace(runs[0].cfg, gnss_error_model="white"), 2.0)
    assert float(np.mean(white)) > 10 * hi


def test_divergence_is_detected_reset_and_reported() -> None:
    sc = fs.make(90.0, seed=6, rate_hz=100.0)
    done = {"k": False}

    def hook(nav: CabinNavigator, e: NavEstimate) -> None:
        if not done["k"] and e.t - sc.truth.t[0] > 50.0:
            f = nav.filt
            assert f is not None
            f.sd.q = quat_mult_t(quat_from_rotvec_t((0.0, 0.0, math.radians(3.0))), f.sd.q)
            f.P[:15, :15] = initial_covariance(f.spec, (1e-6,) * 3, 1e-4, 1e-4, f.sd.lat, f.sd.h)
            f.P[:15, 15:] = 0.0
            f.P[15:, :15] = 0.0
            done["k"] = True

    nav, out = _run(sc, hook=hook)
    st = nav.status()
    assert st.resets >= 1 and st.last_reset_reason is not None
    t, dp, da = fs.errors(sc.truth, out)
    rel = t - sc.truth.t[0]
    tail = rel > 80.0
    assert np.max(np.abs(da[tail])) < 0.1 and np.max(np.abs(dp[tail])) < 0.02
    _ = mat_from_quat


def test_latency_and_timeouts(nominal) -> None:
    _, nav, out = nominal
    last = out[-1]
    # a fix older than the latency horizon is refused as too old
    old = GnssFix(
        t=last.t - 5.0, antenna="gnss1", lat_deg=25.6, lon_deg=106.8, h_m=1200.0, quality=4
    )
    before = nav.status().counters["gnss1"].too_old
    nav.feed_gnss(old)
    assert nav.status().counters["gnss1"].too_old == before + 1
    # an unknown antenna and a bad quality are counted, never raised on
    nav.feed_gnss(dataclasses.replace(old, antenna="nope", t=last.t))
    nav.feed_gnss(dataclasses.replace(old, quality=0, t=last.t))
    assert nav.status().counters["gnss1"].refused_quality >= 1
    # IMU silence: invalid when the caller's clock runs past the timeout
    est = nav.estimate(now=last.t + 1.0)
    assert est is not None and est.mode == Mode.INVALID
    assert nav.status(now=last.t + 1.0).mode == Mode.INVALID
    assert nav.estimate(now=last.t + 0.01).mode == Mode.GNSS_INS  # type: ignore[union-attr]


def test_imu_frame_gaps_are_bridged() -> None:
    """2 % of the frames lost after 40 s: bridged, the solution matches the gap-free one."""
    sc = fs.make(70.0, seed=8, rate_hz=100.0)
    rng = np.random.default_rng(0)
    events = []
    pending_gap = 0
    for ta, ev in sc.events:
        if isinstance(ev, ImuSample) and ev.t - sc.truth.t[0] > 40.0 and rng.random() < 0.02:
            pending_gap += 1  # frame lost on the wire
            continue
        if isinstance(ev, ImuSample) and pending_gap:
            ev = dataclasses.replace(ev, gap=pending_gap)
            pending_gap = 0
        events.append((ta, ev))
    nav, out = _run(dataclasses.replace(sc, events=events))
    _, ref = _run(sc)
    _, dp, da = fs.errors(sc.truth, out)
    _, dp0, da0 = fs.errors(sc.truth, ref)
    tail = np.array([e.t - sc.truth.t[0] > 45.0 for e in out])
    tail0 = np.array([e.t - sc.truth.t[0] > 45.0 for e in ref])
    assert int(nav.status().detail["imu_gaps"]) > 30
    assert np.all(_rms(dp[tail]) < 1.1 * _rms(dp0[tail0]) + 3e-4)
    assert np.all(_rms(da[tail]) < 1.1 * _rms(da0[tail0]) + 2e-3)


def test_alignment_with_a_float_antenna_weights_it_down() -> None:
    sc = fs.make(45.0, seed=9, rate_hz=100.0, float_episode=("gnss2", 0.0, 45.0))
    nav, out = _run(sc)
    _, dp, da = fs.errors(sc.truth, out)
    tail = np.array([e.t - sc.truth.t[0] > 30.0 for e in out])
    assert nav.status().resets == 0
    assert np.all(_rms(dp[tail]) < 0.008) and np.all(_rms(da[tail]) < 0.05)


def test_an_antenna_lever_arm_5_cm_wrong_is_refused_and_named(nominal) -> None:
    _, nav0, _ = nominal
    assert nav0.status().problems == ()  # no false alarm on the clean run
    sc = fs.make(140.0, seed=1, rate_hz=100.0, gnss_velocity=True)
    wrong = dict(sc.cfg.antennas_c)
    x, y, z = wrong["gnss2"]
    wrong["gnss2"] = (x + 0.05, y, z)
    nav, out = _run(dataclasses.replace(sc, cfg=dataclasses.replace(sc.cfg, antennas_c=wrong)))
    st = nav.status()
    # named: refused by the gate, or excluded by the integrity monitor, and no other antenna
    assert any(
        p.startswith(("gnss2: every fix refused", "gnss2: excluded")) for p in st.problems
    ), st.problems
    assert all(p.startswith("gnss2:") for p in st.problems), st.problems
    sel = np.array([e.mode == Mode.GNSS_INS for e in out])
    _, dp, _ = fs.errors(sc.truth, out)
    assert np.all(_rms(dp[sel][-2000:]) < 0.015)  # within the requirement on the other five


def test_a_long_imu_gap_opens_the_filter_and_the_antennas_take_it_back() -> None:
    """Five seconds without IMU frames (a link down): the pose after the gap is covered by
    its sigma, and the antennas bring the filter back without a reset."""
    sc = fs.make(110.0, seed=7, rate_hz=100.0)
    t0 = sc.truth.t[0]
    ev = [
        (ta, e) for ta, e in sc.events if not (isinstance(e, ImuSample) and 70.0 <= e.t - t0 < 75.0)
    ]
    nav, out = _run(dataclasses.replace(sc, events=ev))
    t, dp, _ = fs.errors(sc.truth, out)
    rel = t - t0
    sp = np.array([e.sigma_pos_m for e in out])
    after = (rel >= 75.0) & (rel < 77.0)
    assert after.any()
    assert np.all(np.abs(dp[after]) < 3.0 * sp[after] + 1e-3)
    late = rel > 80.0
    assert np.all(np.abs(dp[late]) < 0.015)
    assert all(out[i].mode == Mode.GNSS_INS for i in np.flatnonzero(late))
    st = nav.status()
    assert st.resets == 0 and float(st.detail["imu_gap_max_s"]) > 4.9
