"""service.decoders: one decoder per enabled sensor, bytes of each wire format to samples."""

from __future__ import annotations

from typing import Any

from adapters.actuators import encode_actuators
from adapters.geocom import encode_reply, encode_request
from adapters.kvh import encode_frame
from adapters.nmea import encode_gga, encode_gst
from adapters.stats import DecoderStats
from adapters.wxt import encode_wxt
from api_schema.config import FeedNavConfig
from api_schema.defaults import default_config
from fusion.types import ActuatorSample, GnssFix, ImuSample, TsObservation, WeatherSample
from service.decoders import ZENOH_ACTUATORS_STREAM, DecoderBank

T = 1582616000.0


def _config(**disabled: bool) -> FeedNavConfig:
    cfg = default_config()
    for s in cfg.sensors:
        if s.name in disabled:
            s.enabled = False
    return cfg


def test_a_decoder_for_every_enabled_sensor_and_the_zenoh_actuator_key() -> None:
    bank = DecoderBank(_config(gnss6=True, ts3=True), extra_actuator_streams=["legs@udp"])
    names = {s.name for s in default_config().sensors} - {"gnss6", "ts3"}
    assert set(bank.decoders) == names | {ZENOH_ACTUATORS_STREAM, "legs@udp"}
    assert bank.kinds["imu_cabin"] == "imu" and bank.kinds["ts1"] == "total_station"
    assert bank.kinds[ZENOH_ACTUATORS_STREAM] == bank.kinds["legs@udp"] == "actuators"
    assert bank.stats("gnss6") is None and isinstance(bank.stats("gnss1"), DecoderStats)


def test_imu_frames_split_across_chunks_become_samples_of_that_imu() -> None:
    bank = DecoderBank(default_config())
    data = b"".join(encode_frame((1e-5, 0.0, 0.0), (0.0, 0.0, 0.049), i) for i in range(1, 11))
    out: list[Any] = []
    for k in range(0, len(data), 50):  # 50-byte reads: frames cut anywhere
        out += bank.feed("imu_cabin", "rx", data[k : k + 50], T + k / 36 * 0.005)
    assert len(out) == 10 and all(isinstance(s, ImuSample) for s in out)
    assert {s.sensor for s in out} == {"imu_cabin"} and [s.seq for s in out] == list(range(1, 11))
    assert abs(out[0].dvel[2] - 0.049) < 1e-7  # float32 on the wire
    st = bank.stats("imu_cabin")
    assert st is not None and st.frames == 10 and st.bytes == 360 and st.dropped == {}


def test_an_imu_faster_than_its_configured_rate_has_the_excess_dropped() -> None:
    bank = DecoderBank(default_config())  # both IMUs configured at 200 Hz
    for rate, name in ((200.0, "imu_cabin"), (400.0, "imu_stewart")):
        for i in range(1, 401):
            frame = encode_frame((0.0, 0.0, 0.0), (0.0, 0.0, 0.049), i)
            bank.feed(name, "rx", frame, T + i / rate)
    cabin, stewart = bank.stats("imu_cabin"), bank.stats("imu_stewart")
    assert cabin is not None and stewart is not None
    assert "over_rate" not in cabin.dropped and cabin.frames == 400
    assert stewart.dropped.get("over_rate", 0) > 50


def test_gnss_weather_and_actuators_decode_to_their_samples() -> None:
    bank = DecoderBank(default_config())
    fixes: list[Any] = []
    for i in range(3):
        t = T + 0.05 * i
        nmea = encode_gga(t, 25.65, 106.85, 1300.0, -30.0, 4) + encode_gst(t, 0.005, 0.006, 0.008)
        fixes += bank.feed("gnss2", "rx", nmea, t + 0.01)
    assert len(fixes) >= 2 and all(isinstance(f, GnssFix) for f in fixes)
    f = fixes[0]
    assert f.antenna == "gnss2" and f.quality == 4 and f.t == T and f.t_rx == T + 0.01
    assert abs(f.h_m - 1270.0) < 1e-9  # ellipsoidal: MSL height + geoid separation
    assert f.sigma_enu_m == (0.006, 0.005, 0.008)  # GST gives lat then lon: E is lon
    (w,) = bank.feed("weather", "rx", encode_wxt(15.0, 70.0, 890.0), T)
    assert isinstance(w, WeatherSample) and (w.temp_c, w.pressure_hpa, w.humidity_pct) == (
        15.0,
        890.0,
        70.0,
    )
    msg = encode_actuators(T, (0.1, 0.2), [2.6] * 6)
    for stream in ("actuators", ZENOH_ACTUATORS_STREAM):
        (a,) = bank.feed(stream, "rx", msg, T + 0.5)
        assert isinstance(a, ActuatorSample) and a.t == T and a.legs_m == (2.6,) * 6
        assert abs(a.ab_rad[0] - 0.1) < 1e-12


def test_geocom_is_decoded_from_the_request_sent_and_the_reply_received() -> None:
    bank = DecoderBank(default_config())
    assert bank.feed("ts1", "rx", encode_reply(0, [1.0, 1.5, 150.0], 1), T) == []  # unasked
    assert bank.feed("ts1", "tx", encode_request(2108, [100, 1], 2), T + 1.0) == []
    (o,) = bank.feed("ts1", "rx", encode_reply(0, [1.0, 1.5, 150.0], 2), T + 1.2)
    assert isinstance(o, TsObservation) and o.station == "ts1"
    assert (o.hz_rad, o.v_rad, o.slope_m, o.t_rx) == (1.0, 1.5, 150.0, T + 1.2)
    assert T + 1.0 < o.t < T + 1.2  # dated between the call and the reply
    st = bank.stats("ts1")
    assert st is not None and st.dropped == {"mismatched": 1} and st.frames == 1


def test_what_is_not_received_or_not_known_gives_nothing_and_is_counted() -> None:
    bank = DecoderBank(default_config())
    frame = encode_frame((0.0, 0.0, 0.0), (0.0, 0.0, 0.049), 1)
    assert bank.feed("imu_cabin", "tx", frame, T) == []  # only GeoCom reads what it sent
    assert bank.feed("gnss9", "rx", b"$GNGGA", T) == []
    assert bank.feed("gnss9", "rx", b"$GNGGA", T) == []
    assert bank.unknown_streams == {"gnss9": 2}


class _Broken:
    """A decoder that fails (the adapters' own never raise: this is the bank's last guard)."""

    def __init__(self) -> None:
        self.stats = DecoderStats()

    def feed(self, data: bytes, t_rx: float) -> list[Any]:
        raise RuntimeError("bug")


def test_a_decoder_that_raises_is_counted_and_the_bank_goes_on() -> None:
    bank = DecoderBank(default_config())
    broken = _Broken()
    bank.decoders["weather"] = broken
    assert bank.feed("weather", "rx", b"0R0,Ta=15.0C\r\n", T) == []
    assert broken.stats.dropped == {"decoder_error": 1}
    assert len(bank.feed("actuators", "rx", encode_actuators(T, (0.0, 0.0), [2.6] * 6), T)) == 1
