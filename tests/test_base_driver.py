"""BaseDriver against a scripted fake base (bytes made with our own encoder) and against the simulator."""

from __future__ import annotations

import asyncio
import contextlib
import importlib.util
import itertools
import math
from collections.abc import Awaitable, Callable
from typing import TypeVar

import pytest

from drivers.base import BaseConfig, BaseDriver
from drivers.base.protocol import BatteryReading
from drivers.clock import Clock, ScaledClock
from drivers.errors import HardwareError, LinkLostError, PortOpenError, TransportError
from drivers.rflex import messages as m
from drivers.rflex.codec import FrameDecoder, encode_frame
from drivers.rflex.model import B14R
from drivers.transport import open_transport
from drivers.types import Odometry

T = TypeVar("T")
SPEED = 20.0  # clock seconds per wall second: a 1 s watchdog takes 50 ms


class FakeBase:
    """A tiny scripted rFLEX base: records what the driver writes, streams motor reports after
    SYSTEM_REPORT_REQ (integrating the commanded velocities on counters that start near the wrap),
    answers SYS_STATUS, and can lose the link or refuse to open on request."""

    def __init__(self, clock: Clock, *, reports: bool = True) -> None:
        self.url = "fake://base"
        self.clock = clock
        self.reports = reports
        self.written: list[tuple[float, m.Message]] = []
        self.opens = 0
        self.open_error: TransportError | None = None
        self.lost = False
        self.writes_after_loss = 0
        self.v_counts = [0, 0]
        self.pos = [2**31 - 5000, -(2**31) + 5000]
        self._decoder = FrameDecoder()
        self._rx: asyncio.Queue[bytes | Exception] = asyncio.Queue()
        self._period_s = 0.0
        self._ticker: asyncio.Task[None] | None = None

    async def open(self) -> None:
        if self.open_error is not None:
            raise self.open_error
        self.opens += 1
        self.lost = False
        self._rx = asyncio.Queue()
        self._ticker = asyncio.create_task(self._tick())

    async def read(self) -> bytes:
        item = await self._rx.get()
        if isinstance(item, Exception):
            raise item
        return item

    async def write(self, data: bytes) -> None:
        if self.lost:
            self.writes_after_loss += 1
            raise LinkLostError("fake: peer gone")
        for frame in self._decoder.feed(data):
            msg = m.decode_message(frame)
            self.written.append((self.clock.now_s(), msg))
            if isinstance(msg, m.SystemReportRequest):
                self._period_s = msg.period_us / 1e6
            elif isinstance(msg, m.AxisSetDir):
                self.v_counts[msg.axis] = msg.signed_velocity
            elif isinstance(msg, m.SysStatusRequest):
                self.push(m.SysStatus(0, 1150, 0))

    async def aclose(self) -> None:
        if self._ticker is not None:
            self._ticker.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._ticker
            self._ticker = None

    def push(self, msg: m.Message) -> None:
        self._rx.put_nowait(encode_frame(msg.to_frame()))

    def drop_link(self) -> None:
        self.lost = True
        self._rx.put_nowait(LinkLostError("fake: peer gone"))

    async def _tick(self) -> None:
        while True:
            await self.clock.sleep(0.1)
            if self.reports and self._period_s > 0 and not self.lost:
                for axis in (0, 1):
                    self.pos[axis] = (self.pos[axis] + round(self.v_counts[axis] * 0.1) + 2**31) % 2**32 - 2**31
                    self.push(m.SystemReport(0, 0, axis, self.pos[axis], self.v_counts[axis], 0, 0))

    def sent(self, kind: type[T], since_s: float = -math.inf) -> list[T]:
        return [msg for t, msg in self.written if isinstance(msg, kind) and t >= since_s]


async def until(pred: Callable[[], bool], clock: Clock, timeout_s: float = 20.0) -> None:
    """Wait (clock seconds) until ``pred()`` holds; fail the test if it does not."""
    deadline = clock.now_s() + timeout_s
    while not pred():
        assert clock.now_s() < deadline, "condition not reached in time"
        await clock.sleep(0.02)


