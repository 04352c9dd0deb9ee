"""The lock-step clock: virtual time that jumps only when every task waits."""

from __future__ import annotations

import asyncio
import time

import pytest

from drivers.errors import ConfigError
from drivers.sim import lockstep


def test_virtual_time_jumps_and_orders_timers() -> None:
    clock = lockstep.LockstepClock()
    order: list[tuple[str, float]] = []

    async def sleeper(name: str, d: float) -> None:
        await clock.sleep(d)
        order.append((name, clock.now_s()))

    async def main() -> float:
        t0 = time.monotonic()
        async with asyncio.TaskGroup() as tg:
            tg.create_task(sleeper("long", 3600.0))
            tg.create_task(sleeper("short", 0.25))
        with pytest.raises(TimeoutError):
            async with asyncio.timeout(5.0):  # asyncio's own timeouts run on the same virtual time
                await asyncio.sleep(10.0)
        assert clock.now_s() == pytest.approx(3605.0)
        return time.monotonic() - t0

    wall_s = lockstep.run(main())
    assert order == [("short", 0.25), ("long", 3600.0)]
    assert wall_s < 5.0, "an hour of virtual sleeping takes no wall time"
    assert clock.now_s() == pytest.approx(3605.0), "the clock remembers the last time outside the loop"


def test_executor_work_is_not_skipped() -> None:
    clock = lockstep.LockstepClock()

    async def main() -> tuple[float, float]:
        loop = asyncio.get_running_loop()
        job = loop.run_in_executor(None, time.sleep, 0.05)
        sleep = asyncio.ensure_future(clock.sleep(100.0))
        await job
        t_job = clock.now_s()
        await sleep
        return t_job, clock.now_s()

    t_job, t_sleep = lockstep.run(main())
    # while the job ran, virtual time followed the wall clock instead of jumping to the 100 s timer
    assert 0.04 <= t_job < 50.0
    assert t_sleep == pytest.approx(100.0)


def test_lockstep_clock_needs_the_virtual_loop() -> None:
    clock = lockstep.LockstepClock()
    assert clock.speed == float("inf") and clock.to_wall_s(1.0) == 0.0

    async def main() -> None:
        clock.now_s()

    with pytest.raises(ConfigError, match=r"lockstep\.run"):
        asyncio.run(main())
