"""Typed rFLEX messages: wire layouts from the spec, round trips, dispatch, and errors; model constants."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.errors import ConfigError, ProtocolError
from drivers.rflex import messages as m
from drivers.rflex.codec import Frame, FrameDecoder, Port, encode_frame
from drivers.rflex.model import B14R, B21R, BUMPER_BASE_ADDRESS, IrLayout, SonarBankTable, bumper_bearings_rad

u32 = st.integers(0, 2**32 - 1)
s32 = st.integers(-(2**31), 2**31 - 1)
u8 = st.integers(0, 255)
u16 = st.integers(0, 2**16 - 1)

messages_st = st.one_of(
    st.builds(m.SysStatusRequest),
    st.builds(m.SysStatus, u32, u32, u8, frame_id=u8),
    st.builds(m.AxisSetDir, st.integers(0, 1), u32, u32, u32, st.integers(0, 1)),
    st.builds(m.AxisSetPos, st.integers(0, 1), u32, u32, u32, u32),
    st.builds(m.SetDefaults),
    st.builds(m.BrakeSet),
    st.builds(m.BrakeRelease),
    st.builds(m.SystemReportRequest, u32, u32),
    st.builds(m.SystemReport, u32, u32, u8, s32, s32, s32, s32, frame_id=u8),
    st.builds(m.JoystickRequest),
    st.builds(m.SonarRun, u32, u32, u32, u8),
    st.builds(m.SonarReport, u32, u32, st.lists(st.tuples(u8, u16), max_size=40).map(tuple), frame_id=u8),
    st.builds(m.DioReportsRequest, u32),
    st.builds(m.DioReport, u32, u8, u16, frame_id=u8),
    st.builds(m.IrRun, st.tuples(u32, u32, u32, u32, u32), u8),
    st.builds(m.IrReport, st.lists(st.binary(min_size=13, max_size=13), max_size=4).map(tuple), frame_id=u8),
)


@given(messages_st)
def test_round_trip_through_the_wire(msg: m.Message) -> None:
    dec = FrameDecoder()
    (frame,) = dec.feed(encode_frame(msg.to_frame()))
    assert m.decode_message(frame) == msg
    assert type(msg).from_frame(frame) == msg


def test_worked_frames_from_messages() -> None:
    def hexof(msg: m.Message) -> str:
        return encode_frame(msg.to_frame()).hex(" ").upper()

    assert hexof(m.SysStatusRequest()) == "1B 02 01 00 01 00 00 1B 03"
    assert hexof(m.SystemReportRequest(100000, 3)) == "1B 02 02 00 22 08 00 01 86 A0 00 00 00 03 0C 1B 03"
    assert hexof(m.DioReportsRequest(100000)) == "1B 02 05 00 00 04 00 01 86 A0 26 1B 03"
    assert hexof(m.SetDefaults()) == "1B 02 02 00 0A 00 08 1B 03"
    assert hexof(m.BrakeSet()) == "1B 02 02 00 0B 00 09 1B 03"
    assert hexof(m.BrakeRelease()) == "1B 02 02 00 0C 00 0E 1B 03"
    assert hexof(m.SonarRun(30000, 0, 0, 2)) == "1B 02 04 04 00 0D 00 00 75 30 00 00 00 00 00 00 00 00 02 4A 1B 03"


def test_layouts_are_big_endian_with_spec_lengths() -> None:
    f = m.AxisSetDir(1, 0x01020304, 0x05060708, 35000, 1).to_frame()
    assert (f.port, f.opcode, f.id) == (Port.MOT, 7, 0)
    assert f.data == bytes([1, 1, 2, 3, 4, 5, 6, 7, 8]) + (35000).to_bytes(4, "big") + b"\x01"
    assert len(m.AxisSetPos(0, 1, 2, 3, 0).to_frame().data) == 17
    assert len(m.SysStatus(1, 2, 0).to_frame().data) == 9
    assert len(m.SystemReport(0, 0, 0, 0, 0, 0, 0).to_frame().data) == 25
    assert len(m.IrRun((0, 70, 10, 20, 150), 2).to_frame().data) == 21
    assert m.SonarRun(30000, 0, 0, 2).to_frame().id == 4


def test_system_report_is_signed() -> None:
    data = (7).to_bytes(4, "big") + (9).to_bytes(4, "big") + b"\x01" + bytes.fromhex("FFFFFFFE") + bytes(12)
    report = m.SystemReport.from_frame(Frame(Port.MOT, 33, data, id=3))
    assert (report.rv, report.timestamp, report.axis, report.position, report.frame_id) == (7, 9, 1, -2, 3)


def test_sonar_report_triplets() -> None:
    data = bytes(8) + bytes([16, 0x05, 0xC4]) + bytes([3, 0x7F, 0xFE])
    report = m.SonarReport.from_frame(Frame(Port.SONAR, 2, data))
    assert report.readings == ((16, 1476), (3, 0x7FFE))
    assert m.SonarReport.from_frame(Frame(Port.SONAR, 2, bytes(8))).readings == ()


def test_bad_lengths_raise_protocol_error() -> None:
    with pytest.raises(ProtocolError, match="SysStatus"):
        m.decode_message(Frame(Port.SYS, 1, bytes(5)))
    with pytest.raises(ProtocolError, match="8 \\+ 3k"):
        m.decode_message(Frame(Port.SONAR, 2, bytes(10)))
    with pytest.raises(ProtocolError, match="IrReport"):  # the Magellan stray extra byte
        m.decode_message(Frame(Port.IR, 1, bytes([2]) + bytes(27)))
    with pytest.raises(ProtocolError, match="LEN 3"):
        m.decode_message(Frame(Port.MOT, 33, bytes(3)))
    with pytest.raises(ProtocolError, match="port 2 opcode 33"):
        m.AxisSetDir.from_frame(Frame(Port.MOT, 33, bytes(14)))


def test_unknown_and_joystick_reply() -> None:
    odd = Frame(Port.MOT, 99, b"\x01")
    assert m.decode_message(odd) == m.UnknownMessage(odd)
    reply = Frame(Port.JSTK, 0, bytes(7))
    assert m.decode_message(reply) == m.UnknownMessage(reply)
    assert m.decode_message(Frame(Port.SYS, 1)) == m.SysStatusRequest()


def test_fields_that_do_not_fit_raise() -> None:
    with pytest.raises(ProtocolError, match="AxisSetDir"):
        m.AxisSetDir(0, -5, 0, 0, 0).to_frame()
    with pytest.raises(ProtocolError, match="5 params"):
        m.IrRun((1, 2), 2).to_frame()
    with pytest.raises(ProtocolError, match="bank 0"):
        m.IrReport((b"short",)).to_frame()


def test_model_units_match_the_spec_examples() -> None:
    assert B14R.to_counts(0, 0.3) == 25247
    assert B14R.to_counts(1, 0.5) == 37528  # the spec's 37527 truncates 37527.93
    assert B21R.to_counts(0, 1.0) == 103000
    assert B14R.from_counts(0, 84157.1) == pytest.approx(1.0)
    assert B14R.sonar_raw_to_m(1476) == pytest.approx(1.0)
    assert B14R.sonar_raw_to_m(0x7FFE) is None and B14R.sonar_raw_to_m(0x7FFF) is None
    assert B14R.sonar_m_to_raw(None) == 0x7FFE
    assert B14R.sonar_m_to_raw(100.0) == 0x7FFD
    assert B14R.volts(1200) == pytest.approx(13.2)
    assert B14R.volts(0) is None
    assert B14R.volts(B14R.volts_to_raw(12.5)) == pytest.approx(12.5)
    assert (B14R.torque(0), B14R.torque(1)) == (30000, 35000)
    with pytest.raises(ConfigError, match="trans_counts_per_m"):
        type(B14R)(trans_counts_per_m=0)


def test_sonar_bank_table() -> None:
    table = SonarBankTable()
    assert [table.id_to_ring(i) for i in range(8)] == list(range(8))
    assert [table.id_to_ring(16 + i) for i in range(8)] == list(range(8, 16))
    assert table.id_to_ring(8) is None and table.id_to_ring(24) is None and table.id_to_ring(40) is None
    assert all(table.id_to_ring(table.ring_to_id(r)) == r for r in range(16))
    odd = SonarBankTable((4, 6, 6))
    assert odd.id_to_ring(32 + 5) == 15 and odd.ring_to_id(4) == 16 and odd.id_to_ring(4) is None
    assert odd.ids_by_bank()[0] == (0, 1, 2, 3)
    with pytest.raises(ValueError, match="ring index"):
        table.ring_to_id(16)
    with pytest.raises(ConfigError, match="bank 1"):
        SonarBankTable((8, 17))
    with pytest.raises(ConfigError, match="hold 24"):
        SonarBankTable((8, 8, 8))


def test_ir_layout() -> None:
    layout = IrLayout()
    blocks = (bytes(range(13)), bytes(range(100, 113)))
    assert layout.ring_values(blocks) == [*range(8), *range(100, 108)]
    assert layout.ring_values(blocks[:1])[8:] == [None] * 8
    assert layout.bank_byte_to_ring(1, 3) == 11 and layout.bank_byte_to_ring(1, 8) is None
    assert layout.ring_values(layout.blocks_from_ring(list(range(16)))) == list(range(16))
    with pytest.raises(ConfigError, match="IR bank 0"):
        IrLayout((14, 2))


def test_bumper_layout() -> None:
    assert BUMPER_BASE_ADDRESS == 0x40
    assert bumper_bearings_rad(0, 0b0011) == pytest.approx((1.1780972, 0.3926991))
    assert bumper_bearings_rad(1, 0b1000) == pytest.approx((1.9634954,))
    assert bumper_bearings_rad(5, 0xF) == ()
