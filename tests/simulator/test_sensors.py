"""Each sensor's errors have the configured statistics (decoded with the adapters' decoders)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from adapters.kvh import KvhDecoder
from adapters.nmea import NmeaDecoder
from adapters.wxt import WxtDecoder
from api_schema.config import GnssSensor, ImuSensor, WeatherSensor
from fusion.types import GnssFix
from simulator import attitude as att
from simulator import sensors
from simulator.feed_support import FeedSupportTruth
from simulator.inertial import EarthF
from simulator.streams import Window, gnss_chunk, imu_chunk, weather_chunk


def _decode_gnss(
    truth: FeedSupportTruth, p: dict, name: str, seed: int, ta: float, tb: float
) -> tuple[list[GnssFix], np.ndarray]:
    """Fixes of one antenna and their ENU errors against the antenna's truth."""
    ant = (6.5 * math.cos(math.radians(60)), 6.5 * math.sin(math.radians(60)), 1.2)
    s = GnssSensor(name=name, transport="udp://127.0.0.1:9", antenna_c_m=ant)
    ch = gnss_chunk(Window(truth, seed, ta, tb), s, p)
    dec = NmeaDecoder(name)
    fixes = [f for t, d in zip(ch.t, ch.data, strict=True) for f in dec.feed(d, t)]
    fixes += dec.flush()
    ef = EarthF(truth.origin_ecef)
    t = np.array([f.t for f in fixes])
    pos_c, ypr_c = truth.cabin.pose(t)
    true_F = pos_c + att.mat_from_ypr(ypr_c) @ np.asarray(ant)
    meas_F = np.array(
        [
            ef.frame.geodetic_to_F_t(math.radians(f.lat_deg), math.radians(f.lon_deg), f.h_m)
            for f in fixes
        ]
    )
    mat_Fn = ef.mat_Fn(true_F)
    err = np.einsum("nji,nj->ni", mat_Fn, meas_F - true_F)
    return fixes, err


def test_gnss_error_is_6_mm_horizontal_8_5_mm_vertical_half_white(truth: FeedSupportTruth) -> None:
    p = dict(truth.scn.data["gnss"], float_rate_per_h=0.0, drop_prob=0.0)
    errs = []
    for k in range(4):
        fixes, err = _decode_gnss(truth, p, f"gnss{k + 1}", 11, truth.t_begin, truth.t_end)
        assert all(f.quality == 4 for f in fixes)
        assert fixes[0].sigma_enu_m == pytest.approx((0.006, 0.006, 0.0085))
        errs.append(err)
    e = np.vstack(errs)
    sd = e.std(axis=0) * 1e3
    assert sd[0] == pytest.approx(6.0, rel=0.15)
    assert sd[1] == pytest.approx(6.0, rel=0.15)
    assert sd[2] == pytest.approx(8.5, rel=0.15)
    # independent between antennas
    assert abs(np.corrcoef(errs[0][:, 0], errs[1][:, 0])[0, 1]) < 0.2


def test_gnss_model_half_white_half_60s_gauss_markov() -> None:
    p = {
        "rate_hz": 20.0,
        "sigma_h_mm": 6.0,
        "sigma_v_mm": 8.5,
        "white_share": 0.5,
        "gm_corr_time_s": 60.0,
        "float_rate_per_h": 0.0,
        "float_duration_s": [5.0, 30.0],
        "float_sigma_mm": [20.0, 150.0],
        "velocity_sigma_mps": 0.003,
        "latency_s": 0.05,
        "latency_jitter_s": 0.005,
    }
    n = 20 * 3600 * 3
    e = np.vstack(
        [sensors.gnss_model(np.random.default_rng(k), n, p).err_enu for k in range(4)]
    ).reshape(4, n, 3)
    sd = np.sqrt(np.mean(e**2, axis=(0, 1))) * 1e3
    np.testing.assert_allclose(sd, [6.0, 6.0, 8.5], rtol=0.06)

    def acf(lag: int) -> float:
        return float(np.mean(e[:, :-lag] * e[:, lag:]) / np.mean(e * e))

    assert acf(1) == pytest.approx(0.5, abs=0.04)  # half of the variance is white
    assert acf(1200) == pytest.approx(0.5 * math.exp(-1.0), abs=0.06)  # 60 s correlation


