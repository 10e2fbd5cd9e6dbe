"""Total stations: the GeoCOM dialogue, geometry, errors, atmosphere, timing, lost lock."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from adapters.geocom import GeoComCaptureDecoder, encode_request, parse_reply, parse_request
from api_schema.config import TotalStationSensor
from service.decoders import make_decoder
from simulator import attitude as att
from simulator.emit import scenario_config
from simulator.feed_support import FeedSupportTruth
from simulator.instrument import hz_v_slope
from simulator.streams import Window, make_instrument, ts_dialogue

ARCSEC = math.pi / 180 / 3600


def _decoder(s: TotalStationSensor) -> GeoComCaptureDecoder:
    """The service's decoder for station ``s``."""
    dec = make_decoder(s)
    assert isinstance(dec, GeoComCaptureDecoder)
    return dec


def _station(truth: FeedSupportTruth, **kw: object) -> TotalStationSensor:
    cfg = scenario_config(truth.scn)
    s = next(x for x in cfg.sensors if x.name == "ts2")
    assert isinstance(s, TotalStationSensor)
    return s.model_copy(update=kw)


def _prism_F(truth: FeedSupportTruth, s: TotalStationSensor, t: np.ndarray) -> np.ndarray:
    pos, ypr = truth.stewart.pose(t)
    prism = np.asarray(truth.cfg.geometry.prisms_s_m[s.prism])
    return pos + att.mat_from_ypr(ypr) @ prism


def test_dialogue_is_the_drivers(truth: FeedSupportTruth) -> None:
    s = _station(truth)
    ta = truth.scn.t_start
    ch = ts_dialogue(Window(truth, 0, ta, ta + 60.0), s, truth.scn.data["ts"])
    assert ch.dirs is not None
    tx = [parse_request(d) for d, dr in zip(ch.data, ch.dirs, strict=True) if dr == "tx"]
    rx = [parse_reply(d) for d, dr in zip(ch.data, ch.dirs, strict=True) if dr == "rx"]
    assert all(r is not None for r in tx) and all(r is not None for r in rx)
    rpcs = [r.rpc for r in tx if r is not None]
    assert rpcs[:6] == [0, 17021, 9013, 2148, 2008, 2108]
    assert tx[3] is not None and tx[3].params == (0.0,)  # ppm_mode service: instrument ppm 0
    assert [r.trid for r in tx if r is not None] == list(range(1, len(tx) + 1))
    # MOT_ReadLockStatus after every 10th measurement request
    n = 0
    for a, b in itertools.pairwise(rpcs):
        if a == 2108:
            n += 1
            assert (b == 6021) == (n % 10 == 0)
    # one measurement per 2.4 s cycle
    dec = _decoder(s)
    obs = [o for t, d, dr in zip(ch.t, ch.data, ch.dirs, strict=True) for o in dec.feed(d, t, dr)]
    dt = np.diff([o.t for o in obs])
    assert len(obs) >= 23 and dt.mean() == pytest.approx(2.4, abs=0.01)


def test_error_free_observations_are_the_geometry_with_the_atmosphere(
    truth: FeedSupportTruth,
) -> None:
    s = _station(truth)
    ta = truth.scn.t_start + 200
    p = dict(truth.scn.data["ts"], delay_jitter_s=0.0)
    ch = ts_dialogue(Window(truth, 0, ta, ta + 30.0, errors=False), s, p)
    dec = _decoder(s)
    assert ch.dirs is not None
    obs = [o for t, d, dr in zip(ch.t, ch.data, ch.dirs, strict=True) for o in dec.feed(d, t, dr)]
    assert len(obs) >= 10
    inst = make_instrument(truth, s, p, 0, ta, errors=False)
    t = np.array([o.t for o in obs])
    hz, v, d = hz_v_slope(inst.geom, _prism_F(truth, s, t))
    ppm = truth.atm_ppm(t)
    np.testing.assert_allclose([o.hz_rad for o in obs], hz, atol=0.01 * ARCSEC)
    np.testing.assert_allclose([o.v_rad for o in obs], v, atol=0.01 * ARCSEC)
    rep = np.array([o.slope_m for o in obs])
    np.testing.assert_allclose(rep * (1 + ppm * 1e-6), d, atol=2e-5)
    assert np.all(d - rep > 0.004)  # uncorrected, 21-48 ppm over 100-320 m: millimetres


