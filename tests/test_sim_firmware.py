"""The rFLEX firmware emulation, sans-IO: frames in, frames out, simulated time from the test."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import pytest

from drivers.errors import ConfigError
from drivers.rflex import messages as m
from drivers.rflex.codec import Frame, FrameDecoder, encode_frame
from drivers.rflex.model import B14R, IR_ON_PARAMS
from drivers.sim.faults import FaultConfig, FaultInjector
from drivers.sim.firmware import Firmware, FirmwareConfig
from drivers.sim.robot import SimRobot
from drivers.sim.world import load_world

DT = 0.005
CPM = B14R.trans_counts_per_m
CPR = B14R.rot_counts_per_rad


@dataclass
class FakeRobot:
    """A deterministic stand-in for SimRobot: accel-limited axes, scripted sensors."""

    brake: bool = False
    target: list[float] = field(default_factory=lambda: [0.0, 0.0])
    accel: list[float] = field(default_factory=lambda: [1.0, 1.0])
    vel: list[float] = field(default_factory=lambda: [0.0, 0.0])
    enc: list[float] = field(default_factory=lambda: [0.0, 0.0])
    bumpers: tuple[int, int] = (0, 0)
    battery_v: float = 13.0
    fired: list[int] = field(default_factory=list)

    def set_axis_target(self, axis: int, velocity: float, acceleration: float) -> None:
        self.target[axis] = velocity
        self.accel[axis] = acceleration

    def step(self, dt_s: float) -> None:
        for a in (0, 1):
            if self.brake:
                self.vel[a] = 0.0
                continue
            dv = self.target[a] - self.vel[a]
            lim = self.accel[a] * dt_s
            self.vel[a] += max(-lim, min(lim, dv))
            self.enc[a] += self.vel[a] * dt_s

    @property
    def encoder_translation_m(self) -> float:
        return self.enc[0]

    @property
    def encoder_rotation_rad(self) -> float:
        return self.enc[1]

    @property
    def measured_velocity(self) -> tuple[float, float]:
        return self.vel[0], self.vel[1]

    def fire_sonar(self, ring_index: int) -> float | None:
        self.fired.append(ring_index)
        return None if ring_index == 5 else 0.5 + 0.1 * ring_index

    def ir_values(self) -> npt.NDArray[np.uint8]:
        return np.arange(10, 26, dtype=np.uint8)

    def bumper_panels(self) -> tuple[int, int]:
        return self.bumpers


class Host:
    """The test's side of the link: encodes requests, decodes everything the firmware sends."""

    def __init__(self, fw: Firmware) -> None:
        self.fw = fw
        self.decoder = FrameDecoder()
        self.frames: list[Frame] = []

    def send(self, msg: object, *, stuff: bool = True) -> None:
        self.fw.receive(encode_frame(msg.to_frame(), stuff=stuff))  # type: ignore[attr-defined]

    def run(self, duration_s: float) -> list[m.Message]:
        """Advance the firmware and return the messages it sent meanwhile."""
        start = len(self.frames)
        for _ in range(round(duration_s / DT)):
            self.fw.advance(DT)
            self.frames += self.decoder.feed(self.fw.take_output())
        return [m.decode_message(f) for f in self.frames[start:]]


def of(msgs: list[m.Message], cls: type) -> list:
    return [x for x in msgs if isinstance(x, cls)]


def wrapped_delta(a: int, b: int) -> int:
    """b - a on a signed 32-bit counter that wraps (what a host must do)."""
    return ((b - a + (1 << 31)) % (1 << 32)) - (1 << 31)


def make(**cfg: object) -> tuple[FakeRobot, Firmware, Host]:
    robot = FakeRobot()
    fw = Firmware(robot, seed=3, config=FirmwareConfig(**cfg))  # type: ignore[arg-type]
    return robot, fw, Host(fw)


