"""NMEA as the field delivers it: epochs out of order (UDP), and a GGA before any date."""

from __future__ import annotations

import datetime as dt

import pytest

from adapters.nmea import NmeaDecoder, NmeaSentenceDecoder, encode_gga, encode_gst, encode_rmc
from fusion.types import GnssFix
from tests.adapters.gpsd_logs import DATA, gpsd_reports

T = 1582645930.35  # 2020-02-25 15:52:10.35 UTC
LAT, LON = 25.6529389123, 106.8565944456


def _sentences(k: int, t0: float = T) -> list[bytes]:
    t = t0 + 0.05 * k
    return [
        encode_gga(t, LAT + 1e-7 * k, LON, 1138.7, -30.25, 4),
        encode_gst(t, 0.006, 0.005, 0.0085),
        encode_rmc(t, LAT + 1e-7 * k, LON, 0.01, 30.0),
    ]


def _decode(order: list[tuple[int, int]], t0: float = T) -> tuple[NmeaDecoder, list[GnssFix]]:
    dec = NmeaDecoder("gnss1")
    out: list[GnssFix] = []
    for j, (k, i) in enumerate(order):
        out += dec.feed(_sentences(k, t0)[i], t0 + 0.03 + 0.005 * j)
    return dec, out + dec.flush()


def _k(fixes: list[GnssFix], t0: float = T) -> list[int]:
    return [round((f.t - t0) / 0.05) for f in fixes]


def test_an_epoch_after_a_newer_one_is_emitted_at_its_own_time_and_counted() -> None:
    dec, fixes = _decode([(k, i) for k in (0, 1, 3, 2, 4, 5) for i in range(3)])
    assert _k(fixes) == [0, 1, 3, 2, 4, 5]
    assert all(f.sigma_enu_m is not None and f.vel_en_mps is not None for f in fixes)
    assert fixes[3].lat_deg == pytest.approx(LAT + 2e-7, abs=1e-10)
    assert dec.stats.flagged == {"reordered": 1} and dec.stats.dropped == {}


def test_a_sentence_after_the_next_epochs_first_still_joins_its_epoch() -> None:
    # epoch 1's RMC comes after epoch 2's GGA: once, the decoder closed epoch 1 without it
    # and then made a second, GGA-less epoch 1 of it (dropped as no_gga)
    order = [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (2, 0), (1, 2), (2, 1), (2, 2), (3, 0)]
    order += [(3, 1), (3, 2)]
    dec, fixes = _decode(order)
    assert _k(fixes) == [0, 1, 2, 3]
    assert all(f.sigma_enu_m is not None and f.vel_en_mps is not None for f in fixes)
    assert dec.stats.dropped == {} and dec.stats.flagged == {}


def test_a_sentence_of_an_epoch_already_closed_is_dropped_as_late() -> None:
    # epoch 1's RMC after all of epoch 2: 1 went out (after 2) without its velocity
    order = [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (2, 0), (2, 1), (2, 2), (1, 2)]
    order += [(3, 0), (3, 1), (3, 2)]
    dec, fixes = _decode(order)
    assert _k(fixes) == [0, 2, 1, 3]
    assert fixes[2].vel_en_mps is None and fixes[3].vel_en_mps is not None
    assert dec.stats.dropped == {"late": 1} and dec.stats.flagged == {"reordered": 1}


def test_reordered_epochs_across_midnight() -> None:
    t0 = 1582675200.0 - 0.1  # 2020-02-25 23:59:59.90
    dec, fixes = _decode([(k, i) for k in (0, 1, 3, 2, 4) for i in range(3)], t0)
    assert _k(fixes, t0) == [0, 1, 3, 2, 4]
    assert dec.stats.flagged == {"reordered": 1}


# ---------------------------------------------------------------- the first GGA's date


@pytest.mark.parametrize(
    ("tod_s", "t_rx", "want"),
    [
        # 23:59:59.90 received at 00:00:00.10 the next day: yesterday's date
        (86399.9, 1582675200.1, 1582675199.9),
        # 00:00:00.05 received at 23:59:59.95 (a host clock a little behind): tomorrow's
        (0.05, 1582675199.95, 1582675200.05),
        (57130.35, T + 0.04, T),
    ],
)
def test_a_gga_before_any_date_is_dated_by_the_receive_time(
    tod_s: float, t_rx: float, want: float
) -> None:
    gga = encode_gga(tod_s, LAT, LON, 1138.7, -30.25, 4)
    d = NmeaSentenceDecoder().feed(gga, t_rx)
    assert d[0]["time"] == _iso(want)
    dec = NmeaDecoder("gnss1")
    fixes = dec.feed(gga, t_rx) + dec.flush()
    assert [f.t for f in fixes] == pytest.approx([want], abs=1e-6)


def _iso(t: float) -> str:
    ms = round(t * 1000)
    return dt.datetime.fromtimestamp(ms // 1000, dt.UTC).strftime("%Y-%m-%dT%H:%M:%S.") + (
        f"{ms % 1000:03d}Z"
    )


@pytest.mark.skipif(not DATA.is_dir(), reason="shared gpsd data not present")
def test_the_first_ggas_of_the_gpsd_logs_get_the_date_gpsd_gives_their_cycle() -> None:
    """Fed with receive times (as the service does), every GGA with a position has a time;
    before the first RMC it is the one gpsd reports at the end of that GGA's cycle."""
    dated = 0
    for log in sorted(DATA.glob("*.log")):
        pairs = gpsd_reports(log.stem)
        times = [
            str(r["time"])
            for _, reps in pairs
            for r in reps
            if r.get("class") == "TPV" and "time" in r
        ]
        if not times:
            continue
        # the host's clock while the log was recorded: gpsd's first time, a little later
        first = dt.datetime.fromisoformat(times[0].replace("Z", "+00:00")).timestamp()
        dec = NmeaSentenceDecoder()
        before_date = True
        for raw, _ in pairs:
            got = dec.feed(raw + b"\r\n", first + 0.2)
            typ = raw[3:6]
            if typ in (b"RMC", b"ZDA"):
                before_date = False
            if typ != b"GGA" or not got or "lat" not in got[0]:
                continue
            assert "time" in got[0], (log.name, raw)
            if before_date:
                # gpsd's time of this cycle: its next TPV with a time
                i = next(j for j, (r, _) in enumerate(pairs) if r == raw)
                cycle = next(str(r["time"]) for _, rs in pairs[i:] for r in rs if "time" in r)
                assert got[0]["time"] == cycle, (log.name, raw)
                dated += 1
    assert dated == 3  # the three GGAs that came without a time before