def drive(body: Callable[[BaseDriver, FakeBase, ScaledClock], Awaitable[None]], **config: object) -> FakeBase:
    """Run ``body`` with a started driver on a fake base; cancel the driver afterwards."""
    clock = ScaledClock(SPEED)

    async def main() -> FakeBase:
        fake = FakeBase(clock)
        driver = BaseDriver(fake, clock, BaseConfig(**config))  # type: ignore[arg-type]
        ready = asyncio.Event()
        task = asyncio.create_task(driver.run(ready), name="base")
        try:
            async with asyncio.timeout(10):
                await ready.wait()
                assert driver.state == "running"
                await body(driver, fake, clock)
        finally:
            task.cancel()
            with pytest.raises(asyncio.CancelledError):
                await task
        return fake

    return asyncio.run(main())


def test_startup_then_both_axes_resent_at_10hz_with_zeros() -> None:
    async def body(driver: BaseDriver, fake: FakeBase, clock: ScaledClock) -> None:
        t0 = clock.now_s()
        await clock.sleep(1.0)
        dirs = fake.sent(m.AxisSetDir, since_s=t0)
        per_axis = [[d for d in dirs if d.axis == a] for a in (0, 1)]
        # 10 Hz: consecutive sends are at least a period apart, so at most 11 in 1 s; a loaded machine may
        # delay the loop (fewer sends), hence the loose lower bound.
        assert all(5 <= len(p) <= 12 for p in per_axis), [len(p) for p in per_axis]
        assert all(d.velocity == 0 and d.torque in (30000, 35000) for d in dirs)
        assert fake.sent(m.SysStatusRequest)

    fake = drive(body)
    kinds = [type(msg) for _, msg in fake.written]
    assert kinds[:9] == [
        m.SetDefaults,
        m.AxisSetDir,
        m.AxisSetDir,
        m.SystemReportRequest,
        m.DioReportsRequest,
        m.BrakeRelease,
        m.SonarRun,
        m.IrRun,
        m.SysStatusRequest,
    ]


def test_write_pacing() -> None:
    async def body(driver: BaseDriver, fake: FakeBase, clock: ScaledClock) -> None:
        driver.set_velocity(0.1, 0.1)
        await clock.sleep(0.5)

    fake = drive(body, write_gap_s=0.02)
    stamps = [t for t, _ in fake.written]
    gaps = [b - a for a, b in itertools.pairwise(stamps)]
    assert len(gaps) > 10 and min(gaps) >= 0.02 - 1e-6


def test_velocity_is_clamped_and_sent() -> None:
    async def body(driver: BaseDriver, fake: FakeBase, clock: ScaledClock) -> None:
        accepted = driver.set_velocity(2.0, -5.0)
        assert (accepted.v_mps, accepted.w_radps) == (0.5, -1.0)
        t0 = clock.now_s()
        await until(lambda: len(fake.sent(m.AxisSetDir, since_s=t0)) >= 2, clock)
        last = {d.axis: d for d in fake.sent(m.AxisSetDir, since_s=t0)}
        assert last[0].velocity == round(0.5 * B14R.trans_counts_per_m) and last[0].direction == 1
        assert last[1].velocity == round(1.0 * B14R.rot_counts_per_rad) and last[1].direction == 0
        with pytest.raises(ValueError, match="finite"):
            driver.set_velocity(math.nan, 0.0)
        # The fake integrates the command: odometry moves forward and turns clockwise.
        await clock.sleep(1.0)
        odom = driver.latest().odom
        assert odom.v_mps == pytest.approx(0.5, rel=1e-3) and odom.w_radps == pytest.approx(-1.0, rel=1e-3)
        assert driver.stats["odom_glitches"] == 0

    drive(body, command_timeout_s=5.0)