def test_startup_turns_on_motor_reports_per_axis() -> None:
    robot, _fw, host = make()
    assert robot.brake, "the base starts braked"
    assert host.run(0.5) == [], "a base says nothing until asked"
    host.send(m.SystemReportRequest(100_000, 3))
    msgs = host.run(1.0)
    reports = of(msgs, m.SystemReport)
    assert len(reports) in (19, 20)  # 10 Hz x 2 axes, the first one period after the request
    assert [r.axis for r in reports[:4]] == [0, 1, 0, 1]
    ids = [f.id for f in host.frames]
    assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(ids)), "running ID numbers"
    # counters start near 2^31 so the wrap is exercised
    assert all(abs(abs(r.position) - (1 << 31)) < (1 << 17) for r in reports)
    stamps = [r.timestamp for r in reports if r.axis == 0]
    assert all(b - a == 100 for a, b in itertools.pairwise(stamps)), "timestamps in ms, one period apart"
    # only axis 1
    host.send(m.SystemReportRequest(100_000, 2))
    host.run(0.05)
    assert {r.axis for r in of(host.run(0.5), m.SystemReport)} == {1}
    host.send(m.SystemReportRequest(0, 0))
    host.run(0.05)
    assert of(host.run(0.5), m.SystemReport) == []


def test_velocity_moves_the_counters_across_the_wrap() -> None:
    start = (1 << 31) - 2000  # 2000 counts below the signed wrap: 0.024 m of travel
    robot, _fw, host = make(counter_start=(start, start))
    host.send(m.SystemReportRequest(100_000, 3))
    host.send(m.BrakeRelease())
    v_counts = round(0.2 * CPM)
    w_counts = round(0.3 * CPR)
    reports: list[m.SystemReport] = []
    for _ in range(30):  # 3 s, resending both axes at 10 Hz like a host
        host.send(m.AxisSetDir(0, v_counts, round(0.5 * CPM), 30000, 1))
        host.run(0.01)
        host.send(m.AxisSetDir(1, w_counts, round(1.5 * CPR), 35000, 0))
        reports += of(host.run(0.09), m.SystemReport)
    trans = [r for r in reports if r.axis == 0]
    rot = [r for r in reports if r.axis == 1]
    assert any(r.position < 0 for r in trans) and any(r.position > 0 for r in trans), "crossed the wrap"
    total = sum(wrapped_delta(a.position, b.position) for a, b in itertools.pairwise(trans))
    total += wrapped_delta(start - (1 << 32), trans[0].position)
    assert total == pytest.approx(robot.enc[0] * CPM, abs=2)
    assert robot.enc[0] > 0.4
    assert trans[-1].velocity == pytest.approx(v_counts, rel=1e-3)
    assert robot.vel[1] == pytest.approx(-0.3, rel=1e-4), "direction 0 = negative"
    assert rot[-1].velocity == pytest.approx(-w_counts, rel=1e-3)
    rot_total = sum(wrapped_delta(a.position, b.position) for a, b in itertools.pairwise(rot))
    assert rot_total < 0
    # an accelerating axis reports acceleration and torque; a cruising one ~0
    assert any(r.acceleration > 0 and r.torque > 0 for r in trans[:5])
    assert trans[-1].acceleration == 0


def test_set_pos_zeroes_the_counter() -> None:
    robot, fw, host = make()
    host.send(m.SystemReportRequest(100_000, 1))
    host.send(m.BrakeRelease())
    host.send(m.AxisSetDir(0, round(0.2 * CPM), round(0.5 * CPM), 30000, 1))
    host.run(1.0)
    host.send(m.AxisSetPos(0, 0, round(0.5 * CPM), 30000, 0))
    host.run(0.02)
    assert abs(fw.position_counter(0)) < 0.01 * CPM
    assert robot.target[0] == 0.0


def test_failsafe_stops_a_robot_without_commands() -> None:
    robot, fw, host = make(failsafe_s=0.5)
    host.send(m.BrakeRelease())
    host.send(m.AxisSetDir(0, round(0.3 * CPM), round(1.0 * CPM), 30000, 1))
    host.run(0.4)
    assert robot.vel[0] == pytest.approx(0.3, rel=1e-4)
    host.run(0.3)  # 0.7 s after the command: failsafe tripped at 0.5 s
    assert robot.target[0] == 0.0
    host.run(0.5)
    assert robot.vel[0] == 0.0
    assert fw.stats["failsafe_stops"] == 1
    # a host resending at 10 Hz keeps it moving
    for _ in range(20):
        host.send(m.AxisSetDir(0, round(0.3 * CPM), round(1.0 * CPM), 30000, 1))
        host.run(0.1)
    assert robot.vel[0] == pytest.approx(0.3, rel=1e-4)
    assert fw.stats["failsafe_stops"] == 1


