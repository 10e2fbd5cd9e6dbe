"""What the fusion service (``service.app``) and the gateway (``service.gateway``) share.

Both implement ``service.api.ServiceView`` over a configuration they were started with
(``running``) and one ``PUT /config`` may replace for the next start (``config``); both read
sensor links, keep the newest weather for the total stations' ppm, may capture every chunk,
serve HTTP and run until a stop event. ``ServiceBase`` holds that part once (with the
keywords both are started with, ``StartedFrom``, and the snapshot both serve); the sensor
health rule both apply is ``sensor_problem``.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict

from api_schema.config import FeedNavConfig
from api_schema.health import Health
from api_schema.keys import Keys
from api_schema.pose import Pose
from fusion.types import WeatherSample
from service.capture import CaptureWriter, capture_name
from service.decoders import DecoderBank
from service.http import HttpServer
from service.links import SensorLinks
from service.messages import pose_model
from service.metrics import Metrics
from service.settings import changed_sections, redacted, save_config

if TYPE_CHECKING:
    from typing_extensions import Unpack


class StartedFrom(TypedDict, total=False):
    """The keywords a service or gateway is started with: the file its configuration was
    read from (``PUT /config`` saves there; None: nowhere), the key its API asks for."""

    config_path: str | Path | None
    api_key: str | None


def sensor_problem(
    kind: str, nominal_hz: float | None, connected: bool, age: float | None, error: Any
) -> str | None:
    """Why a sensor is not ok (None: it is): not connected, no sample yet, or silent for
    longer than 3 sample periods (at least 1 s; 10 s for a total station or an unknown rate)."""
    if not connected:
        return str(error or "not connected")
    if age is None:
        return "no samples yet"
    limit = 10.0 if kind == "total_station" or not nominal_hz else max(3.0 / nominal_hz, 1.0)
    if age > limit:
        return f"silent for {age:.1f} s"
    return None


class ServiceBase:
    """The configuration, weather, capture, HTTP and task frame of a running process.

    Its sensor links hand every chunk to ``_link_chunk`` and every batch of decoded samples
    to ``_samples``, which a subclass defines."""

    metrics_: Metrics

    def __init__(self, cfg: FeedNavConfig, **started: Unpack[StartedFrom]) -> None:
        config_path = started.get("config_path")
        self._cfg = cfg
        self.running = cfg  # what this process runs; PUT /config may change _cfg for later
        self.config_path = Path(config_path) if config_path is not None else None
        self._api_key = started.get("api_key")
        self.instance = cfg.output.instance
        self.keys = Keys(cfg.output.key_prefix)
        self.bank = DecoderBank(cfg)
        self.capture: CaptureWriter | None = None
        self.http: HttpServer | None = None
        self.started_at = time.time()
        self._ready = False
        self._stopping = False
        self._tasks: list[asyncio.Task[Any]] = []
        self._last_weather: tuple[float, float, float] | None = None
        self.links = SensorLinks(cfg, self.bank, self._link_chunk, self._samples, self._ppm)
        self.last_pose: dict[str, dict[str, Any]] = {}  # a body's last pose (a gateway: none)

    def _link_chunk(self, stream: str, direction: str, data: bytes, t: float) -> None:
        raise NotImplementedError

    def _samples(self, stream: str, samples: list[Any]) -> None:
        raise NotImplementedError

    # ---- ServiceView

    @property
    def config(self) -> FeedNavConfig:
        return self._cfg

    @property
    def api_key(self) -> str | None:
        return self._api_key

    def metrics(self) -> tuple[bytes, str]:
        return self.metrics_.render()

    @property
    def ready(self) -> bool:
        raise NotImplementedError

    def health(self) -> Health:
        raise NotImplementedError

    def _health(self, now: float, **parts: Any) -> Health:
        """``health()``'s document: the process's own fields and its capture, then ``parts``
        (role, navigators, sensors, Zenoh, problems, ...)."""
        return Health(
            t=now,
            instance=self.instance,
            ready=self.ready,
            uptime_s=now - self.started_at,
            capture=self.capture.info() if self.capture is not None else {"enabled": False},
            **parts,
        )

    def pose(self, body: str) -> Pose | None:
        d = self.last_pose.get(body)
        return pose_model(d) if d is not None else None

    def snapshot(self) -> dict[str, Any]:
        return {
            "t": time.time(),
            "poses": {b: self.last_pose.get(b) for b in ("cabin", "stewart")},
            "health": self.health().model_dump(mode="json"),
            "config": redacted(self._cfg),
        }

    async def _persist(self, new: FeedNavConfig) -> tuple[list[str], str | None]:
        """The sections ``new`` changes, and where it was saved (atomic; None: not saved)."""
        sections = changed_sections(self._cfg, new)
        persisted = None
        if self.config_path is not None and sections:
            await asyncio.to_thread(save_config, new, self.config_path, True)
            persisted = str(self.config_path)
        return sections, persisted

    # ---- weather, for the total stations' ppm

    def _note_weather(self, stream: str, samples: list[Any]) -> None:
        if stream in self.links.weather_streams and samples:
            w = samples[-1]
            if isinstance(w, WeatherSample):
                self._last_weather = (w.temp_c, w.pressure_hpa, w.humidity_pct)

    def _ppm(self) -> float | None:
        if self._last_weather is None:
            return None
        from fusion.atmosphere import ppm_tm30

        return ppm_tm30(*self._last_weather)

    # ---- lifecycle

    @property
    def http_port(self) -> int | None:
        return self.http.port if self.http is not None else None

    @property
    def rest_url(self) -> str:
        host = self.running.rest.host
        return f"http://{host}:{self.http_port or self.running.rest.port}"

    def _start_capture(self) -> None:
        """Open the capture file (when configured) and its periodic sync."""
        cfg = self.running
        if cfg.capture.enabled:
            path = Path(cfg.capture.directory) / capture_name(self.instance)
            self.capture = CaptureWriter(
                path, redacted(cfg), cfg.capture.flush_interval_s, cfg.capture.fsync
            )
            self._tasks.append(asyncio.create_task(self._capture_sync_loop(self.capture)))

    async def _capture_sync_loop(self, cap: CaptureWriter) -> None:
        while True:
            await asyncio.sleep(cap.flush_interval_s)
            await asyncio.to_thread(cap.sync)

    async def _stop_tasks_and_outputs(self, close_bus: Callable[[], Awaitable[None]]) -> None:
        """Cancel and await the tasks, then close the Zenoh session, HTTP and the capture."""
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        self._tasks.clear()
        await close_bus()
        if self.http is not None:
            await self.http.stop()
        if self.capture is not None:
            await asyncio.to_thread(self.capture.close)

    async def start(self, stop: asyncio.Event) -> bool:
        raise NotImplementedError

    async def shutdown(self) -> None:
        raise NotImplementedError

    async def run(
        self, stop: asyncio.Event, on_started: Callable[[Any], None] | None = None
    ) -> None:
        """``start``, then (if it came up) ``on_started(self)`` and wait for ``stop``; always
        ``shutdown``."""
        try:
            if await self.start(stop):
                if on_started is not None:
                    on_started(self)
                await stop.wait()
        finally:
            await self.shutdown()
