"""Hardware-in-the-loop: ``b14d sim --pty`` driven through pyserial, as a host driver written from the spec would."""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterator

import pytest
import serial
from hil import SimPty, sim_pty

from drivers.rflex import messages as m
from drivers.rflex.codec import FrameDecoder, encode_frame
from drivers.rflex.model import B14R, IR_ON_PARAMS

SPEED = 20.0
CPM = B14R.trans_counts_per_m

STARTUP = (
    m.SysStatusRequest(),
    m.SetDefaults(),
    m.SystemReportRequest(100_000, 3),
    m.SonarRun(30_000, 0, 0, 2),
    m.DioReportsRequest(100_000),
    m.IrRun(IR_ON_PARAMS, 2),
    m.BrakeRelease(),
    m.AxisSetDir(0, 0, round(0.5 * CPM), 0, 1),
    m.AxisSetDir(1, 0, round(1.5 * B14R.rot_counts_per_rad), 0, 1),
)


@pytest.fixture
def sim() -> Iterator[SimPty]:
    with sim_pty(speed=SPEED, seed=4) as running:
        yield running


def wrapped_delta(a: int, b: int) -> int:
    return ((b - a + (1 << 31)) % (1 << 32)) - (1 << 31)


def pump(port: serial.Serial, decoder: FrameDecoder, sim_s: float, v_counts: int | None) -> list[m.Message]:
    """Read for ``sim_s`` simulated seconds, resending both axes at 10 Hz (simulated) when ``v_counts`` is set."""
    msgs: list[m.Message] = []
    period_wall = 0.1 / SPEED
    t_end = time.monotonic() + sim_s / SPEED
    next_cmd = time.monotonic()
    while time.monotonic() < t_end:
        if v_counts is not None and time.monotonic() >= next_cmd:
            port.write(encode_frame(m.AxisSetDir(0, v_counts, round(0.5 * CPM), 30000, 1).to_frame()))
            time.sleep(period_wall / 10)
            port.write(encode_frame(m.AxisSetDir(1, 0, 100_000, 35000, 1).to_frame()))
            next_cmd += period_wall
        data = port.read(4096)
        msgs += [m.decode_message(f) for f in decoder.feed(data)]
    return msgs


def test_pty_serves_motor_and_sonar_reports(sim: SimPty) -> None:
    assert sim.path.startswith("/dev/")
    port = serial.Serial(sim.path, 115200, timeout=0.002)
    decoder = FrameDecoder()
    try:
        for msg in STARTUP:
            port.write(encode_frame(msg.to_frame()))
            time.sleep(0.01 / SPEED * 2)  # ~20 ms simulated between frames: no flooding
        msgs = pump(port, decoder, 6.0, round(0.15 * CPM))
    finally:
        port.close()
    status = [x for x in msgs if isinstance(x, m.SysStatus)]
    assert len(status) == 1
    assert 10.0 < B14R.volts(status[0].voltage_raw) < 15.0  # type: ignore[operator]
    assert status[0].brake == 1, "the base starts braked; the reply precedes BRAKE_RELEASE"
    trans = [x for x in msgs if isinstance(x, m.SystemReport) and x.axis == 0]
    rot = [x for x in msgs if isinstance(x, m.SystemReport) and x.axis == 1]
    assert len(trans) > 30 and len(rot) > 30
    travelled = sum(wrapped_delta(a.position, b.position) for a, b in itertools.pairwise(trans)) / CPM
    assert travelled > 0.3, f"the robot should have driven forward, odometry says {travelled:.3f} m"
    assert max(r.velocity for r in trans) == pytest.approx(0.15 * CPM, rel=0.2)
    sonar = [x for x in msgs if isinstance(x, m.SonarReport)]
    ids = {sid for rep in sonar for sid, _ in rep.readings}
    assert ids == set(range(8)) | set(range(16, 24)), "all 16 sonars, bank table ids"
    ranges = [raw for rep in sonar for _, raw in rep.readings if raw < 0x7FFE]
    assert ranges and all(0 < raw / 1476 < 7.0 for raw in ranges)
    assert any(isinstance(x, m.IrReport) for x in msgs)
    assert decoder.stats.bad_frames == 0


