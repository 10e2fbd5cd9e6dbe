"""One supervised link per enabled sensor: the adapters' transports, reporting every chunk.

Each chunk read (``rx``) or written (``tx``, GeoCOM requests) goes to
``on_chunk(stream, direction, data, t)`` on the event loop (the capture); samples go to
``on_samples(stream, samples)``.

A sensor with ``transport = "zenoh:KEY"`` has no link here: a gateway reads it and puts its
chunks on KEY (``api_schema.raw``; ``zenoh:`` alone means ``<prefix>/raw/<name>``), the bus
subscribes, and ``RawInput`` keeps its account (chunks, bytes, chunks lost on the way, gateway
restarts; ``service.rawinput``) for ``/health``.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from typing import Any

from adapters.geocom_driver import GeoComDriver
from adapters.supervisor import SensorSupervisor
from api_schema.config import FeedNavConfig, Sensor, TotalStationSensor, WeatherSensor
from api_schema.keys import Keys
from service.decoders import DecoderBank
from service.rawinput import RawInput

log = logging.getLogger("feednav.links")

ChunkSink = Callable[[str, str, bytes, float], None]
SampleSink = Callable[[str, list[Any]], None]
PpmSource = Callable[[], float | None]
ZENOH_SCHEME = "zenoh:"


def zenoh_key(s: Sensor, keys: Keys) -> str | None:
    """The key a ``zenoh:`` sensor is read from; None for any other transport."""
    if not s.transport.startswith(ZENOH_SCHEME):
        return None
    return s.transport[len(ZENOH_SCHEME) :] or keys.raw(s.name)


class SensorLinks:
    """The sensors' supervisors.

    Decoding happens in the decoders of ``bank`` (the supervisor of a byte-stream sensor is
    handed that very decoder; a total station's supervisor runs the GeoCOM driver, whose
    chunks go through the bank's capture decoder), so live and replay share one decoder
    per stream.
    """

    def __init__(
        self,
        cfg: FeedNavConfig,
        bank: DecoderBank,
        on_chunk: ChunkSink,
        on_samples: SampleSink,
        ppm_source: PpmSource,
    ) -> None:
        self.cfg = cfg
        self.bank = bank
        self.on_chunk = on_chunk
        self.on_samples = on_samples
        self.ppm_source = ppm_source
        self.sensors: list[Sensor] = [
            s for s in cfg.sensors if s.enabled and not s.transport.startswith(ZENOH_SCHEME)
        ]
        keys = Keys(cfg.output.key_prefix)
        self.raw: dict[str, RawInput] = {}
        for s in cfg.sensors:
            key = zenoh_key(s, keys)
            if s.enabled and key is not None and key != keys.actuators:
                self.raw[s.name] = RawInput(s.name, key)
        # whether a gateway is there for the zenoh: sensors (the service sets this)
        self.raw_up: Callable[[], bool] = lambda: False
        self.weather_streams = {s.name for s in cfg.sensors if isinstance(s, WeatherSensor)}
        self._links: dict[str, SensorSupervisor] = {}
        self._errors: dict[str, str] = {}

    def _make(self, s: Sensor) -> SensorSupervisor:
        name = s.name
        rate = getattr(s, "rate_hz", None)
        if isinstance(s, TotalStationSensor):
            driver = GeoComDriver(
                s.name,
                instrument_delay_s=s.instrument_delay_s,
                ppm_mode=s.ppm_mode,
                ppm_source=self.ppm_source,
                crc=s.crc,
                reply_timeout_s=s.reply_timeout_s,
                poll_interval_s=s.poll_interval_s,
                poll_rate_hz=s.poll_rate_hz,
                measure_rpc=s.measure_rpc,
                timing=s.timing,
                time_sigma_s=s.time_sigma_s,
            )

            def ts_chunk(t: float, direction: str, data: bytes) -> None:
                self.on_chunk(name, direction, data, t)  # captured and decoded by the bank

            return SensorSupervisor(name, s.transport, driver, None, ts_chunk, rate)
        decoder = self.bank.decoders[name]

        def chunk(t: float, direction: str, data: bytes) -> None:
            self.on_chunk(name, direction, data, t)  # captured only

        def samples(batch: list[Any]) -> None:
            self.on_samples(name, batch)

        return SensorSupervisor(name, s.transport, decoder, samples, chunk, rate)

    async def start(self) -> None:
        for s in self.sensors:
            try:
                link = self._make(s)
            except Exception as err:
                self._errors[s.name] = f"{type(err).__name__}: {err}"
                log.error("sensor %s: %s", s.name, self._errors[s.name])
                continue
            self._links[s.name] = link
            await link.start()

    async def stop(self) -> None:
        links = list(self._links.values())
        if links:
            await asyncio.wait_for(
                asyncio.gather(*(link.close() for link in links), return_exceptions=True), 3.0
            )

    def raw_keys(self) -> dict[str, str]:
        """Key -> stream of the ``zenoh:`` sensors."""
        return {r.key: r.name for r in self.raw.values()}

    def is_decoded_by_bank(self, name: str) -> bool:
        """True when chunks of ``name`` are decoded by the bank (total stations, Zenoh)."""
        link = self._links.get(name)
        return link is None or isinstance(link.decoder, GeoComDriver)

    def info(self, name: str) -> dict[str, Any]:
        raw = self.raw.get(name)
        if raw is not None:
            up = self.raw_up()
            now = time.time()
            return {
                "connected": up,
                "state": "subscribed" if up else "no gateway",
                "last_error": None if up else f"no gateway publishes {raw.key}",
                "bytes_rx": raw.bytes_rx,
                "reconnects": raw.restarts,
                "detail": {
                    "key": raw.key,
                    "chunks": raw.chunks,
                    "zenoh_lost": raw.lost,
                    "gateway_restarts": raw.restarts,
                    "last_chunk_age_s": None if raw.last_rx is None else now - raw.last_rx,
                    "last_latency_s": raw.last_latency_s,
                },
            }
        link = self._links.get(name)
        if link is None:
            return {"connected": False, "state": "stopped", "last_error": self._errors.get(name)}
        return link.snapshot().as_dict()
