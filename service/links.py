"""One supervised link per enabled sensor: the adapters' transports, reporting every chunk.

Each chunk read (``rx``) or written (``tx``, GeoCOM requests) goes to
``on_chunk(stream, direction, data, t)`` on the event loop, where the service captures and
decodes it (``service.decoders.DecoderBank``): the links move bytes, nothing else.
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib
import logging
from collections.abc import Callable
from typing import Any

from api_schema.config import FeedNavConfig, Sensor, TotalStationSensor, WeatherSensor

log = logging.getLogger("feednav.links")

ChunkSink = Callable[[str, str, bytes, float], None]
PpmSource = Callable[[], float | None]


class SensorLinks:
    def __init__(self, cfg: FeedNavConfig, on_chunk: ChunkSink, ppm_source: PpmSource) -> None:
        self.cfg = cfg
        self.on_chunk = on_chunk
        self.ppm_source = ppm_source
        self.sensors: list[Sensor] = [
            s for s in cfg.sensors if s.enabled and not s.transport.startswith("zenoh:")
        ]
        self.weather_streams = {s.name for s in cfg.sensors if isinstance(s, WeatherSensor)}
        self._links: dict[str, Any] = {}
        self._tasks: list[asyncio.Task[Any]] = []
        self._errors: dict[str, str] = {}

    def _make(self, s: Sensor) -> Any:
        Supervisor = importlib.import_module("adapters.supervisor").Supervisor

        name = s.name

        def chunk(t: float, direction: str, data: bytes) -> None:
            self.on_chunk(name, direction, data, t)

        if isinstance(s, TotalStationSensor):
            from adapters.geocom import GeoComDriver

            driver = GeoComDriver(
                s.name,
                instrument_delay_s=s.instrument_delay_s,
                ppm_mode=s.ppm_mode,
                ppm_source=self.ppm_source,
                crc=s.crc,
                reply_timeout_s=s.reply_timeout_s,
                poll_interval_s=s.poll_interval_s,
                on_chunk=chunk,
            )
            return Supervisor(s.name, s.transport, on_chunk=chunk, driver=driver)
        return Supervisor(s.name, s.transport, on_chunk=chunk)

    async def start(self) -> None:
        for s in self.sensors:
            try:
                link = self._make(s)
            except Exception as err:  # transport not available
                self._errors[s.name] = f"{type(err).__name__}: {err}"
                log.error("sensor %s: %s", s.name, self._errors[s.name])
                continue
            self._links[s.name] = link
            self._tasks.append(asyncio.create_task(link.run(), name=f"link:{s.name}"))

    async def stop(self) -> None:
        for link in self._links.values():
            with contextlib.suppress(Exception):
                link.stop()
        if self._tasks:
            _, pending = await asyncio.wait(self._tasks, timeout=2.0)
            for t in pending:
                t.cancel()
            for t in self._tasks:
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await t
        self._tasks.clear()

    def info(self, name: str) -> dict[str, object]:
        link = self._links.get(name)
        if link is None:
            return {"connected": False, "state": "stopped", "error": self._errors.get(name)}
        info = getattr(link, "info", None)
        if callable(info):
            d = info()
            if isinstance(d, dict):
                return d
        return {"connected": True, "state": "connected"}
