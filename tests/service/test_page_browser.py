"""The operator page in a real headless Chromium, as the person on duty would see it."""

from __future__ import annotations

import io
import os
import random
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi import FastAPI

from api_schema.defaults import default_config
from service.settings import save_config, validate_config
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
            assert re.fullmatch(r"1 h 0[12] min", page.inner_text("#card-stewart .mode-since"))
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
            assert re.fullmatch(r"\d s", page.inner_text("#card-cabin .mode-since"))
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


# ---- end to end: `feednav demo` on free ports, the simulator streaming, a real browser ----

REPO = Path(__file__).resolve().parents[2]
GNSS = [f"gnss{k}" for k in range(1, 7)]


def _port_free(port: int) -> bool:
    for kind in (socket.SOCK_STREAM, socket.SOCK_DGRAM):
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return False
    return True


def free_base_port(span: int = 46) -> int:
    """A base port whose next ``span`` ports are free for TCP and UDP on loopback."""
    rng = random.Random(os.getpid() ^ int(time.time()))
    for _ in range(200):
        base = rng.randrange(20000, 60000, 50)
        if all(_port_free(base + k) for k in range(1, span + 1)):
            return base
    raise RuntimeError("no free block of ports")


class Child:
    """A subprocess in its own session whose output lines are collected by a thread."""

    def __init__(self, cmd: list[str], cwd: Path) -> None:
        self.proc = subprocess.Popen(
            cmd,
            cwd=cwd,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        self.lines: list[str] = []
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def wait_line(self, prefix: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in list(self.lines):
                if line.startswith(prefix):
                    return line
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"no line {prefix!r}; output:\n" + "\n".join(self.lines[-40:]))

    def stop(self) -> int | None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        self.reader.join(5)
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        return self.proc.returncode


@pytest.mark.slow
def test_demo_end_to_end(browser: Any, tmp_path: Path):
    base = free_base_port()
    cfg_path = tmp_path / "demo.toml"
    raw = default_config(base_port=base).model_dump(mode="python")
    raw["filter"]["fine_align_s"] = 10.0  # reach GNSS/INS within the test's time
    raw["capture"]["directory"] = str(tmp_path / "captures")
    save_config(validate_config(raw, "test"), cfg_path, comments=True)
    control = tmp_path / "silenced.txt"
    feednav = [sys.executable, "-m", "service.cli"]
    if (Path(sys.executable).parent / "feednav").exists():
        feednav = [str(Path(sys.executable).parent / "feednav")]
    # The simulator is started here rather than by the demo so that the test holds its
    # control file (which sensors are silenced).
    demo = Child(
        [
            *feednav,
            "demo",
            "--config",
            str(cfg_path),
            "--no-simulator",
            "--workdir",
            str(tmp_path),
            "--http-port",
            "0",
            "--zenoh-listen",
            f"tcp/127.0.0.1:{base + 45}",
            "--status-interval",
            "0",
            "--duration",
            "120",
        ],
        cwd=REPO,
    )
    sim: Child | None = None
    page = None
    try:
        url = demo.wait_line("REST http://", 30).split()[1]
        sim = Child(
            [
                sys.executable,
                "-m",
                "simulator.live",
                "--config",
                str(cfg_path),
                "--control-file",
                str(control),
                "--duration",
                "120",
            ],
            cwd=REPO,
        )
        page = browser.new_page(viewport=VIEWPORT)
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(url + "/")
        page.wait_for_selector("#conn.state-good", timeout=15_000)
        x = page.locator('#card-cabin [data-k="x"]')
        page.wait_for_function(
            "() => /\\d/.test(document.querySelector('#card-cabin [data-k=\"x\"]').textContent)",
            timeout=30_000,
        )
        first = x.inner_text()
        page.wait_for_function(
            "(v) => document.querySelector('#card-cabin [data-k=\"x\"]').textContent !== v",
            arg=first,
            timeout=10_000,
        )
        page.wait_for_selector('#card-cabin[data-mode="gnss_ins"]', timeout=45_000)
        page.wait_for_selector('tr[data-sensor="gnss1"].row-good', timeout=10_000)
        shot = tmp_path / "operator-page.png"
        page.screenshot(path=str(shot), full_page=True)
        if os.environ.get("FEEDNAV_SCREENSHOT"):
            shutil.copyfile(shot, os.environ["FEEDNAV_SCREENSHOT"])

        # The six GNSS receivers stop: their rows turn red and the cabin coasts on its SINS.
        control.write_text("\n".join(GNSS) + "\n")
        for name in GNSS:
            page.wait_for_selector(f'tr[data-sensor="{name}"].row-bad', timeout=15_000)
        page.wait_for_selector('#card-cabin[data-mode="ins_only"]', timeout=15_000)
        assert "INS ONLY" in page.inner_text("#card-cabin .mode")
        assert page.locator('tr[data-sensor="imu_cabin"].row-bad').count() == 0
        page.screenshot(path=str(tmp_path / "operator-page-gnss-lost.png"), full_page=True)
        assert errors == []
        # the engineer on call sees the same from the terminal
        status = subprocess.run(
            [*feednav, "status", "--url", url],
            capture_output=True,
            text=True,
            timeout=30,
            cwd=REPO,
        )
        assert status.returncode == 0, status.stdout + status.stderr
        assert "cabin    ins_only" in status.stdout
        assert "gnss1, gnss2 and 4 more" in status.stdout
    finally:
        if page is not None:
            page.close()
        if sim is not None:
            sim.stop()
        rc = demo.stop()
    assert rc == 0, "\n".join(demo.lines[-30:])