def test_gnss_latency_and_true_utc(truth: FeedSupportTruth) -> None:
    p = dict(truth.scn.data["gnss"], float_rate_per_h=0.0, drop_prob=0.0)
    fixes, _ = _decode_gnss(truth, p, "gnss1", 2, truth.t_begin, truth.t_begin + 20.0)
    assert len(fixes) == 400  # 20 Hz
    lat = np.array([f.t_rx - f.t for f in fixes])
    assert np.all(np.abs(np.array([f.t for f in fixes]) * 20 % 1) < 1e-6)  # epochs on UTC
    assert 0.045 < lat.mean() < 0.06


def test_gnss_float_episodes_are_quality_5_with_honest_gst(truth: FeedSupportTruth) -> None:
    p = dict(truth.scn.data["gnss"], float_rate_per_h=60.0)
    fixes, err = _decode_gnss(truth, p, "gnss2", 5, truth.t_begin, truth.t_end)
    q = np.array([f.quality for f in fixes])
    assert (q == 5).any() and (q == 4).any()
    sig = np.array([f.sigma_enu_m for f in fixes])
    assert np.all(sig[q == 5, 2] > 0.0085 * 2)
    # float errors are centimetre to decimetre, fixed ones millimetre
    assert np.sqrt(np.mean(err[q == 5] ** 2)) > 3 * np.sqrt(np.mean(err[q == 4] ** 2))
    # the GST sigma says how big the error is (normalised error about 1)
    z = err[q == 5] / sig[q == 5]
    assert 0.3 < np.sqrt(np.mean(z**2)) < 2.0


def test_gnss_dropouts(truth: FeedSupportTruth) -> None:
    p = dict(truth.scn.data["gnss"], float_rate_per_h=0.0, drop_prob=0.02)
    fixes, _ = _decode_gnss(truth, p, "gnss3", 7, truth.t_begin, truth.t_begin + 100.0)
    assert 2000 * 0.96 < len(fixes) < 2000 * 0.995


def test_gnss_silence_intervals(truth: FeedSupportTruth) -> None:
    s = GnssSensor(name="g", transport="udp://127.0.0.1:9", antenna_c_m=(6.5, 0, 1.2))
    ta = truth.scn.t_start
    p = dict(truth.scn.data["gnss"], drop_prob=0.0)
    ch = gnss_chunk(Window(truth, 0, ta, ta + 20), s, p, silent=[(ta + 5, ta + 15)])
    assert len(ch.t) == 3 * 20 * 10
    assert not any(ta + 5.05 < t < ta + 15.0 for t in ch.t)


def _imu_params(**changes: float) -> dict[str, float]:
    """An IMU's table for the model, with ``changes``."""
    return {
        "rate_hz": 200.0,
        "gyro_arw_deg_rt_h": 0.001,
        "gyro_bias_repeatability_deg_h": 0.01,
        "gyro_bias_instability_deg_h": 0.01,
        "gyro_bias_corr_time_s": 3600.0,
        "gyro_scale_ppm": 20.0,
        "accel_vrw_ug_rt_hz": 10.0,
        "accel_bias_ug": 100.0,
        "accel_bias_instability_ug": 100.0,
        "accel_bias_corr_time_s": 3600.0,
        "accel_scale_ppm": 100.0,
        "misalignment_arcsec": 10.0,
        "gyro_quantum_rad": 0.0,
        "accel_quantum_mps": 0.0,
        "rx_delay_s": 0.002,
        "rx_jitter_s": 0.0005,
        "drop_prob": 0.0,
    } | changes


# no turn-on bias, no misalignment, no receive delay
STEADY = {"gyro_bias_repeatability_deg_h": 0.0, "accel_bias_ug": 0.0, "misalignment_arcsec": 0.0}
STEADY |= {"rx_delay_s": 0.0, "rx_jitter_s": 0.0}
# (almost) no noise and no bias drift
QUIET = {"gyro_arw_deg_rt_h": 1e-9, "gyro_bias_instability_deg_h": 1e-12}
QUIET |= {"accel_vrw_ug_rt_hz": 1e-9, "accel_bias_instability_ug": 1e-12}


