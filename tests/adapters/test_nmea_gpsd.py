"""The NMEA decoder against gpsd's own decoding of real receivers' logs (shared/data/gpsd-nmea).

Each ``*.chk`` lists the log's sentences, each followed by the JSON gpsd reported after it.
For every TPV (and GST) report, the fields the sentence itself carries must agree with ours:
position to 1e-9 deg, heights to 1 mm, time to the centisecond, speed and track to gpsd's
printed precision. Both field readers (fast path and pynmeagps) are checked, and against each
other.
"""

from __future__ import annotations

import datetime as dt

import pytest

from adapters.nmea import NmeaSentenceDecoder
from tests.adapters.gpsd_logs import DATA, gpsd_reports

LOGS = sorted(p.stem for p in DATA.glob("*.log")) if DATA.is_dir() else []

TOL = {
    "lat": 1e-9,
    "lon": 1e-9,
    "altHAE": 1e-3,
    "altMSL": 1e-3,
    "speed": 5e-4 + 1e-9,
    "track": 5e-5 + 1e-9,
}
# The fields each sentence carries itself; gpsd carries the others over from earlier ones.
OWN = {
    "GGA": ("lat", "lon", "altHAE", "altMSL"),
    "RMC": ("lat", "lon", "speed", "track", "time"),
    "VTG": ("speed", "track"),
    "ZDA": ("time",),
}


def _t(iso: str) -> float:
    return dt.datetime.fromisoformat(iso.replace("Z", "+00:00")).timestamp()


def _compare(name: str, fast: bool) -> int:
    dec = NmeaSentenceDecoder(fast=fast)
    compared = 0
    for sentence, reports in gpsd_reports(name):
        mine_list = dec.feed(sentence + b"\r\n")
        mine = mine_list[0] if mine_list else None
        typ = sentence[3:6].decode()
        for rep in reports:
            if rep.get("class") == "GST" and typ == "GST":
                assert mine is not None, sentence
                for ours, theirs in (
                    ("sigma_lat", "lat"),
                    ("sigma_lon", "lon"),
                    ("sigma_alt", "alt"),
                ):
                    if theirs in rep:
                        assert mine[ours] == pytest.approx(rep[theirs], abs=5e-4), sentence
                if "time" in mine:
                    assert abs(_t(mine["time"]) - _t(rep["time"])) < 0.005
                compared += 1
            if rep.get("class") != "TPV" or typ not in OWN:
                continue
            assert mine is not None, f"gpsd decoded {sentence!r}, we refused it"
            for key in OWN[typ]:
                if key in rep and rep.get("mode", 0) >= 2:
                    assert key in mine, (key, sentence)
                if key not in mine or (key != "time" and rep.get("mode", 0) < 2):
                    continue  # gpsd prints no position or velocity without a fix
                assert key in rep, (key, sentence, mine)
                if key == "time":
                    assert abs(_t(mine["time"]) - _t(rep["time"])) < 0.005, sentence
                else:
                    assert abs(mine[key] - rep[key]) <= TOL[key], (key, sentence, mine[key])
                compared += 1
    return compared


@pytest.mark.skipif(not LOGS, reason="shared gpsd data not present")
@pytest.mark.parametrize("name", LOGS)
@pytest.mark.parametrize("fast", [True, False], ids=["fast", "pynmeagps"])
def test_agrees_with_gpsd(name: str, fast: bool) -> None:
    assert _compare(name, fast) > 10


@pytest.mark.skipif(not LOGS, reason="shared gpsd data not present")
@pytest.mark.parametrize("name", LOGS)
def test_fast_path_agrees_with_pynmeagps(name: str) -> None:
    data = (DATA / f"{name}.log").read_bytes()
    fast = NmeaSentenceDecoder(fast=True)
    slow = NmeaSentenceDecoder(fast=False)
    a, b = fast.feed(data), slow.feed(data)
    assert len(a) == len(b) > 10
    for x, y in zip(a, b, strict=True):
        assert x.keys() == y.keys()
        for k, v in x.items():
            if isinstance(v, float):
                assert v == pytest.approx(y[k], abs=1e-9), (k, x)
            else:
                assert v == y[k]
    assert fast.stats.dropped == slow.stats.dropped


@pytest.mark.skipif(not LOGS, reason="shared gpsd data not present")
@pytest.mark.parametrize("name", LOGS)
def test_epoch_decoder_on_real_logs(name: str) -> None:
    from adapters.nmea import NmeaDecoder

    data = (DATA / f"{name}.log").read_bytes()
    fast, slow = NmeaDecoder(name, fast=True), NmeaDecoder(name, fast=False)
    a = fast.feed(data, 1.7e9) + fast.flush()
    b = slow.feed(data, 1.7e9) + slow.flush()
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x.t == y.t and x.quality == y.quality and x.n_sats == y.n_sats
        assert x.lat_deg == pytest.approx(y.lat_deg, abs=1e-9)
        assert x.h_m == pytest.approx(y.h_m, abs=1e-6)
    # one fix per GGA with a position (gpsd's rule: quality > 0 and satellites used)
    n_gga = sum(
        1
        for d in NmeaSentenceDecoder().feed(data)
        if d["sentence"] == "GGA" and "lat" in d and "altMSL" in d
    )
    assert len(a) == n_gga
