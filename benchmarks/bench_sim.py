"""Simulation speed: simulated seconds per wall second, in-process, with every sensor at its default rate.

Three figures (target >= 100x for the in-process simulator):

* ``firmware``: :class:`Firmware.advance` at 5 ms steps around a :class:`SimRobot` driving in bu-lab,
  motor reports at 10 Hz on both axes, all 16 sonars (a set every 30 ms), IR at 10 Hz, DIO on; the host
  side only collects the bytes (the cost of the simulator alone).
* ``firmware+decode``: the same with the host decoding every frame into typed messages.
* ``sim:// lock-step``: the whole in-process transport under the lock-step clock (default dt 10 ms, and
  5 ms for comparison), with an asyncio host that writes the start-up frames, resends both axes at
  10 Hz and decodes everything it reads.

Each figure is given per wall second and per CPU second of this process (the second is what a machine
shared with other jobs cannot spoil).
"""

from __future__ import annotations

import asyncio
import time

from drivers.rflex import messages as m
from drivers.rflex.codec import FrameDecoder, encode_frame
from drivers.rflex.model import B14R, IR_ON_PARAMS
from drivers.sim import lockstep
from drivers.sim.firmware import Firmware
from drivers.sim.inprocess import SimTransport
from drivers.sim.robot import SimRobot
from drivers.sim.world import load_world

DT_S = 0.005
SIM_S = 60.0
STARTUP = (
    m.SystemReportRequest(100_000, 3),
    m.SonarRun(30_000, 0, 0, 2),
    m.DioReportsRequest(100_000),
    m.IrRun(IR_ON_PARAMS, 2),
    m.BrakeRelease(),
)


class Wander:
    """A wandering host: forward at 0.2 m/s curving one way then the other; after a bump it backs off for
    1 s while turning (as a collection behaviour would), so the robot is not pushing into a wall all the time."""

    def __init__(self) -> None:
        self.backoff_until_s = -1.0

    def bumped(self, t_s: float) -> None:
        if t_s >= self.backoff_until_s:
            self.backoff_until_s = t_s + 1.0

    def commands(self, t_s: float, *, pushing: bool = False) -> list[bytes]:
        v, w = 0.2, (0.4 if int(t_s / 5.0) % 2 else -0.4)
        if t_s < self.backoff_until_s and not pushing:
            v, w = -0.15, 1.0
        return [
            encode_frame(m.AxisSetDir(0, B14R.to_counts(0, abs(v)), B14R.to_counts(0, 0.5), 30000,
                                      int(v >= 0)).to_frame()),
            encode_frame(m.AxisSetDir(1, B14R.to_counts(1, abs(w)), B14R.to_counts(1, 1.5), 35000,
                                      int(w >= 0)).to_frame()),
        ]


def bench_firmware(decode: bool, *, pushing: bool = False, dt_s: float = DT_S) -> tuple[float, float, int]:
    """Without ``decode`` the host reads the robot's bumpers directly (keeping host cost out of the figure);
    ``pushing`` ignores bumps, so the robot spends most of the run pressed against walls (physics worst case)."""
    robot = SimRobot(load_world("bu-lab"), seed=1)
    fw = Firmware(robot, seed=1)
    decoder = FrameDecoder()
    for msg in STARTUP:
        fw.receive(encode_frame(msg.to_frame()))
        for _ in range(4):
            fw.advance(dt_s)
    host = Wander()
    n_bytes = 0
    steps = round(SIM_S / dt_s)
    per_cmd = round(0.1 / dt_s)
    t0 = time.perf_counter()
    c0 = time.process_time()
    for i in range(steps):
        if i % per_cmd == 0:
            cmds = host.commands(i * dt_s, pushing=pushing)
            fw.receive(cmds[0])
            fw.receive(cmds[1])
        fw.advance(dt_s)
        out = fw.take_output()
        n_bytes += len(out)
        if decode:
            for frame in decoder.feed(out):
                msg = m.decode_message(frame)
                if isinstance(msg, m.DioReport) and msg.data:
                    host.bumped(i * dt_s)
        elif any(robot.bumper_panels()):
            host.bumped(i * dt_s)
    return SIM_S / (time.perf_counter() - t0), SIM_S / (time.process_time() - c0), n_bytes


def bench_lockstep(url: str = "sim://bu-lab?speed=max&seed=1") -> tuple[float, float, int]:
    clock = lockstep.LockstepClock()
    transport = SimTransport(url, clock)
    frames = 0

    async def host() -> tuple[float, float]:
        nonlocal frames
        await transport.open()
        decoder = FrameDecoder()
        wander = Wander()

        async def reader() -> None:
            nonlocal frames
            while True:
                for frame in decoder.feed(await transport.read()):
                    msg = m.decode_message(frame)
                    frames += 1
                    if isinstance(msg, m.DioReport) and msg.data:
                        wander.bumped(clock.now_s())

        t0 = time.perf_counter()
        c0 = time.process_time()
        async with asyncio.TaskGroup() as tg:
            rx = tg.create_task(reader())
            for msg in STARTUP:
                await transport.write(encode_frame(msg.to_frame()))
                await clock.sleep(0.01)
            while clock.now_s() < SIM_S:
                cmds = wander.commands(clock.now_s())
                await transport.write(cmds[0])
                await clock.sleep(0.01)
                await transport.write(cmds[1])
                await clock.sleep(0.09)
            rx.cancel()
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0
        await transport.aclose()
        return wall, cpu

    wall, cpu = lockstep.run(host())
    return SIM_S / wall, SIM_S / cpu, frames


def main() -> None:
    bench_firmware(False)  # warm-up: numba compiles (or loads its cache) once
    for label, decode, pushing, dt_s in (
        ("firmware", False, False, DT_S),
        ("firmware+decode", True, False, DT_S),
        ("firmware dt 10 ms", False, False, 0.01),
        ("firmware, pushing", False, True, DT_S),
    ):
        x, x_cpu, n_bytes = bench_firmware(decode, pushing=pushing, dt_s=dt_s)
        print(f"{label:18s} {x:6.0f} x real time per wall s, {x_cpu:6.0f} x per CPU s  "
              f"({n_bytes / SIM_S:.0f} B/s simulated, {SIM_S:.0f} s at dt {dt_s} s)")
    for label, url in (("sim:// lock-step", "sim://bu-lab?speed=max&seed=1"),
                       ("  ... at dt 5 ms", "sim://bu-lab?speed=max&seed=1&dt=0.005")):
        x, x_cpu, frames = bench_lockstep(url)
        print(f"{label:18s} {x:6.0f} x real time per wall s, {x_cpu:6.0f} x per CPU s  "
              f"({frames / SIM_S:.0f} frames/s simulated, asyncio host decodes all)")
    print("target: >= 100 x real time in-process (per CPU s is the figure a loaded machine cannot spoil)")
