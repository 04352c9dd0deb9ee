"""The in-process simulator transport (sim://) at a real-time factor and in lock-step."""

from __future__ import annotations

import asyncio

import pytest

from drivers.clock import Clock, ScaledClock
from drivers.errors import ConfigError, LinkLostError, PortOpenError
from drivers.rflex import messages as m
from drivers.rflex.codec import FrameDecoder, encode_frame
from drivers.rflex.model import B14R, IR_ON_PARAMS
from drivers.sim import lockstep
from drivers.sim.inprocess import SimTransport, parse_sim_url

CPM = B14R.trans_counts_per_m

STARTUP = (
    m.SysStatusRequest(),
    m.SystemReportRequest(100_000, 3),
    m.SonarRun(30_000, 0, 0, 2),
    m.DioReportsRequest(100_000),
    m.IrRun(IR_ON_PARAMS, 2),
    m.BrakeRelease(),
)


class Collector:
    """Reads a transport in the background and decodes everything."""

    def __init__(self, transport: SimTransport) -> None:
        self.transport = transport
        self.decoder = FrameDecoder()
        self.msgs: list[m.Message] = []
        self.error: BaseException | None = None

    async def run(self) -> None:
        try:
            while True:
                data = await self.transport.read()
                self.msgs += [m.decode_message(f) for f in self.decoder.feed(data)]
        except LinkLostError as exc:
            self.error = exc

    def of(self, cls: type) -> list:
        return [x for x in self.msgs if isinstance(x, cls)]


async def drive(clock: Clock, transport: SimTransport, duration_s: float, v_mps: float) -> Collector:
    """Start-up frames paced 10 ms apart, then both axes resent at 10 Hz for ``duration_s``."""
    await transport.open()
    col = Collector(transport)
    async with asyncio.TaskGroup() as tg:
        reader = tg.create_task(col.run())
        for msg in STARTUP:
            await transport.write(encode_frame(msg.to_frame()))
            await clock.sleep(0.01)
        t_end = clock.now_s() + duration_s
        while clock.now_s() < t_end:
            await transport.write(encode_frame(m.AxisSetDir(0, round(abs(v_mps) * CPM), round(0.5 * CPM), 30000,
                                                            int(v_mps >= 0)).to_frame()))
            await clock.sleep(0.01)
            await transport.write(encode_frame(m.AxisSetDir(1, 0, 100000, 35000, 1).to_frame()))
            await clock.sleep(0.09)
        reader.cancel()
    await transport.aclose()
    await transport.aclose()  # idempotent
    return col


def test_url_parsing_and_errors() -> None:
    assert parse_sim_url("sim://bu-lab?speed=20&seed=3") == {"speed": "20", "seed": "3", "world": "bu-lab"}
    assert parse_sim_url("sim:///tmp/w.toml")["world"] == "/tmp/w.toml"
    assert parse_sim_url("sim://")["world"] == "bu-lab"
    with pytest.raises(ConfigError, match="bogus"):
        SimTransport("sim://bu-lab?bogus=1", ScaledClock(10))
    with pytest.raises(ConfigError, match="speed=max"):
        SimTransport("sim://bu-lab?speed=max", ScaledClock(10))
    with pytest.raises(ConfigError, match="dt"):
        SimTransport("sim://bu-lab?dt=1", ScaledClock(10))


def test_scaled_clock_serves_reports_and_moves_the_robot() -> None:
    clock = ScaledClock(10.0)
    transport = SimTransport("sim://bu-lab?speed=10&seed=1", clock)

    async def main() -> Collector:
        return await drive(clock, transport, 2.0, 0.1)

    col = asyncio.run(main())
    assert len(col.of(m.SysStatus)) == 1
    reports = col.of(m.SystemReport)
    assert {r.axis for r in reports} == {0, 1}
    # ~2 s at 10 Hz x 2 axes; a loaded machine may stall the process, and the simulation then pauses
    # (slipped_s) rather than run blind, so allow for a part of it
    assert len(reports) >= 40 * (1.0 - transport.slipped_s / 2.0) - 4
    assert len(reports) >= 20
    assert len(col.of(m.SonarReport)) >= 30
    assert len(col.of(m.IrReport)) >= 10
    assert transport.robot.commanded_target[0] == pytest.approx(0.1, rel=1e-3)
    assert transport.firmware.stats["rx_overflow_bytes"] == 0


