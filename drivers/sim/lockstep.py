"""Lock-step ("as fast as possible") simulated time: an asyncio event loop whose clock is virtual.

Why a loop and not just a clock: lock-step means simulated time advances only when every task is
waiting for time to pass, so nobody falls behind however fast the simulation runs. The one place that
knows "every task is waiting" is the event loop, at the moment it would block in ``select`` with a
timeout. :class:`VirtualTimeLoop` does not block there: it jumps its ``time()`` forward to the next timer
and runs it. So ``asyncio.sleep``, ``asyncio.timeout``, ``wait_for`` and :class:`LockstepClock` all see
the same virtual seconds; the simulator (``sim://WORLD?speed=max``) steps its firmware on that time
with exactly the code it uses at a real-time factor; the host driver's 10 Hz resend and watchdogs run
in virtual time too.

Rules that keep it honest:

* Real I/O still works: the loop polls every registered file descriptor (``select(0)``) before each
  jump, so a ZeroMQ socket or a pipe is served promptly; only waiting *time* is skipped.
* While a job submitted with ``loop.run_in_executor`` is pending, the loop does not jump: it waits in
  real time (up to the timer's delay, then advances virtual time by the wall time actually waited). So
  numba work in an executor costs simulated time in proportion to wall time instead of being skipped,
  and a thread that never finishes cannot deadlock the loop.
* With no timers and nothing ready the loop blocks for real I/O, like any loop.

Use::

    from drivers.sim import lockstep
    clock = lockstep.LockstepClock()
    lockstep.run(main(clock))          # instead of asyncio.run(main(clock))

The clock's ``speed`` is ``math.inf`` ("as fast as possible") and ``to_wall_s`` returns 0 (never block an
OS call on simulated time).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import math
import selectors
import time
from collections.abc import Callable, Coroutine
from typing import Any, TypeVar

from drivers.errors import ConfigError

T = TypeVar("T")


class _JumpingSelector(selectors.DefaultSelector):  # type: ignore[misc, valid-type]
    """The loop's selector: polls real I/O, and turns a timed wait into a jump of virtual time."""

    def __init__(self) -> None:
        super().__init__()
        self.loop: VirtualTimeLoop | None = None

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        loop = self.loop
        if loop is None or timeout is None or timeout <= 0:
            return super().select(timeout)  # type: ignore[no-any-return]
        if loop.pending_executor_jobs:
            t0 = time.monotonic()
            ready = super().select(timeout)
            loop.advance(min(timeout, time.monotonic() - t0) if ready else timeout)
            return ready  # type: ignore[no-any-return]
        ready = super().select(0)
        if ready:
            return ready  # type: ignore[no-any-return]
        loop.advance(timeout)
        return []


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """An event loop whose ``time()`` is virtual seconds starting at 0 (see the module docstring)."""

    def __init__(self) -> None:
        self._virtual_now_s = 0.0
        self.pending_executor_jobs = 0
        selector = _JumpingSelector()
        super().__init__(selector)
        selector.loop = self

    def time(self) -> float:
        return self._virtual_now_s

    def advance(self, duration_s: float) -> None:
        """Move virtual time forward (the selector calls this when every task is waiting)."""
        if duration_s > 0:
            self._virtual_now_s += duration_s

    def run_in_executor(  # type: ignore[override]
        self, executor: concurrent.futures.Executor | None, func: Callable[..., T], *args: Any
    ) -> asyncio.Future[T]:
        fut = super().run_in_executor(executor, func, *args)
        self.pending_executor_jobs += 1
        fut.add_done_callback(self._job_done)
        return fut

    def _job_done(self, _fut: asyncio.Future[Any]) -> None:
        self.pending_executor_jobs -= 1


def run(main: Coroutine[Any, Any, T], *, debug: bool | None = None) -> T:
    """Run ``main`` to completion on a fresh :class:`VirtualTimeLoop` (the lock-step ``asyncio.run``)."""
    with asyncio.Runner(debug=debug, loop_factory=VirtualTimeLoop) as runner:
        return runner.run(main)


class LockstepClock:
    """The :class:`drivers.clock.Clock` of lock-step simulation: the running :class:`VirtualTimeLoop`'s time.

    Outside a running loop ``now_s`` returns the last time it saw (0 before the first use). Inside a loop
    that is not a :class:`VirtualTimeLoop` it raises :class:`ConfigError` (lock-step needs :func:`run`).
    """

    def __init__(self) -> None:
        self._last_s = 0.0

    @property
    def speed(self) -> float:
        return math.inf

    def _loop(self) -> VirtualTimeLoop | None:
        try:
            loop = asyncio.get_running_loop()
        except RuntimeError:
            return None
        if not isinstance(loop, VirtualTimeLoop):
            raise ConfigError(
                "LockstepClock (speed=max) needs the virtual-time event loop: start with drivers.sim.lockstep.run()"
            )
        return loop

    def now_s(self) -> float:
        loop = self._loop()
        if loop is not None:
            self._last_s = loop.time()
        return self._last_s

    async def sleep(self, duration_s: float) -> None:
        self._loop()
        await asyncio.sleep(max(0.0, duration_s))

    async def sleep_until(self, deadline_s: float) -> None:
        await self.sleep(deadline_s - self.now_s())

    def to_wall_s(self, duration_s: float) -> float:
        return 0.0