def test_brake_defaults_and_sys_status() -> None:
    robot, fw, host = make()
    host.send(m.SysStatusRequest())
    (status,) = of(host.run(0.05), m.SysStatus)
    assert status.brake == 1
    assert status.voltage_raw == round((13.0 - 1.2) * 100)
    assert B14R.volts(status.voltage_raw) == pytest.approx(13.0)
    host.send(m.BrakeRelease())
    host.run(0.05)
    assert not robot.brake
    host.send(m.SysStatusRequest())
    (status,) = of(host.run(0.05), m.SysStatus)
    assert status.brake == 0
    assert status.timestamp == pytest.approx(fw.time_s * 1000, abs=60)
    host.send(m.AxisSetDir(1, round(0.5 * CPR), round(2.0 * CPR), 35000, 1))
    host.run(0.1)
    assert robot.target[1] == pytest.approx(0.5, rel=1e-4)
    assert robot.accel[1] == pytest.approx(2.0, rel=1e-4)
    host.send(m.SetDefaults())
    host.run(0.05)
    assert robot.target[1] == 0.0
    assert robot.accel[1] == pytest.approx(1.5, rel=1e-4)
    host.send(m.AxisSetDir(0, round(0.2 * CPM), round(0.5 * CPM), 30000, 1))
    host.send(m.BrakeSet())
    host.run(0.05)
    assert robot.brake
    assert robot.target == [0.0, 0.0]


def test_sonar_sets_fire_in_turn() -> None:
    robot, _fw, host = make()
    host.send(m.SonarRun(30_000, 0, 0, 2))
    host.run(0.02)
    reports = of(host.run(0.48), m.SonarReport)
    assert len(reports) == 16  # one set per 30 ms, full ring (8 sets) every 240 ms
    for k, rep in enumerate(reports):
        s = k % 8
        assert [sid for sid, _ in rep.readings] == [s, 16 + s]
    by_id = {sid: raw for rep in reports for sid, raw in rep.readings}
    assert by_id[0] == round(0.5 * 1476)
    assert by_id[16 + 7] == round((0.5 + 0.1 * 15) * 1476)
    assert by_id[5] == 0x7FFE, "no echo"
    assert robot.fired[:4] == [0, 8, 1, 9], "one sonar per bank, ring via the bank table"
    stamps = [r.timestamp for r in reports]
    assert all(b - a == 30 for a, b in itertools.pairwise(stamps))
    host.send(m.SonarRun(0, 0, 0, 0))
    host.run(0.05)
    assert of(host.run(0.5), m.SonarReport) == []


def test_sonar_set_delay_pauses_between_cycles() -> None:
    _, _, host = make()
    host.send(m.SonarRun(30_000, 0, 100_000, 2))
    host.run(0.02)
    stamps = [r.timestamp for r in of(host.run(0.8), m.SonarReport)]
    gaps = {b - a for a, b in itertools.pairwise(stamps)}
    assert gaps == {30, 130}


def test_dio_reports_bump_changes_with_hold_off() -> None:
    robot, _fw, host = make()
    robot.bumpers = (0b0010, 0)
    assert of(host.run(0.2), m.DioReport) == [], "DIO reports are off until requested"
    host.send(m.DioReportsRequest(100_000))
    (first,) = of(host.run(0.05), m.DioReport)
    assert (first.address, first.data) == (0x40, 0b0010)
    robot.bumpers = (0b0110, 0)
    held = of(host.run(0.03), m.DioReport)
    assert held == [], "hold-off: no second report within the period"
    (late,) = of(host.run(0.1), m.DioReport)
    assert late.data == 0b0110
    robot.bumpers = (0, 0b1000)
    msgs = of(host.run(0.2), m.DioReport)
    assert {(x.address, x.data) for x in msgs} == {(0x40, 0), (0x41, 0b1000)}
    assert of(host.run(0.3), m.DioReport) == [], "no change, no report"