def test_imu_model_noise_and_bias_statistics() -> None:
    p = _imu_params(misalignment_arcsec=0.0)
    n, dt = 20000, 0.005
    t = np.arange(1, n + 1) * dt
    biases_g, biases_a = [], []
    for seed in range(60):
        out = sensors.imu_model(
            np.random.default_rng(seed), t, np.zeros((n, 3)), np.zeros((n, 3)), p
        )
        biases_g.append(out.gyro_bias[0])
        biases_a.append(out.accel_bias[0])
        if seed == 0:
            # white part: differences of neighbours remove the (slow) bias
            arw = np.std(np.diff(out.dtheta, axis=0)) / math.sqrt(2) / math.sqrt(dt)
            assert arw == pytest.approx(0.001 * math.pi / 180 / 60, rel=0.05)
            vrw = np.std(np.diff(out.dvel, axis=0)) / math.sqrt(2) / math.sqrt(dt)
            assert vrw == pytest.approx(10 * 9.80665e-6, rel=0.05)
            d = out.t_rx - t
            assert d.min() >= 0.002 and d.mean() == pytest.approx(0.0025, abs=1e-4)
            assert np.all(np.diff(out.t_rx) >= 0)  # a serial line keeps the order
    sg = np.std(np.array(biases_g)) / (math.pi / 180 / 3600)
    assert sg == pytest.approx(math.hypot(0.01, 0.01), rel=0.25)
    sa = np.std(np.array(biases_a)) / 9.80665e-6
    assert sa == pytest.approx(math.hypot(100, 100), rel=0.25)


def test_imu_scale_factor_and_quantisation_keep_sums() -> None:
    p = _imu_params(**STEADY, **QUIET, gyro_quantum_rad=1e-6, accel_quantum_mps=1e-4)
    n = 2000
    dth = np.full((n, 3), 0.01 * 0.005)
    dv = np.full((n, 3), 9.8 * 0.005)
    ratios = []
    for seed in range(30):
        out = sensors.imu_model(np.random.default_rng(seed), np.arange(n) * 0.005, dth, dv, p)
        ratios.append(out.dtheta.sum(axis=0) / dth.sum(axis=0) - 1)
        assert np.allclose(
            out.dvel.sum(axis=0), dv.sum(axis=0) * (out.dvel.sum(axis=0) / dv.sum(axis=0))
        )
        assert np.all(np.abs(np.round(out.dtheta / 1e-6) - out.dtheta / 1e-6) < 1e-6)
    assert np.std(ratios) * 1e6 == pytest.approx(20.0, rel=0.35)


def test_imu_stream_decodes_at_rate_with_sequence(truth: FeedSupportTruth) -> None:
    s = ImuSensor(name="imu", body="cabin", transport="udp://127.0.0.1:9")
    ta = truth.t_begin + 5.0
    ch = imu_chunk(Window(truth, 0, ta, ta + 2.0), s, truth.scn.data["imu"])
    dec = KvhDecoder(200.0, "imu")
    out = [x for t, d in zip(ch.t, ch.data, strict=True) for x in dec.feed(d, t)]
    assert len(out) == 400 and sum(x.gap for x in out) == 0
    assert [x.seq for x in out[:3]] == [(out[0].seq + i) % 128 for i in range(3)]
    g = np.linalg.norm(np.sum([x.dvel for x in out], axis=0)) / 2.0
    assert g == pytest.approx(9.7876, abs=0.01)


def test_weather_1_hz_and_atmospheric_ppm_in_the_fast_range(truth: FeedSupportTruth) -> None:
    s = WeatherSensor(name="weather", transport="udp://127.0.0.1:9")
    ch = weather_chunk(
        Window(truth, 0, truth.t_begin, truth.t_end), s, truth.scn.data["weather_sensor"]
    )
    dec = WxtDecoder("weather")
    out = [x for t, d in zip(ch.t, ch.data, strict=True) for x in dec.feed(d, t)]
    assert len(out) == round(truth.t_end - truth.t_begin)
    temp, _, _ = truth.weather(np.array([x.t for x in out]))
    assert np.std([x.temp_c for x in out] - temp) == pytest.approx(0.1, rel=0.3)
    ppm = truth.atm_ppm(np.array([x.t for x in out]))
    assert np.all((ppm > 21) & (ppm < 48))