def test_pty_survives_the_host_reopening_it_and_failsafe_stops(sim: SimPty) -> None:
    port = serial.Serial(sim.path, 115200, timeout=0.002)
    decoder = FrameDecoder()
    for msg in STARTUP:
        port.write(encode_frame(msg.to_frame()))
        time.sleep(0.01 / SPEED * 2)
    pump(port, decoder, 2.0, round(0.1 * CPM))
    port.close()
    time.sleep(0.05)
    port = serial.Serial(sim.path, 115200, timeout=0.002)
    try:
        decoder = FrameDecoder()  # a fresh host: stale bytes of the old session only cost a resync
        msgs = pump(port, decoder, 3.0, None)  # no commands: the failsafe has stopped the robot
    finally:
        port.close()
    trans = [x for x in msgs if isinstance(x, m.SystemReport) and x.axis == 0]
    assert len(trans) > 10, "reports keep flowing after the reopen"
    assert trans[-1].velocity == 0


def test_cli_fault_knobs_build_the_fault_config() -> None:
    from b14d.cli import build_parser
    from b14d.commands.sim import fault_config

    args = build_parser().parse_args(["sim", "--pty", "--corrupt", "0.01", "--split", "8", "--link-drop", "5:6",
                                      "--faults", "glitch:0.001,link:1-2"])
    cfg = fault_config(args)
    assert cfg is not None
    assert (cfg.corrupt_p, cfg.split_max_bytes, cfg.odom_glitch_p) == (0.01, 8, 0.001)
    assert cfg.link_drops == ((1.0, 2.0), (5.0, 6.0))
    assert fault_config(build_parser().parse_args(["sim", "--pty"])) is None
    with pytest.raises(SystemExit):
        build_parser().parse_args(["sim", "--pty", "--link-drop", "6:5"])


def _count_status_replies(stall_s: float) -> int:
    """In-process PtyServer at speed 2: write 10 SYS_STATUS requests at once (90 bytes, more than the
    firmware's 64-byte input buffer), blocking the event loop for ``stall_s`` wall seconds meanwhile.
    (A low speed, so that ordinary scheduling jitter of a loaded machine does not look like a stall.)"""
    from drivers.clock import ScaledClock
    from drivers.sim.firmware import Firmware
    from drivers.sim.pty_server import PtyServer
    from drivers.sim.robot import SimRobot
    from drivers.sim.world import load_world

    clock = ScaledClock(2.0)
    server = PtyServer(Firmware(SimRobot(load_world("bu-lab"))), clock)

    async def main() -> int:
        import asyncio

        async with server:
            serve = asyncio.ensure_future(server.serve())
            port = serial.Serial(server.path, 115200, timeout=0)
            try:
                await clock.sleep(0.2)
                port.write(encode_frame(m.SysStatusRequest().to_frame()) * 10)
                time.sleep(stall_s)  # noqa: ASYNC251 - blocks the loop on purpose: the server reads the burst late
                await clock.sleep(0.5)
                decoder = FrameDecoder()
                return sum(isinstance(m.decode_message(f), m.SysStatus) for f in decoder.feed(port.read(65536)))
            finally:
                port.close()
                serve.cancel()
                with pytest.raises(asyncio.CancelledError):
                    await serve

    import asyncio

    return asyncio.run(main())


def test_pty_server_floods_only_when_the_host_floods() -> None:
    assert _count_status_replies(0.0) < 10, "a burst read as it came is a flood: commands get lost"
    # read late (the server was not scheduled): the frames are spread over the time it was late
    assert _count_status_replies(0.1) == 10
