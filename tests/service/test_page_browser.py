"""The operator page in a real headless Chromium, as the person on duty would see it."""

from __future__ import annotations

import io
import os
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi import FastAPI

from service.stream import make_router
from tests.service.live_http import FakePlant, LiveServer

pytestmark = pytest.mark.browser

CHROMIUM = os.environ.get("FEEDNAV_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
VIEWPORT = {"width": 1920, "height": 1080}


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    if not Path(CHROMIUM).exists():
        pytest.skip(f"no Chromium at {CHROMIUM} (apt-get install chromium, or FEEDNAV_CHROMIUM)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="python playwright not installed")
    with sync_api.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


class Ticker:
    """Moves the fake plant at 20 Hz in a thread, as the fusion would."""

    def __init__(self, plant: FakePlant) -> None:
        self.plant = plant
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self.stop.wait(0.05):
            self.plant.advance()

    def __enter__(self) -> Ticker:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(5)


def boxes(page: Any) -> dict[str, Any]:
    sel = [
        "#card-cabin",
        "#card-stewart",
        "#sensors-card",
        "#side-card",
        "#conn",
        "#card-cabin .mode",
        "#card-cabin canvas",
        'tr[data-sensor="ts6"]',
    ]
    return {s: page.locator(s).bounding_box() for s in sel}


def plot_ink(page: Any, body: str) -> int:
    return int(
        page.evaluate(
            """(body) => {
              const c = document.querySelector(`#card-${body} canvas`);
              const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
              let n = 0;
              for (let i = 0; i < d.length; i += 4) if (d[i] + d[i + 1] + d[i + 2] > 200) n++;
              return n;
            }""",
            body,
        )
    )


def grey_stats(page: Any, selector: str) -> tuple[float, float]:
    """Mean and spread of the grey level of an element seen through a grey screen."""
    image_mod = pytest.importorskip("PIL.Image")
    png = page.locator(selector).screenshot()
    img = image_mod.open(io.BytesIO(png)).convert("L")
    px = img.tobytes()
    mean = sum(px) / len(px)
    return mean, (sum((p - mean) ** 2 for p in px) / len(px)) ** 0.5


def check_grey_readable(page: Any) -> None:
    """Health and mode must differ on a monochrome screen, not only in hue."""
    page.evaluate("document.documentElement.style.filter = 'grayscale(1)'")
    try:
        good_row = grey_stats(page, 'tr[data-sensor="gnss2"] td.bad')
        bad_row = grey_stats(page, 'tr[data-sensor="gnss3"] td.bad')
        good_mode = grey_stats(page, "#card-stewart .mode")
        warn_mode = grey_stats(page, "#card-cabin .mode")
    finally:
        page.evaluate("document.documentElement.style.filter = ''")
    assert abs(bad_row[0] - good_row[0]) > 20, (good_row, bad_row)
    assert abs(warn_mode[0] - good_mode[0]) > 20, (good_mode, warn_mode)
    assert page.inner_text('tr[data-sensor="gnss3"] td.status') != page.inner_text(
        'tr[data-sensor="gnss2"] td.status'
    )


def test_page_follows_the_service(browser: Any, tmp_path: Path):
    plant = FakePlant()
    router = make_router(plant.snapshot, 10.0)
    app = FastAPI()
    app.include_router(router)
    server = LiveServer(app).start()
    page = browser.new_page(viewport=VIEWPORT)
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    try:
        now = time.time()
        plant.extra["history"] = {
            "cabin": [plant.pose("cabin", now - 60.0 + 0.5 * k) for k in range(120)]
        }
        with Ticker(plant):
            page.goto(server.url + "/")
            page.wait_for_selector("#conn.state-good", timeout=10_000)
            assert page.evaluate("state.history.cabin.length") >= 120, "seeded from history"
            assert page.evaluate("state.history.stewart.length") < 20
            assert "LIVE" in page.inner_text("#conn")
            x = page.locator('#card-cabin [data-k="x"]')
            first = x.inner_text()
            assert first.endswith(" m") and first.strip() != "— m"
            page.wait_for_function(
                "(v) => document.querySelector('#card-cabin [data-k=\"x\"]').textContent !== v",
                arg=first,
                timeout=5_000,
            )
            assert page.inner_text("#card-cabin .mode").strip().endswith("GNSS/INS")
            assert page.inner_text("#card-stewart .mode-since") == "1 h 01 min"
            assert page.locator("#sensors tbody tr").count() == len(plant.sensors)
            assert page.locator("#sensors tr.row-bad").count() == 0
            good_bg = page.eval_on_selector(
                'tr[data-sensor="gnss3"] td.name', "e => getComputedStyle(e).backgroundImage"
            )
            config_text = page.inner_text("#config")
            assert "origin_ecef_m" in config_text and "********" in config_text
            assert "s3cr3t" not in page.content()
            layout = boxes(page)

            # A GNSS receiver is lost and the cabin coasts on its SINS.
            plant.down.add("gnss3")
            plant.bad_frames["imu_cabin"] = {"crc": 3, "sync": 12}
            plant.set_mode("cabin", "ins_only")
            row = page.locator('tr[data-sensor="gnss3"]')
            page.wait_for_selector('tr[data-sensor="gnss3"].row-bad', timeout=5_000)
            assert row.get_attribute("data-ok") == "false"
            assert "FAIL" in row.locator("td.status").inner_text()
            bad_bg = page.eval_on_selector(
                'tr[data-sensor="gnss3"] td.name', "e => getComputedStyle(e).backgroundImage"
            )
            assert bad_bg != good_bg and "rgba(248, 81, 73" in bad_bg  # red, and striped
            assert page.locator("#sensors tr.row-bad").count() == 1
            page.wait_for_selector("#card-cabin .mode.state-warn", timeout=5_000)
            assert "INS ONLY" in page.inner_text("#card-cabin .mode")
            assert page.inner_text("#card-cabin .mode-since") in ("0 s", "1 s", "2 s")
            imu_bad = page.inner_text('tr[data-sensor="imu_cabin"] td.bad')
            assert imu_bad == "crc 3, sync 12"
            time.sleep(1.0)  # a little history for the plot
            assert plot_ink(page, "cabin") > 500
            shot = tmp_path / "operator-page.png"
            page.screenshot(path=str(shot), full_page=True)
            assert shot.stat().st_size > 20_000
            assert boxes(page) == layout, "nothing moves when states change"
            check_grey_readable(page)

            # The service restarts: the page says so, then picks up again by itself.
            port = server.port
            server.stop(before=router.close_streams)
            page.wait_for_selector("#conn.state-bad", timeout=8_000)
            assert "DISCONNECTED" in page.inner_text("#conn") or "STOPPING" in page.inner_text(
                "#conn"
            )
            assert "stale" in (page.get_attribute("body", "class") or "")
            assert boxes(page) == layout
            plant.down.clear()
            router = make_router(plant.snapshot, 10.0)
            app2 = FastAPI()
            app2.include_router(router)
            server = LiveServer(app2, port=port).start()
            page.wait_for_selector("#conn.state-good", timeout=15_000)
            page.wait_for_selector('tr[data-sensor="gnss3"].row-good', timeout=5_000)
            assert "stale" not in (page.get_attribute("body", "class") or "")
        assert errors == []
    finally:
        page.close()
        server.stop(before=router.close_streams)


def test_plot_history_stays_bounded(browser: Any):
    plant = FakePlant()
    router = make_router(plant.snapshot, 10.0)
    app = FastAPI()
    app.include_router(router)
    with LiveServer(app) as server:
        page = browser.new_page(viewport=VIEWPORT)
        try:
            page.goto(server.url + "/")
            page.wait_for_selector("#conn.state-good", timeout=10_000)
            n, span = page.evaluate(
                """() => {
                  const p = structuredClone(state.lastPose.stewart);
                  for (let k = 0; k < 20000; k++) { p.t += 0.1; remember('stewart', p); }
                  const h = state.history.stewart;
                  return [h.length, h[h.length - 1][0] - h[0][0]];
                }"""
            )
        finally:
            page.close()
            router.close_streams()
    # 2000 s of poses at 10 Hz: five minutes kept, one point per 0.2 s
    assert 1400 <= n <= 1510
    assert 295 <= span <= 300


def test_page_retries_when_the_stream_is_refused(browser: Any):
    plant = FakePlant()
    router = make_router(plant.snapshot, 10.0, max_streams=1)
    app = FastAPI()
    app.include_router(router)
    with LiveServer(app) as server:
        first = browser.new_page(viewport=VIEWPORT)
        second = browser.new_page(viewport=VIEWPORT)
        try:
            first.goto(server.url + "/")
            first.wait_for_selector("#conn.state-good", timeout=10_000)
            second.goto(server.url + "/")
            second.wait_for_selector("#conn.state-bad", timeout=5_000)
            time.sleep(1.0)
            assert router.refused >= 1
            assert second.locator("#conn.state-bad").count() == 1
            first.close()  # the slot frees; the second page gets it on its next try
            second.wait_for_selector("#conn.state-good", timeout=15_000)
        finally:
            second.close()
            if not first.is_closed():
                first.close()
            router.close_streams()
