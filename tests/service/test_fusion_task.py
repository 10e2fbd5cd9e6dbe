"""The fusion task: bounded drop-oldest queue, counted; small steps that yield to the loop."""

from __future__ import annotations

import asyncio
import time

from api_schema.defaults import default_config
from fusion.types import GnssFix, ImuSample, Mode, NavStatus
from service.fusion_task import FusionTask
from service.pipeline import Pipeline, PoseDecimator


def imu(i: int, sensor: str = "imu_cabin") -> ImuSample:
    return ImuSample(
        t=i * 0.005,
        dt=0.005,
        dtheta=(0.0, 0.0, 0.0),
        dvel=(0.0, 0.0, 0.049),
        seq=i % 128,
        sensor=sensor,
    )


def task(queue_size: int = 100, budget_s: float = 0.0005) -> FusionTask:
    pipe = Pipeline(default_config(), None, None)
    return FusionTask(pipe, PoseDecimator(50.0), queue_size=queue_size, budget_s=budget_s)


async def test_full_queue_drops_oldest_and_counts_by_source() -> None:
    ft = task(queue_size=100)
    for i in range(150):
        ft.submit("a" if i < 30 else "b", imu(i))
    assert ft.queued == 100
    assert ft.stats.dropped == {"a": 30, "b": 20}
    assert ft.stats.queue_high_water == 100
    run = asyncio.create_task(ft.run())
    while ft.queued:
        await asyncio.sleep(0.001)
    ft.stop()
    await asyncio.wait_for(run, 2.0)
    assert ft.stats.processed == 100 and ft.pipeline.stats.samples == {"imu": 100}


async def test_a_big_backlog_is_processed_in_many_steps() -> None:
    ft = task(queue_size=50000, budget_s=0.0002)
    ticks = 0

    async def ticker() -> None:
        nonlocal ticks
        while True:
            ticks += 1
            await asyncio.sleep(0)

    for i in range(30000):
        ft.submit("imu_cabin", imu(i))
    t = asyncio.create_task(ticker())
    run = asyncio.create_task(ft.run())
    while ft.queued:
        await asyncio.sleep(0)
    ft.stop()
    await asyncio.wait_for(run, 5.0)
    t.cancel()
    assert ft.stats.processed == 30000
    assert ft.stats.steps > 1 and ticks >= ft.stats.steps - 1
    assert sum(ft.stats.step_hist) == ft.stats.steps
    assert ft.stats.longest_step_s > 0
    # unrouted: the configuration has IMUs but this pipeline was given no navigators
    assert ft.pipeline.stats.unrouted == 30000


async def test_submit_after_stop_is_ignored() -> None:
    ft = task()
    ft.stop()
    ft.submit("x", imu(0))
    assert ft.queued == 0 and ft.stats.submitted == 0


class _SlowCabin:
    """A cabin navigator whose GNSS update burns CPU: the task must name it."""

    def feed_imu(self, s: ImuSample) -> None:
        return None

    def feed_gnss(self, f: object) -> None:
        t_end = time.thread_time() + 0.003
        while time.thread_time() < t_end:
            pass

    def estimate(self) -> None:
        return None

    def status(self) -> NavStatus:
        return NavStatus(body="cabin", mode=Mode.ALIGNING, mode_since=0.0)


async def test_the_slowest_sample_is_named_with_its_cpu_time() -> None:
    pipe = Pipeline(default_config(), _SlowCabin(), None)  # type: ignore[arg-type]
    ft = FusionTask(pipe, PoseDecimator(50.0))
    for i in range(20):
        ft.submit("imu_cabin", imu(i))
    fix = GnssFix(t=0.1, antenna="gnss1", lat_deg=25.6, lon_deg=106.8, h_m=1000.0, quality=4)
    ft.submit("gnss1", fix)
    run = asyncio.create_task(ft.run())
    while ft.queued:
        await asyncio.sleep(0.001)
    ft.stop()
    await asyncio.wait_for(run, 2.0)
    s = ft.stats
    assert s.slowest_sample_kind == "GnssFix"
    assert 0.003 <= s.slowest_sample_s < 0.5
    assert s.longest_step_cpu_s >= 0.003 and s.longest_step_s >= s.longest_step_cpu_s * 0.9
    assert s.steps_over_2ms >= 1