def test_watchdog_zeroes_a_silent_command() -> None:
    async def body(driver: BaseDriver, fake: FakeBase, clock: ScaledClock) -> None:
        t_set = clock.now_s()
        driver.set_velocity(0.3, 0.0, ttl_s=0.6)
        await until(lambda: driver.command.v_mps == 0.3, clock)
        await until(lambda: driver.command.v_mps == 0.0, clock)
        assert clock.now_s() - t_set >= 0.6  # not before the ttl
        t1 = clock.now_s()
        await clock.sleep(0.3)
        assert all(d.velocity == 0 for d in fake.sent(m.AxisSetDir, since_s=t1))
        assert driver.stats["watchdog_stops"] == 1
        # Without ttl the default command_timeout_s applies.
        t_set = clock.now_s()
        driver.set_velocity(0.2, 0.0)
        await until(lambda: driver.command.v_mps == 0.2, clock)
        await until(lambda: driver.command.v_mps == 0.0, clock)
        assert clock.now_s() - t_set >= 1.0
        assert driver.stats["watchdog_stops"] == 2

    drive(body, command_timeout_s=1.0)


def test_front_bumper_stops_forward_motion_only() -> None:
    async def body(driver: BaseDriver, fake: FakeBase, clock: ScaledClock) -> None:
        driver.set_velocity(0.3, 0.2)
        await until(lambda: driver.command.v_mps == 0.3, clock)
        fake.push(m.DioReport(0, 0x40, 0x0002))
        await until(lambda: driver.command.v_mps == 0.0, clock)
        assert driver.command.w_radps == 0.2
        t0 = clock.now_s()
        await clock.sleep(0.25)
        assert all(d.velocity == 0 for d in fake.sent(m.AxisSetDir, since_s=t0) if d.axis == 0)
        driver.set_velocity(-0.1, 0.0)  # backing away is allowed
        await until(lambda: driver.command.v_mps == -0.1, clock)
        fake.push(m.DioReport(0, 0x40, 0x0000))
        await until(lambda: not driver.protocol.front_contact, clock)
        driver.set_velocity(0.3, 0.0)
        await until(lambda: driver.command.v_mps == 0.3, clock)
        assert driver.stats["bump_stops"] == 1

    drive(body, command_timeout_s=5.0)


def test_events_and_latest() -> None:
    async def body(driver: BaseDriver, fake: FakeBase, clock: ScaledClock) -> None:
        seen: list[object] = []

        async def consume() -> None:
            async for event in driver.events():
                seen.append(event)

        consumer = asyncio.create_task(consume())
        await clock.sleep(0.05)
        fake.push(m.SonarReport(0, 0, ((2, 1476),)))
        fake.push(m.IrReport((bytes(range(13)), bytes(13))))
        await clock.sleep(1.2)
        consumer.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await consumer
        kinds = {type(e).__name__ for e in seen}
        assert {"Odometry", "SonarScan", "IrScan", "BatteryReading"} <= kinds
        obs = driver.latest()
        assert obs.sonar is not None and obs.sonar.ranges_m[2] == pytest.approx(1.0)
        assert obs.ir is not None and obs.ir.values[5] == 5
        assert obs.battery_v == pytest.approx(12.7)
        assert any(isinstance(e, BatteryReading) for e in seen)

    drive(body)


def test_slow_consumer_loses_oldest_events_only() -> None:
    async def body(driver: BaseDriver, fake: FakeBase, clock: ScaledClock) -> None:
        events = driver.events()
        async def first_event() -> object:
            return await anext(events)

        first = asyncio.create_task(first_event())  # subscribes
        await clock.sleep(0.3)
        await first
        for k in range(20):
            fake.push(m.SonarReport(0, k, ((0, 100 + k),)))
        await clock.sleep(0.3)
        assert driver.stats["dropped_events"] > 0
        await events.aclose()

    drive(body, event_queue_size=4)


def test_link_loss_zero_attempted_disconnected_then_reconnect() -> None:
    async def body(driver: BaseDriver, fake: FakeBase, clock: ScaledClock) -> None:
        driver.set_velocity(0.2, 0.0, ttl_s=30.0)
        await clock.sleep(0.3)
        fake.open_error = PortOpenError("fake: not there yet")
        fake.drop_link()
        await until(lambda: driver.state == "disconnected", clock)
        assert fake.writes_after_loss >= 1  # zero velocity was attempted on the dead link
        await clock.sleep(1.0)
        assert driver.state == "disconnected"  # reopen fails: still backing off
        fake.open_error = None
        await until(lambda: driver.state == "running", clock)
        assert fake.opens == 2
        stats = driver.stats
        assert stats["link_losses"] == 1 and stats["connects"] == 2
        # After reconnecting, the start-up sequence runs again and the command still holds.
        await clock.sleep(0.3)
        assert len(fake.sent(m.SetDefaults)) == 2
        assert driver.command.v_mps == 0.2

    drive(body, reconnect_backoff_s=(0.2, 0.4))


