"""Sensor configuration -> the adapters' decoders, one per capture stream.

``DecoderBank`` is the single place bytes become samples, live and in replay: each stream
(the sensor's name) has its decoder; GeoCOM streams are decoded from both directions (the
requests the driver sent and the replies it got), so a replay rebuilds the very same
observations the live driver produced.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING, Any, Protocol

from adapters.actuators import ActuatorDecoder
from adapters.geocom import GeoComCaptureDecoder
from adapters.kvh import KvhDecoder
from adapters.nmea import NmeaDecoder
from adapters.stats import DecoderStats
from adapters.wxt import WxtDecoder
from api_schema.config import (
    ActuatorSensor,
    FeedNavConfig,
    GnssSensor,
    ImuSensor,
    Sensor,
    TotalStationSensor,
    WeatherSensor,
)

if TYPE_CHECKING:  # (types only: a gateway decodes without the navigators)
    from service.pipeline import Sample

ZENOH_ACTUATORS_STREAM = "actuators@zenoh"
# an IMU sending faster than this times its configured rate has the excess dropped (over_rate)
IMU_MAX_RATE_FACTOR = 1.1


class Decoder(Protocol):
    stats: DecoderStats

    def feed(self, data: bytes, t_rx: float) -> list[Any]: ...


def make_decoder(s: Sensor) -> Decoder | GeoComCaptureDecoder:
    """The decoder of one sensor's byte stream."""
    if isinstance(s, ImuSensor):
        return KvhDecoder(
            s.rate_hz,
            s.name,
            gyro_range_deg_s=s.spec.gyro_range_deg_s,
            accel_range_g=s.spec.accel_range_g,
            max_rate_factor=IMU_MAX_RATE_FACTOR,
            reorder_frames=s.reorder_frames,
        )
    if isinstance(s, GnssSensor):
        return NmeaDecoder(s.name)
    if isinstance(s, TotalStationSensor):
        return GeoComCaptureDecoder(
            s.name,
            s.instrument_delay_s,
            s.reply_timeout_s,
            timing=s.timing,
            time_sigma_s=s.time_sigma_s,
        )
    if isinstance(s, WeatherSensor):
        return WxtDecoder(s.name)
    if isinstance(s, ActuatorSensor):
        return ActuatorDecoder()
    raise ValueError(f"no decoder for sensor kind {s.kind!r}")


class DecoderBank:
    """Decoders for every enabled sensor of a configuration (plus the Zenoh actuator key)."""

    def __init__(self, cfg: FeedNavConfig, extra_actuator_streams: Iterable[str] = ()) -> None:
        self.decoders: dict[str, Decoder | GeoComCaptureDecoder] = {}
        self.kinds: dict[str, str] = {}
        for s in cfg.sensors:
            if s.enabled:
                self.decoders[s.name] = make_decoder(s)
                self.kinds[s.name] = s.kind
        for name in (ZENOH_ACTUATORS_STREAM, *extra_actuator_streams):
            if name not in self.decoders:
                self.decoders[name] = ActuatorDecoder()
                self.kinds[name] = "actuators"
        self.unknown_streams: dict[str, int] = {}

    def feed(self, stream: str, direction: str, data: bytes, t: float) -> list[Sample]:
        """Decode one chunk of ``stream`` seen at host time ``t``; never raises."""
        dec = self.decoders.get(stream)
        if dec is None:
            self.unknown_streams[stream] = self.unknown_streams.get(stream, 0) + 1
            return []
        try:
            if isinstance(dec, GeoComCaptureDecoder):
                return list(dec.feed(data, t, direction))
            if direction != "rx":
                return []
            samples: list[Any] = dec.feed(data, t)  # a new list from every decoder: no copy
            return samples
        except Exception:
            dec.stats.drop("decoder_error")
            return []

    def stats(self, stream: str) -> DecoderStats | None:
        dec = self.decoders.get(stream)
        return dec.stats if dec is not None else None
