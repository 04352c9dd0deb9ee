"""Sans-IO base protocol: start-up/shutdown sequences, velocity frames, odometry, sonar, IR, bumps, volts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.base.config import BaseConfig
from drivers.base.protocol import BaseProtocol, BatteryReading, wrap_delta_s32
from drivers.errors import ConfigError
from drivers.rflex import messages as m
from drivers.rflex.codec import Frame, FrameDecoder
from drivers.rflex.model import B14R, SonarBankTable
from drivers.types import BumpState, IrScan, Odometry, SonarScan

CPM = B14R.trans_counts_per_m
CPR = B14R.rot_counts_per_rad


def decode(frames: list[bytes]) -> list[m.Message]:
    dec = FrameDecoder()
    out = [m.decode_message(f) for b in frames for f in dec.feed(b)]
    assert dec.stats.bad_frames == 0
    return out


def motor(axis: int, position: int, velocity: int = 0) -> Frame:
    # The wire is signed 32-bit: fold any integer onto it, as a wrapping counter does.
    pos = (position + 2**31) % 2**32 - 2**31
    return m.SystemReport(0, 0, axis, pos, velocity, 0, 0).to_frame()


def test_startup_sequence() -> None:
    msgs = decode(BaseProtocol(BaseConfig()).startup_frames())
    acc_t, acc_r = round(0.5 * CPM), round(1.5 * CPR)
    assert msgs == [
        m.SetDefaults(),
        m.AxisSetDir(0, 0, acc_t, 0, 1),
        m.AxisSetDir(1, 0, acc_r, 0, 1),
        m.SystemReportRequest(100000, 3),
        m.DioReportsRequest(100000),
        m.BrakeRelease(),
        m.SonarRun(30000, 0, 0, 2),
        m.IrRun((0, 70, 10, 20, 150), 2),
        m.SysStatusRequest(),
    ]
    # Byte-exact where the spec has worked frames.
    frames = BaseProtocol(BaseConfig()).startup_frames()
    assert frames[0].hex(" ").upper() == "1B 02 02 00 0A 00 08 1B 03"
    assert frames[3].hex(" ").upper() == "1B 02 02 00 22 08 00 01 86 A0 00 00 00 03 0C 1B 03"
    assert frames[6].hex(" ").upper() == "1B 02 04 04 00 0D 00 00 75 30 00 00 00 00 00 00 00 00 02 4A 1B 03"


def test_shutdown_sequence_zeroes_first() -> None:
    msgs = decode(BaseProtocol(BaseConfig()).shutdown_frames())
    assert [type(x) for x in msgs[:2]] == [m.AxisSetDir, m.AxisSetDir]
    assert all(isinstance(x, m.AxisSetDir) and x.velocity == 0 for x in msgs[:2])
    assert msgs[2:] == [
        m.IrRun((0, 0, 0, 0, 0), 0),
        m.SonarRun(0, 0, 0, 0),
        m.BrakeSet(),
        m.DioReportsRequest(0),
        m.SystemReportRequest(0, 0),
    ]


def test_velocity_frames_both_axes() -> None:
    p = BaseProtocol(BaseConfig())
    t, r = decode(p.axis_frames(0.3, -0.5))
    assert t == m.AxisSetDir(0, 25247, round(0.5 * CPM), 30000, 1)
    assert r == m.AxisSetDir(1, 37528, round(1.5 * CPR), 35000, 0)
    zt, zr = decode(p.axis_frames(0.0, 0.0))
    assert (zt.velocity, zt.direction, zr.velocity, zr.direction) == (0, 1, 0, 1)  # type: ignore[union-attr]


def test_host_stuffing_is_a_setting() -> None:
    v = 0x1B / CPM  # a velocity whose counts hold a 1B byte
    stuffed = BaseProtocol(BaseConfig()).axis_frames(v, 0.0)[0]
    raw = BaseProtocol(BaseConfig(stuff_host_frames=False)).axis_frames(v, 0.0)[0]
    assert stuffed[2:-2].count(b"\x1b") == 1 and raw[2:-2].count(b"\x1b") == 1
    assert len(raw) == len(stuffed) - 1  # the 00 after the 1B is the only difference
    assert stuffed.replace(b"\x1b\x00", b"\x1b") == raw
    assert decode([stuffed])[0].velocity == 0x1B  # type: ignore[union-attr]


def test_wrap_delta() -> None:
    assert wrap_delta_s32(-(2**31), 2**31 - 1) == 1
    assert wrap_delta_s32(2**31 - 1, -(2**31)) == -1
    assert wrap_delta_s32(5, 2) == 3
    assert wrap_delta_s32(0, 2**32 - 1) == 1  # the unsigned view works too


def test_odometry_across_the_32_bit_wrap() -> None:
    p = BaseProtocol(BaseConfig())
    start = 2**31 - 20000
    p.handle(motor(0, start), 0.0)
    assert p.handle(motor(1, 0), 0.0)[0] == Odometry(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    pos = start
    for k in range(1, 9):  # 8 reports of +10000 counts: crosses +2^31 -> -2^31 on the way
        pos += 10000
        p.handle(motor(0, pos, velocity=100000), 0.1 * k)
        (odom,) = p.handle(motor(1, 0), 0.1 * k)
    assert isinstance(odom, Odometry)
    assert odom.x_m == pytest.approx(80000 / CPM)
    assert odom.y_m == pytest.approx(0.0)
    assert odom.v_mps == pytest.approx(100000 / CPM)
    assert p.counters["odom_glitches"] == 0


def test_rotation_then_translation() -> None:
    p = BaseProtocol(BaseConfig())
    p.handle(motor(0, 0), 0.0)
    p.handle(motor(1, 0), 0.0)
    quarter = round(math.pi / 2 * CPR)
    p.handle(motor(1, quarter // 2), 0.1)  # at most 90 degrees per report is plausible
    p.handle(motor(1, quarter), 0.2)
    p.handle(motor(0, round(0.5 * CPM)), 0.3)
    (odom,) = p.handle(motor(0, round(1.0 * CPM)), 0.4)  # axis 0 twice: one Odometry anyway
    assert isinstance(odom, Odometry)
    assert odom.theta_rad == pytest.approx(math.pi / 2, abs=1e-4)
    assert odom.x_m == pytest.approx(0.0, abs=1e-4)
    assert odom.y_m == pytest.approx(1.0, abs=1e-4)


def test_odometry_glitch_rejected_and_rebased() -> None:
    p = BaseProtocol(BaseConfig())
    p.handle(motor(0, 1000), 0.0)
    p.handle(motor(0, 1000 + round(2.0 * CPM)), 0.1)  # 2 m in one period: a glitch
    assert p.counters["odom_glitches"] == 1
    assert p.x_m == 0.0
    p.handle(motor(0, 1000 + round(2.1 * CPM)), 0.2)  # normal motion from the new reference
    assert p.x_m == pytest.approx(0.1, abs=1e-4)
    p.handle(motor(1, 0), 0.3)
    p.handle(motor(1, round(3.0 * CPR)), 0.4)  # 3 rad in one period
    assert p.counters["odom_glitches"] == 2
    assert p.theta_rad == 0.0
    p.reset_link()  # a new session: the first report is only a reference
    p.handle(motor(0, -(10**9)), 0.5)
    assert p.counters["odom_glitches"] == 2 and p.x_m == pytest.approx(0.1, abs=1e-4)


def test_sonar_bank_table_and_ranges() -> None:
    p = BaseProtocol(BaseConfig())
    report = m.SonarReport(0, 0, ((3, 1476), (16 + 3, 0x7FFE), (9, 100), (20, 1476 * 20), (0, 0x7FFF)))
    (scan,) = p.handle(report.to_frame(), 2.5)
    assert isinstance(scan, SonarScan)
    assert scan.ranges_m[3] == pytest.approx(1.0)
    assert scan.ranges_m[11] == 6.0  # id 19 = bank 1 index 3 -> ring 11, no echo -> max range
    assert scan.ranges_m[12] == 6.0  # 20 m clipped
    assert scan.ranges_m[0] == 6.0
    assert p.counters["unknown_sonar_ids"] == 1  # id 9: bank 0 has only 8
    assert scan.stamps_s[3] == 2.5 and scan.stamps_s[5] == -np.inf
    assert scan.max_range_m == 6.0
    assert p.handle(m.SonarReport(0, 0, ()).to_frame(), 2.6) == []  # LEN 8 reports carry nothing


def test_custom_bank_table() -> None:
    p = BaseProtocol(BaseConfig(sonar_banks=SonarBankTable((4, 4, 4, 4))))
    (scan,) = p.handle(m.SonarReport(0, 0, ((48 + 2, 2952),)).to_frame(), 0.0)
    assert isinstance(scan, SonarScan)
    assert scan.ranges_m[14] == pytest.approx(2.0)


def test_ir_banks() -> None:
    p = BaseProtocol(BaseConfig())
    blocks = (bytes(range(10, 23)), bytes(range(50, 63)))
    (ir,) = p.handle(m.IrReport(blocks).to_frame(), 1.0)
    assert isinstance(ir, IrScan)
    assert ir.values.tolist() == [*range(10, 18), *range(50, 58)]
    (ir,) = p.handle(m.IrReport((bytes([1] * 13),)).to_frame(), 1.1)  # one bank only: the rest kept
    assert isinstance(ir, IrScan)
    assert ir.values.tolist() == [1] * 8 + [*range(50, 58)]
    stray = Frame(6, 1, bytes([2]) + bytes(27))  # the Magellan stray extra byte
    assert p.handle(stray, 1.2) == [] and p.counters["bad_messages"] == 1


def test_bumpers_from_dio() -> None:
    p = BaseProtocol(BaseConfig())
    (b,) = p.handle(m.DioReport(0, 0x40, 0x0003).to_frame(), 0.0)
    assert isinstance(b, BumpState)
    assert b.panels == (True, False) and b.any and p.front_contact and not p.rear_contact
    (b,) = p.handle(m.DioReport(0, 0x41, 0xFF08).to_frame(), 0.1)  # only the low 4 bits count
    assert isinstance(b, BumpState)
    assert b.panels == (True, True) and p.bump_bits == [3, 8]
    (b,) = p.handle(m.DioReport(0, 0x40, 0x00F0).to_frame(), 0.2)
    assert isinstance(b, BumpState)
    assert b.panels == (False, True) and not p.front_contact
    assert p.handle(m.DioReport(0, 0x31, 1).to_frame(), 0.3) == []  # heading index: not an error
    assert p.handle(m.DioReport(0, 0x50, 1).to_frame(), 0.3) == []
    assert p.counters["unknown_dio"] == 1


def test_battery_volts_and_glitch() -> None:
    p = BaseProtocol(BaseConfig())
    (bat,) = p.handle(m.SysStatus(0, 1200, 1).to_frame(), 3.0)
    assert bat == BatteryReading(3.0, pytest.approx(13.2), True)  # type: ignore[arg-type]
    assert p.handle(m.SysStatus(0, 0, 0).to_frame(), 3.1) == []
    assert p.counters["voltage_glitches"] == 1
    assert p.battery is not None and p.battery.voltage_v == pytest.approx(13.2)
    assert p.brake_engaged is False


def test_unknown_frames_are_counted() -> None:
    p = BaseProtocol(BaseConfig())
    assert p.handle(Frame(2, 99, b""), 0.0) == []
    assert p.handle(m.BrakeSet().to_frame(), 0.0) == []  # host-direction message from the base
    assert p.counters["unknown_messages"] == 2


def test_config_errors_name_the_key() -> None:
    with pytest.raises(ConfigError, match="max_v_mps"):
        BaseConfig(max_v_mps=-1)
    with pytest.raises(ConfigError, match="write_gap_s"):
        BaseConfig(write_gap_s=0.2)
    with pytest.raises(ConfigError, match="reconnect_backoff_s"):
        BaseConfig(reconnect_backoff_s=(5.0, 1.0))
    with pytest.raises(ConfigError, match="command_timeout_s"):
        BaseConfig(command_timeout_s=math.nan)
    assert "sonar_max_range_m" in BaseConfig.field_names()