def test_silent_link_counts_as_lost() -> None:
    async def body(driver: BaseDriver, fake: FakeBase, clock: ScaledClock) -> None:
        fake.reports = False  # the base stops talking; the port stays open
        await until(lambda: driver.state == "disconnected", clock)
        fake.reports = True
        await until(lambda: driver.state == "running", clock)
        assert driver.stats["link_losses"] == 1

    drive(body, link_silence_s=0.5, reconnect_backoff_s=(0.1, 0.1))


def test_cancellation_sends_zero_and_shutdown_sequence() -> None:
    async def body(driver: BaseDriver, fake: FakeBase, clock: ScaledClock) -> None:
        driver.set_velocity(0.3, 0.3)
        await clock.sleep(0.3)

    fake = drive(body)
    tail = [msg for _, msg in fake.written][-7:]
    assert [type(x) for x in tail] == [
        m.AxisSetDir,
        m.AxisSetDir,
        m.IrRun,
        m.SonarRun,
        m.BrakeSet,
        m.DioReportsRequest,
        m.SystemReportRequest,
    ]
    assert all(isinstance(x, m.AxisSetDir) and x.velocity == 0 for x in tail[:2])
    assert tail[-1] == m.SystemReportRequest(0, 0)


def test_port_that_does_not_open_is_fatal_at_start() -> None:
    clock = ScaledClock(SPEED)

    async def main() -> None:
        fake = FakeBase(clock)
        fake.open_error = PortOpenError("fake: /dev/ttyNOPE does not open")
        with pytest.raises(PortOpenError, match="ttyNOPE"):
            await BaseDriver(fake, clock).run()

    asyncio.run(main())


def test_silent_base_is_fatal_at_start() -> None:
    clock = ScaledClock(SPEED)

    async def main() -> None:
        fake = FakeBase(clock, reports=False)
        driver = BaseDriver(fake, clock, BaseConfig(handshake_timeout_s=0.6))
        with pytest.raises(HardwareError, match="no motor reports"):
            await driver.run()
        assert driver.state == "disconnected"
        assert len(fake.sent(m.SystemReportRequest)) == 3  # the start-up sequence was tried three times

    asyncio.run(main())


def test_unknown_scheme_fails_at_construction() -> None:
    from drivers.errors import UnknownSchemeError

    with pytest.raises(UnknownSchemeError, match="known schemes"):
        BaseDriver("tcp://robot:1", ScaledClock(1.0))


@pytest.mark.skipif(importlib.util.find_spec("drivers.sim.inprocess") is None, reason="simulator not built yet")
def test_against_the_in_process_simulator() -> None:
    from drivers.transport import clock_for_url

    url = "sim://bu-lab?speed=20"
    clock = clock_for_url(url)

    async def main() -> None:
        # A long handshake allowance: the simulator's first steps may compile numba kernels (cache miss).
        transport = open_transport(url, clock=clock)  # built here, as the runtime does, for its ground truth
        driver = BaseDriver(transport, clock, BaseConfig(handshake_timeout_s=200.0))
        ready = asyncio.Event()
        task = asyncio.create_task(driver.run(ready))
        try:
            async with asyncio.timeout(20):
                await ready.wait()
                robot = transport.robot  # type: ignore[attr-defined]
                x0, y0, _ = robot.true_pose()
                odom0 = driver.latest().odom
                t0 = clock.now_s()
                while clock.now_s() - t0 < 1.5:  # renew the command like a client would
                    driver.set_velocity(0.2, 0.0)
                    await clock.sleep(0.1)
                commanded_s = clock.now_s() - t0
                driver.stop()
                await clock.sleep(1.0)
                x1, y1, _ = robot.true_pose()
                moved = math.hypot(x1 - x0, y1 - y0)
                # 0.2 m/s for commanded_s, give or take the acceleration ramps (0.5 m/s^2) and latency.
                assert 0.2 * commanded_s - 0.12 < moved < 0.2 * commanded_s + 0.08, (moved, commanded_s)
                await clock.sleep(0.5)
                assert robot.true_pose()[:2] == pytest.approx((x1, y1), abs=1e-3)  # stopped stays stopped
                odom = driver.latest().odom
                odom_moved = math.hypot(odom.x_m - odom0.x_m, odom.y_m - odom0.y_m)
                assert odom_moved == pytest.approx(moved, rel=0.1)
                obs = driver.latest()
                assert obs.sonar is not None and obs.battery_v is not None
                assert isinstance(odom, Odometry)
                assert driver.stats["bad_frames"] == 0
        finally:
            task.cancel()
            with pytest.raises(asyncio.CancelledError):
                await task

    asyncio.run(main())


