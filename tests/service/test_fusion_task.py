"""The fusion task: bounded drop-oldest queue, counted; small steps that yield to the loop."""

from __future__ import annotations

import asyncio

from api_schema.defaults import default_config
from fusion.types import ImuSample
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