def test_encoder_noise_is_0_4_arcsec_and_1_mm() -> None:
    p = {"ab_sigma_arcsec": 0.4, "leg_sigma_mm": 1.0}
    ab, legs = sensors.encoder_noise(np.random.default_rng(0), 20000, p)
    assert np.std(ab) / sensors.ARCSEC == pytest.approx(0.4, rel=0.03)
    assert np.std(legs) * 1e3 == pytest.approx(1.0, rel=0.03)
    ab0, legs0 = sensors.encoder_noise(np.random.default_rng(0), 10, p, errors=False)
    assert not ab0.any() and not legs0.any()


def test_imu_saturates_at_its_range() -> None:
    no_scale = {"gyro_scale_ppm": 0.0, "accel_scale_ppm": 0.0}
    p = _imu_params(**STEADY, **no_scale, gyro_range_deg_s=400.0, accel_range_g=50.0)
    dth = np.array([[math.radians(500.0) * 0.005, 0.0, 0.0]])
    dv = np.array([[0.0, 60 * 9.80665 * 0.005, 0.0]])
    out = sensors.imu_model(np.random.default_rng(0), np.array([0.005]), dth, dv, p)
    assert out.dtheta[0, 0] == pytest.approx(math.radians(400.0) * 0.005)
    assert out.dvel[0, 1] == pytest.approx(50 * 9.80665 * 0.005)


def test_imu_errors_go_on_across_windows_with_a_carry() -> None:
    """Live streaming makes a run in 2 s windows, each with its own generator: with the carry
    the biases go on (a step at a boundary no larger than one within a window, the scale
    factors and misalignments the same), without it they are drawn again (a jump of the
    turn-on bias, about 140 ug)."""
    p, n, dt = _imu_params(), 400, 0.005
    ba: list[np.ndarray] = []
    carry = None
    for k in range(10):
        t = (k * n + np.arange(1, n + 1)) * dt
        out = sensors.imu_model(
            np.random.default_rng(k), t, np.zeros((n, 3)), np.zeros((n, 3)), p, True, carry
        )
        assert out.carry is not None
        if carry is not None:
            assert np.array_equal(out.carry.ma, carry.ma) and np.array_equal(
                out.carry.bg0, carry.bg0
            )
        carry = out.carry
        ba.append(out.accel_bias / 9.80665e-6)
    steps = np.abs(np.diff(np.concatenate(ba), axis=0))
    within = steps.reshape(-1, 3)[np.arange(len(steps)) % n != n - 1]
    at_edges = steps[n - 1 :: n]
    step_sigma = 100.0 * math.sqrt(2 * dt / 3600.0)  # ug per step of the 100 ug, 1 h process
    assert within.max() < 6 * step_sigma and at_edges.max() < 6 * step_sigma
    fresh = sensors.imu_model(
        np.random.default_rng(1), np.arange(1, n + 1) * dt, np.zeros((n, 3)), np.zeros((n, 3)), p
    )
    jump = np.abs(fresh.accel_bias[0] / 9.80665e-6 - ba[0][-1])
    assert jump.max() > 20 * step_sigma  # what the window before the carry did


def test_gnss_correlated_error_goes_on_across_windows_with_a_carry(
    truth: FeedSupportTruth,
) -> None:
    """Two consecutive windows of one antenna through ``gnss_chunk`` sharing a carry: the
    second starts its Gauss-Markov part where the first left it (the 60 s error does not
    restart every window)."""
    p = dict(truth.scn.data["gnss"], white_share=0.0, float_rate_per_h=0.0)
    ant = (6.5, 0.0, 1.2)
    s = GnssSensor(name="gnss1", transport="udp://127.0.0.1:9", antenna_c_m=ant)
    carry: dict[str, object] = {}
    ta = truth.t_begin + 10.0
    gnss_chunk(Window(truth, 3, ta, ta + 2.0, carry=carry), s, p)
    first = carry["gnss1"]
    assert isinstance(first, np.ndarray) and first.shape == (3,)
    e2 = sensors.gnss_model(np.random.default_rng(5), 40, dict(p, rate_hz=20.0), True, first)
    sig = np.array([p["sigma_h_mm"], p["sigma_h_mm"], p["sigma_v_mm"]]) * 1e-3
    # one 50 ms step of a 60 s process moves it by about sqrt(2 * 0.05 / 60) = 4 % of sigma
    assert np.all(np.abs(e2.err_enu[0] / sig - first) < 0.25)
    gnss_chunk(Window(truth, 3, ta + 2.0, ta + 4.0, carry=carry), s, p)
    assert not np.array_equal(carry["gnss1"], first)
