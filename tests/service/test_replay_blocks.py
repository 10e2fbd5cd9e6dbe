"""Replay reproduces live, whatever the block of records it reads at a time.

A short paper and a short field capture are replayed with blocks of 1, 97 and 512 records:
the trajectories, the published poses and replay.json are the same bytes, and the
navigators' status() (which may update their state) is asked at the same samples each time:
those of a live run, where ``DecoderBank.feed`` decodes each record as it arrives and the
``FusionTask`` feeds the samples one by one. The live run's estimates are replay's rows.
"""

from __future__ import annotations

import asyncio
import csv
import io
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

import service.replay as replay
from fusion.navigator import CabinNavigator
from fusion.stewart_navigator import StewartNavigator
from fusion.types import NavEstimate
from service.capture import CaptureReader
from service.decoders import DecoderBank
from service.fusion_task import FusionTask
from service.messages import pose_bytes
from service.pipeline import Pipeline, PoseDecimator
from service.settings import validate_config
from tests.short_scenario import short_blocks, simulated_capture

BLOCKS = (1, 97, 512)  # one record at a time; a prime, that cuts anywhere; replay's default
OUTPUTS = ("est_cabin.csv", "est_stewart.csv", "published.jsonl")


@pytest.fixture(scope="module", params=["paper", "field"])
def capture(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 45 s cut of the paper and the field scenario (``short_blocks``)."""
    base = request.param
    return simulated_capture(tmp_path_factory.mktemp(f"blocks-{base}"), short_blocks(base), seed=3)


class StatusCalls:
    """Where in the sample stream the navigators' status() is called: (navigator, the
    number of samples the pipeline had been given so far)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.fed = 0
        self.calls: list[tuple[str, int]] = []
        feed, cabin_status, stewart_status = (
            Pipeline.feed_one,  # (feed's too: it is feed_one in a list)
            CabinNavigator.status,
            StewartNavigator.status,
        )

        def counting_feed(pipeline: Pipeline, s: Any) -> NavEstimate | None:
            self.fed += 1
            return feed(pipeline, s)

        def cabin(nav: CabinNavigator, now: float | None = None) -> Any:
            self.calls.append(("cabin", self.fed))
            return cabin_status(nav, now)

        def stewart(nav: StewartNavigator) -> Any:
            self.calls.append(("stewart", self.fed))
            return stewart_status(nav)

        monkeypatch.setattr(Pipeline, "feed_one", counting_feed)
        monkeypatch.setattr(CabinNavigator, "status", cabin)
        monkeypatch.setattr(StewartNavigator, "status", stewart)

    def take(self) -> list[tuple[str, int]]:
        out, self.calls, self.fed = self.calls, [], 0
        return out


def _replay_json(path: Path) -> dict[str, Any]:
    d: dict[str, Any] = json.loads(path.read_text())
    for k in ("wall_s", "speedup", "files"):  # the clock and the output directory
        d.pop(k)
    return d


def _live(capture: Path) -> tuple[dict[str, bytes], list[tuple[NavEstimate, int | None]]]:
    """The live path over the capture's records in their order: ``DecoderBank.feed`` per
    record (as ``FeedNavService.chunk``), the samples through a ``FusionTask``; the rows
    replay would write of its estimates, and the estimates with their publication seq."""
    reader = CaptureReader.open(capture)
    cfg = validate_config(reader.config, "test")
    bank = DecoderBank(cfg)
    got: list[tuple[NavEstimate, int | None]] = []
    task = FusionTask(
        Pipeline.from_config(cfg),
        PoseDecimator(cfg.output.pose_rate_hz),
        sink=lambda e, seq: got.append((e, seq)),
        queue_size=1 << 30,
    )

    def samples() -> Iterator[Any]:
        for r in reader.records():
            yield from bank.feed(r.stream, r.dir, r.data, r.t)

    async def run() -> None:
        runner = asyncio.ensure_future(task.run())
        for i, s in enumerate(samples()):
            task.submit("test", s)
            if i % 1000 == 999:  # the task takes them in steps, as it does live
                await asyncio.sleep(0)
        while task.queued:
            await asyncio.sleep(0)
        task.stop()
        await runner

    asyncio.run(run())
    rows: dict[str, io.StringIO] = {}
    writers: dict[str, Any] = {}
    for body in ("cabin", "stewart"):
        rows[body] = io.StringIO(newline="")
        writers[body] = csv.writer(rows[body])
        writers[body].writerow(replay.CSV_HEADER)
    for e, _ in got:
        writers[e.body].writerow(replay.csv_row(e))
    files = {f"est_{b}.csv": rows[b].getvalue().encode() for b in rows}
    files["published.jsonl"] = b"".join(
        pose_bytes(e, seq) + b"\n" for e, seq in got if seq is not None
    )
    return files, got


def test_replay_is_live_for_every_block_size(
    capture: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = StatusCalls(monkeypatch)
    live, got = _live(capture)
    live_calls = calls.take()
    assert sum(1 for _, seq in got if seq is not None) > 500
    assert {e.body for e, _ in got} == {"cabin", "stewart"}
    assert len(live_calls) > 20
    first: dict[str, bytes] | None = None
    first_json: dict[str, Any] | None = None
    for block in BLOCKS:
        monkeypatch.setattr(replay, "DECODE_RECORDS", block)
        out = tmp_path / f"b{block}"
        replay.replay_capture(capture, out)
        # during the capture, status() only where live asked for it; once more at its end
        replay_calls = calls.take()
        n_navs = 2
        assert replay_calls[:-n_navs] == live_calls, block
        data = {f: (out / f).read_bytes() for f in OUTPUTS}
        js = _replay_json(out / "replay.json")
        if first is None:
            first, first_json = data, js
            for f in OUTPUTS:
                assert data[f] == live[f], f
        else:
            for f in OUTPUTS:
                assert data[f] == first[f], (block, f)
            assert js == first_json, block


def test_csv_line_is_what_csv_writer_writes() -> None:
    import math
    import random

    import numpy as np

    from fusion.types import Mode

    rng = random.Random(1)
    odd = [0.0, -0.0, math.inf, -math.inf, math.nan, 1e-300, 5e-324, 1e22, 0.1 + 0.2]
    buf = io.StringIO(newline="")
    w = csv.writer(buf)

    def v() -> float:
        x = rng.choice(odd) if rng.random() < 0.2 else rng.uniform(-500.0, 500.0)
        return np.float64(x) if rng.random() < 0.5 else x

    for _ in range(300):
        mode: Any = rng.choice([*Mode, "a,b", 'say "x"', "cr\r", ""])
        e = NavEstimate(
            t=1.58e9 + v(),
            body="cabin",
            pos_F=(v(), v(), v()),
            vel_F=(0.0, 0.0, 0.0),
            quat_FB=(1.0, 0.0, 0.0, 0.0),
            ypr_deg=(v(), v(), v()),
            sigma_pos_m=(v(), v(), v()),
            sigma_att_deg=(v(), v(), v()),
            mode=mode,
        )
        buf.seek(0)
        buf.truncate()
        w.writerow(replay.csv_row(e))
        assert replay.csv_line(e) == buf.getvalue(), e