def test_lockstep_runs_as_fast_as_possible_with_exact_rates() -> None:
    clock = lockstep.LockstepClock()
    transport = SimTransport("sim://bu-lab?speed=max&seed=2", clock)

    async def main() -> tuple[Collector, float, float]:
        x0, y0, _ = transport.robot.true_pose()
        col = await drive(clock, transport, 10.0, 0.1)
        x1, y1, _ = transport.robot.true_pose()
        moved = ((x1 - x0) ** 2 + (y1 - y0) ** 2) ** 0.5
        # the host goes quiet: the firmware's failsafe stops the robot within 0.5 s + the ramp down
        await transport.open()
        await clock.sleep(1.0)
        v_after = transport.robot.measured_velocity[0]
        await transport.aclose()
        return col, moved, v_after

    col, moved, v_after = lockstep.run(main())
    reports = col.of(m.SystemReport)
    # 10.06 s of reports at 10 Hz on two axes, independent of wall time
    assert len(reports) in range(198, 204)
    sonar = col.of(m.SonarReport)
    assert len(sonar) in range(330, 340)  # one set per 30 ms
    ids = {sid for rep in sonar for sid, _ in rep.readings}
    assert ids == set(range(8)) | set(range(16, 24))
    assert moved > 0.5
    assert v_after == 0.0
    assert transport.firmware.stats["failsafe_stops"] >= 1


def test_link_drop_raises_then_reopens() -> None:
    clock = lockstep.LockstepClock()
    transport = SimTransport("sim://bu-lab?speed=max&faults=link:1-2", clock)

    async def main() -> tuple[Collector, list[str]]:
        await transport.open()
        await transport.write(encode_frame(m.SystemReportRequest(100_000, 3).to_frame()))
        col = Collector(transport)
        await col.run()  # returns at the link drop
        events = [f"lost at {clock.now_s():.2f}"]
        await transport.aclose()
        while True:
            try:
                await transport.open()
                break
            except PortOpenError:
                events.append("refused")
                await clock.sleep(0.25)
        events.append(f"open at {clock.now_s():.2f}")
        data = await transport.read()
        await transport.aclose()
        events.append(f"read {len(data) > 0}")
        return col, events

    col, events = lockstep.run(main())
    assert isinstance(col.error, LinkLostError)
    assert len(col.of(m.SystemReport)) in (18, 20)
    assert events[0] == "lost at 1.00"
    assert "refused" in events
    assert events[-2] == "open at 2.00" and events[-1] == "read True"


def test_url_faults_reach_the_reader() -> None:
    clock = lockstep.LockstepClock()
    transport = SimTransport("sim://office?speed=max&seed=3&faults=split:4,corrupt:0.002", clock)

    async def main() -> tuple[list[int], FrameDecoder]:
        await transport.open()
        await transport.write(encode_frame(m.SonarRun(30_000, 0, 0, 2).to_frame()))
        decoder = FrameDecoder()
        sizes: list[int] = []
        while clock.now_s() < 5.0:
            data = await transport.read()
            sizes.append(len(data))
            decoder.feed(data)
        await transport.aclose()
        return sizes, decoder

    sizes, decoder = lockstep.run(main())
    assert max(sizes) <= 4
    assert decoder.stats.frames_ok > 100
    assert decoder.stats.bad_frames > 0


class ManualClock:
    """A clock the test moves by hand; sleepers wait until it is moved past their deadline."""

    def __init__(self) -> None:
        self.t = 0.0
        self.moved = asyncio.Event()

    @property
    def speed(self) -> float:
        return 1.0

    def now_s(self) -> float:
        return self.t

    async def sleep(self, duration_s: float) -> None:
        await self.sleep_until(self.t + duration_s)

    async def sleep_until(self, deadline_s: float) -> None:
        while self.t < deadline_s:
            self.moved.clear()
            await self.moved.wait()

    def to_wall_s(self, duration_s: float) -> float:
        return duration_s


def test_a_stalled_process_pauses_the_world_instead_of_running_blind() -> None:
    clock = ManualClock()
    transport = SimTransport("sim://bu-lab", clock)

    async def main() -> tuple[float, float]:
        await transport.open()
        await transport.write(encode_frame(m.SystemReportRequest(100_000, 3).to_frame()))
        clock.t = 0.1
        clock.moved.set()
        await asyncio.sleep(0)
        assert transport.firmware.time_s == pytest.approx(0.1) and transport.slipped_s == 0.0
        clock.t = 5.1  # the process did not run for 5 s
        await transport.write(b"")
        t_sim = transport.firmware.time_s
        await transport.aclose()
        return t_sim, transport.slipped_s

    t_sim, slipped = asyncio.run(main())
    assert t_sim == pytest.approx(0.35)  # 0.1 + the 0.25 s it may lag
    assert slipped == pytest.approx(4.75)