def test_over_a_real_pty_with_corrupted_bytes_and_glitches() -> None:
    """Hardware-in-the-loop: ``b14d sim --pty`` in a subprocess, 1% of output bytes corrupted, odometry
    glitches injected; the driver keeps running, counts the damage and its odometry follows the robot."""
    from hil import sim_pty

    speed = 10.0
    with sim_pty("--corrupt", "0.01", "--glitch", "0.2", speed=speed, seed=3) as sim:
        clock = ScaledClock(speed)

        async def main() -> None:
            # The simulator subprocess may still be compiling its numba kernels on a loaded machine (a cache
            # invalidated by an edit): allow a long handshake (300 simulated s = 30 wall s at speed 10).
            driver = BaseDriver(sim.url, clock, BaseConfig(handshake_timeout_s=300.0))
            ready = asyncio.Event()
            task = asyncio.create_task(driver.run(ready))
            try:
                async with asyncio.timeout(60):
                    await ready.wait()
                    x0 = driver.latest().odom.x_m
                    t0 = clock.now_s()
                    while clock.now_s() - t0 < 2.0:
                        driver.set_velocity(0.2, 0.0)
                        await clock.sleep(0.1)
                    driver.stop()
                    await clock.sleep(0.5)
                    moved = driver.latest().odom.x_m - x0
                    assert 0.2 < moved < 0.6, moved
                    stats = driver.stats
                    assert stats["frames_ok"] > 100
                    assert stats["bad_frames"] > 0
                    assert stats["odom_glitches"] > 0
                    assert driver.state == "running"
                    obs = driver.latest()
                    assert obs.sonar is not None and obs.battery_v is not None
            finally:
                task.cancel()
                with pytest.raises(asyncio.CancelledError):
                    await task

        asyncio.run(main())


@pytest.mark.skipif(importlib.util.find_spec("drivers.sim.inprocess") is None, reason="simulator not built yet")
def test_simulated_link_drop_and_return() -> None:
    """The simulator's link fault (unplugged adapter from t=2 s to t=3 s): the driver reports
    disconnected, backs off, reconnects on the same transport and runs again; the robot is left stopped."""
    from drivers.transport import clock_for_url

    url = "sim://bu-lab?speed=20&faults=link:2-3"
    clock = clock_for_url(url)

    async def main() -> None:
        transport = open_transport(url, clock=clock)
        driver = BaseDriver(transport, clock, BaseConfig(reconnect_backoff_s=(0.2, 0.5), handshake_timeout_s=200.0))
        task = asyncio.create_task(driver.run())
        try:
            async with asyncio.timeout(20):
                await until(lambda: driver.state == "running", clock)
                await until(lambda: driver.state == "disconnected", clock)
                await until(lambda: driver.state == "running", clock)
                stats = driver.stats
                assert stats["link_losses"] == 1 and stats["connects"] == 2
                assert transport.robot.measured_velocity == (0.0, 0.0)  # type: ignore[attr-defined]
        finally:
            task.cancel()
            with pytest.raises(asyncio.CancelledError):
                await task

    asyncio.run(main())