def test_ir_reports_two_banks_at_10_hz() -> None:
    _, _, host = make()
    host.send(m.IrRun(IR_ON_PARAMS, 2))
    host.run(0.02)
    reports = of(host.run(1.0), m.IrReport)
    assert len(reports) in (9, 10, 11)
    rep = reports[0]
    assert len(rep.banks) == 2 and all(len(b) == 13 for b in rep.banks)
    assert list(rep.banks[0][:8]) == list(range(10, 18))
    assert list(rep.banks[1][:8]) == list(range(18, 26))
    assert rep.banks[0][8:] == bytes(5)
    host.send(m.IrRun((0, 0, 0, 0, 0), 0))
    host.run(0.05)
    assert of(host.run(0.5), m.IrReport) == []


def test_bad_input_is_dropped_silently_and_good_input_still_works() -> None:
    _, fw, host = make()
    good = encode_frame(m.SysStatusRequest().to_frame())
    bad = bytearray(good)
    bad[-3] ^= 0xFF  # checksum
    fw.receive(bytes(bad))
    assert host.run(0.1) == []
    fw.receive(b"\x00\x1b\x7c\xff garbage \x1b")
    host.run(0.05)
    fw.receive(good)
    assert len(of(host.run(0.1), m.SysStatus)) == 1
    # a message with an impossible length for its opcode
    fw.receive(encode_frame(Frame(2, 7, b"\x00" * 5)))
    host.run(0.1)
    assert fw.stats["bad_in"] >= 2
    assert fw.stats["frames_in"] == 1


def test_stuffed_and_raw_host_frames_are_both_accepted() -> None:
    robot, _, host = make()
    host.send(m.BrakeRelease(), stuff=False)
    # 0x1B and 0x7C inside the velocity need stuffing; raw 7C is harmless, raw 1B would break the frame
    v = 0x7C1B
    host.send(m.AxisSetDir(0, v, round(0.5 * CPM), 30000, 1))
    host.run(0.05)
    assert robot.target[0] == pytest.approx(v / CPM)
    host.send(m.AxisSetDir(0, 0x7C7C, round(0.5 * CPM), 30000, 1), stuff=False)
    host.run(0.05)
    assert robot.target[0] == pytest.approx(0x7C7C / CPM)
    host.send(m.AxisSetDir(0, 0x1B1B, round(0.5 * CPM), 30000, 1), stuff=False)
    host.run(0.05)
    assert robot.target[0] == pytest.approx(0x7C7C / CPM), "a raw 1B inside data breaks the frame"


def test_flooding_loses_commands_pacing_does_not() -> None:
    _, fw, host = make()
    request = encode_frame(m.SysStatusRequest().to_frame())
    fw.receive(request * 20)  # back-to-back
    flooded = of(host.run(0.5), m.SysStatus)
    assert 0 < len(flooded) < 20
    assert fw.stats["rx_overflow_bytes"] > 0
    paced = []
    for _ in range(20):
        fw.receive(request)
        paced += of(host.run(0.01), m.SysStatus)
    assert len(paced) == 20


def test_fault_config_spec_and_validation() -> None:
    cfg = FaultConfig.from_spec("corrupt:0.01,drop:0.002,split:7,garbage:0.1,glitch:0.05,link:2-3+5-6.5")
    assert cfg.corrupt_p == 0.01 and cfg.split_max_bytes == 7
    assert cfg.link_drops == ((2.0, 3.0), (5.0, 6.5))
    assert FaultConfig.from_spec("") == FaultConfig()
    with pytest.raises(ConfigError, match="corrupt_p"):
        FaultConfig(corrupt_p=1.5)
    with pytest.raises(ConfigError, match="bogus"):
        FaultConfig.from_spec("bogus:1")
    with pytest.raises(ConfigError, match="link"):
        FaultConfig.from_spec("link:3")
    inj = FaultInjector(FaultConfig(split_max_bytes=3), seed=1)
    chunks = inj.split(bytes(range(100)))
    assert b"".join(chunks) == bytes(range(100)) and max(map(len, chunks)) <= 3 and len(chunks) > 30


