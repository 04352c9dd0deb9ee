"""One clock for every wait and every timestamp (``../shared/DESIGN.md``, "One clock").

The runtime creates one clock and hands it down. On the robot it is :class:`RealClock`
(``time.monotonic``); with the simulator it is :class:`ScaledClock`, whose simulated seconds run
``speed`` times faster than wall seconds, so the same code that drives the robot at speed 1 collects
data 100x faster in simulation. All times are seconds (``*_s``) on the clock's own monotonic scale.
"""

from __future__ import annotations

import asyncio
import time
from typing import Protocol, runtime_checkable


@runtime_checkable
class Clock(Protocol):
    """What every waiting or time-stamping component needs."""

    @property
    def speed(self) -> float:
        """Clock seconds per wall second (1 on real hardware)."""
        ...

    def now_s(self) -> float:
        """Monotonic time in clock seconds."""
        ...

    async def sleep(self, duration_s: float) -> None:
        """Wait ``duration_s`` clock seconds (cancellable)."""
        ...

    async def sleep_until(self, deadline_s: float) -> None:
        """Wait until :meth:`now_s` reaches ``deadline_s`` (returns at once if it has)."""
        ...

    def to_wall_s(self, duration_s: float) -> float:
        """Convert a clock duration to wall seconds (for OS timeouts such as socket polls)."""
        ...


class ScaledClock:
    """Monotonic clock running ``speed`` times faster than the wall clock.

    ``speed`` = 1 is real time. Time starts at 0 when the clock is created, so simulated stamps are
    small, readable numbers.
    """

    def __init__(self, speed: float = 1.0) -> None:
        if not speed > 0:
            raise ValueError(f"clock speed must be > 0, got {speed!r}")
        self._speed = float(speed)
        self._wall0 = time.monotonic()

    @property
    def speed(self) -> float:
        return self._speed

    def now_s(self) -> float:
        return (time.monotonic() - self._wall0) * self._speed

    async def sleep(self, duration_s: float) -> None:
        await asyncio.sleep(max(0.0, duration_s) / self._speed)

    async def sleep_until(self, deadline_s: float) -> None:
        await self.sleep(deadline_s - self.now_s())

    def to_wall_s(self, duration_s: float) -> float:
        return duration_s / self._speed


class RealClock(ScaledClock):
    """The robot's clock: wall time, speed 1."""

    def __init__(self) -> None:
        super().__init__(1.0)