def test_levelled_on_its_own_vertical_and_hz_from_its_zero_azimuth(truth: FeedSupportTruth) -> None:
    s = _station(truth, hz_zero_azimuth_deg=0.0)
    inst = make_instrument(truth, s, truth.scn.data["ts"], 0, truth.t_begin)
    up = inst.geom.mat_Ft[:, 2]
    n_F = inst.geom.pos_F / np.linalg.norm(inst.geom.pos_F)
    assert math.degrees(math.acos(up[2])) > 0.001  # not F's z axis
    # a point 10 m along the local north is at Hz 0, one along the local east at Hz 90 deg
    north = inst.geom.pos_F + 10 * inst.geom.mat_Ft[:, 1]
    east = inst.geom.pos_F + 10 * inst.geom.mat_Ft[:, 0]
    hz, v, _ = hz_v_slope(inst.geom, np.vstack([north, east]))
    assert hz[0] == pytest.approx(0.0, abs=1e-12) or hz[0] == pytest.approx(2 * math.pi)
    assert hz[1] == pytest.approx(math.pi / 2) and v[1] == pytest.approx(math.pi / 2)
    s37 = _station(truth, hz_zero_azimuth_deg=37.0)
    inst37 = make_instrument(truth, s37, truth.scn.data["ts"], 0, truth.t_begin)
    hz37, _, _ = hz_v_slope(inst37.geom, np.vstack([east]))
    assert hz37[0] == pytest.approx(math.radians(53.0))
    assert np.dot(n_F, up) != pytest.approx(1.0, abs=1e-12)


def test_fast_mode_rate_latency_gaps_and_noise(truth: FeedSupportTruth) -> None:
    s = _station(truth)
    p = dict(truth.scn.data["ts"], mode="fast")
    ta = truth.scn.t_start + 200
    inst = make_instrument(truth, s, p, 1, ta)
    inst.locked = True
    t, meas, lat, vals = ta, [], [], []
    for trid in range(1, 1500):
        req = parse_request(encode_request(2108, (100, 1), trid))
        assert req is not None
        t_rep, rep, info = inst.handle(req, t)
        r = parse_reply(rep)
        assert r is not None and r.rc == 0 and r.trid == trid
        meas.append(info["t_meas"])
        lat.append(t_rep - info["t_meas"])
        vals.append([float(x) for x in r.values])
        t = t_rep + 0.001
    dt = np.diff(meas)
    span = meas[-1] - meas[0]
    assert 5.0 < len(meas) / span < 7.0
    assert min(lat) >= 0.195 and max(lat) <= 0.295
    gaps = dt[dt > 0.7]
    assert 2 <= gaps.size <= 8 and span / gaps.size == pytest.approx(60, rel=0.5)
    hz, v, d = hz_v_slope(inst.geom, _prism_F(truth, s, np.array(meas)))
    vals_a = np.array(vals)
    res_hz = (vals_a[:, 0] - hz + math.pi) % (2 * math.pi) - math.pi
    assert np.std(res_hz) / ARCSEC == pytest.approx(0.5, rel=0.1)
    assert np.std(vals_a[:, 1] - v) / ARCSEC == pytest.approx(0.5, rel=0.1)
    res_d = vals_a[:, 2] * (1 + truth.atm_ppm(np.array(meas)) * 1e-6) - d
    assert np.std(res_d) * 1e3 == pytest.approx(0.5 + 1e-3 * d.mean(), rel=0.1)


def test_fog_loses_lock_and_the_driver_relocks(truth: FeedSupportTruth) -> None:
    s = _station(truth)
    ta = truth.scn.t_start
    p = dict(truth.scn.data["ts"], lost=[[20.0, 50.0]])
    ch = ts_dialogue(Window(truth, 0, ta, ta + 70.0), s, p)
    assert ch.dirs is not None
    dec = _decoder(s)
    obs = [o for t, d, dr in zip(ch.t, ch.data, ch.dirs, strict=True) for o in dec.feed(d, t, dr)]
    assert obs and not any(ta + 20.0 < o.t < ta + 50.0 for o in obs)
    assert any(o.t > ta + 52.0 for o in obs)  # locked in again after the fog
    replies = [
        (t, parse_reply(d)) for t, d, dr in zip(ch.t, ch.data, ch.dirs, strict=True) if dr == "rx"
    ]
    rcs = {r.rc for t, r in replies if r is not None and ta + 21 < t < ta + 49}
    assert 1292 in rcs and 8710 in rcs


def test_paper_mode_cycle_and_10_ms_delay(truth: FeedSupportTruth) -> None:
    s = _station(truth)
    ta = truth.scn.t_start + 100
    inst = make_instrument(truth, s, truth.scn.data["ts"], 3, ta)
    inst.locked = True
    t, meas, lat = ta, [], []
    for trid in range(1, 30):
        req = parse_request(encode_request(2108, (100, 1), trid))
        assert req is not None
        t_rep, _, info = inst.handle(req, t)
        meas.append(info["t_meas"])
        lat.append(t_rep - info["t_meas"])
        t = t_rep + 1.4  # the driver's poll interval
    np.testing.assert_allclose(np.diff(meas), 2.4, atol=1e-9)
    assert min(lat) >= 0.009 and max(lat) <= 0.011