def _faulty(faults: FaultConfig) -> tuple[FakeRobot, Firmware, Host]:
    robot = FakeRobot()
    fw = Firmware(robot, seed=5, faults=faults)
    host = Host(fw)
    host.send(m.SystemReportRequest(100_000, 3))
    host.send(m.SonarRun(30_000, 0, 0, 2))
    host.send(m.IrRun(IR_ON_PARAMS, 2))
    return robot, fw, host


def test_output_faults_corrupt_drop_and_garbage_are_survivable() -> None:
    _, fw, host = _faulty(FaultConfig(corrupt_p=0.002, drop_p=0.002, garbage_p=0.05))
    msgs = host.run(10.0)
    stats = host.decoder.stats
    assert stats.bad_frames > 0, "some frames arrive damaged"
    assert len(of(msgs, m.SonarReport)) > 250, "most frames still get through"
    assert fw.stats["frames_out"] > len(host.frames)


def test_split_output_decodes_the_same() -> None:
    _, fw, _ = _faulty(FaultConfig(split_max_bytes=5))
    decoder = FrameDecoder()
    sizes = []
    frames = []
    for _ in range(200):
        fw.advance(DT)
        for chunk in fw.take_chunks():
            sizes.append(len(chunk))
            frames += decoder.feed(chunk)
    assert max(sizes) <= 5
    assert decoder.stats.bad_frames == 0 and len(frames) > 40


def test_odometry_glitches_are_absurd_jumps() -> None:
    _, fw, host = _faulty(FaultConfig(odom_glitch_p=0.1))
    trans = [r for r in of(host.run(10.0), m.SystemReport) if r.axis == 0]
    deltas = [abs(wrapped_delta(a.position, b.position)) for a, b in itertools.pairwise(trans)]
    assert fw.stats["odom_glitches"] > 0
    assert max(deltas) > 100 * CPM, "a glitch is far beyond 1 m per period"
    assert sorted(deltas)[len(deltas) // 2] == 0, "the robot is standing: most deltas are zero"


def test_link_drop_silences_both_ways_then_returns() -> None:
    robot, fw, host = _faulty(FaultConfig(link_drops=((1.0, 2.0),)))
    host.run(1.0)
    assert not fw.link_up() or fw.time_s < 1.0 + 1e-9
    host.run(0.01)
    assert not fw.link_up()
    silent = host.run(0.9)
    assert silent == []
    host.send(m.BrakeRelease())  # lost: the link is down
    host.run(0.2)
    assert fw.link_up()
    assert robot.brake
    assert len(host.run(1.0)) > 20


def test_with_the_real_simulated_robot() -> None:
    robot = SimRobot(load_world("bu-lab"), seed=2)
    fw = Firmware(robot, seed=2)
    host = Host(fw)
    for msg in (m.SystemReportRequest(100_000, 3), m.SonarRun(30_000, 0, 0, 2), m.DioReportsRequest(100_000),
                m.IrRun(IR_ON_PARAMS, 2), m.BrakeRelease()):
        host.send(msg)
        host.run(0.01)
    x0, y0, _ = robot.true_pose()
    trans: list[m.SystemReport] = []
    sonar: list[m.SonarReport] = []
    for _ in range(10):
        host.send(m.AxisSetDir(0, round(0.1 * CPM), round(0.5 * CPM), 30000, 1))
        host.run(0.01)
        host.send(m.AxisSetDir(1, 0, round(1.5 * CPR), 35000, 1))
        msgs = host.run(0.09)
        trans += [r for r in of(msgs, m.SystemReport) if r.axis == 0]
        sonar += of(msgs, m.SonarReport)
    x1, y1, _ = robot.true_pose()
    odom_m = sum(wrapped_delta(a.position, b.position) for a, b in itertools.pairwise(trans)) / CPM
    moved = float(np.hypot(x1 - x0, y1 - y0))
    assert moved > 0.05
    assert odom_m == pytest.approx(moved, abs=0.03)
    ids = {sid for rep in sonar for sid, _ in rep.readings}
    assert ids == set(range(8)) | set(range(16, 24)), "all 16 sonars reported"
    assert any(raw < 0x7FFE for rep in sonar for _, raw in rep.readings)
