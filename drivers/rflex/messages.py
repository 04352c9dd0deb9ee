"""Typed rFLEX messages: one frozen dataclass per (port, opcode, direction) in ``../shared/specs/rflex.md``.

Every message has ``to_frame()`` and ``from_frame(frame)``; :func:`decode_message` picks the class from a
frame's (port, opcode, LEN). Values are in counts exactly as on the wire, big-endian; the signedness is the
spec's (SYSTEM_REPORT's position/velocity/acceleration/torque are signed 32-bit, everything else unsigned).
Axis 0 is translation, axis 1 rotation. ``frame_id`` is the frame's ID byte (hosts send 0, sonar commands
4, the base numbers its reports); it is an extension of the agreed fields, keyword-only and defaulted.

``from_frame`` raises :class:`drivers.errors.ProtocolError` when the frame is not that message (wrong port
or opcode, or a LEN the message cannot have); ``to_frame`` raises it when a field does not fit its wire type.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import ClassVar, Self, TypeAlias

from drivers.errors import ProtocolError
from drivers.rflex.codec import Frame, Port

AXIS_TRANSLATION = 0
AXIS_ROTATION = 1

SYS_STATUS = 1
MOT_AXIS_SET_DIR = 7
MOT_AXIS_SET_POS = 8
MOT_SET_DEFAULTS = 10
MOT_BRAKE_SET = 11
MOT_BRAKE_RELEASE = 12
MOT_SYSTEM_REPORT = 33
MOT_SYSTEM_REPORT_REQ = 34
JSTK_GET_STATE = 0
SONAR_RUN = 0
SONAR_REPORT = 2
DIO_REPORTS_REQ = 0
DIO_REPORT = 1
IR_RUN = 0
IR_REPORT = 1

SONAR_FRAME_ID = 4  # the spec: sonar commands carry ID 4
IR_BANK_BLOCK_LEN = 13


def _pack(fmt: struct.Struct, name: str, *values: int) -> bytes:
    try:
        return fmt.pack(*values)
    except struct.error as exc:
        raise ProtocolError(f"{name}: a field does not fit its wire type ({values!r}): {exc}") from exc


def _check_frame(cls: type, frame: Frame, port: int, opcode: int) -> None:
    if frame.port != port or frame.opcode != opcode:
        raise ProtocolError(
            f"{cls.__name__} needs port {port} opcode {opcode}, got port {frame.port} opcode {frame.opcode}"
        )


def _check_len(cls: type, frame: Frame, expected: int) -> None:
    if len(frame.data) != expected:
        raise ProtocolError(f"{cls.__name__} has {expected} data bytes, got {len(frame.data)}")


@dataclass(frozen=True, slots=True)
class _Empty:
    """A message without data."""

    PORT: ClassVar[int] = 0
    OPCODE: ClassVar[int] = 0
    frame_id: int = field(default=0, kw_only=True)

    def to_frame(self) -> Frame:
        return Frame(self.PORT, self.OPCODE, b"", self.frame_id)

    @classmethod
    def from_frame(cls, frame: Frame) -> Self:
        _check_frame(cls, frame, cls.PORT, cls.OPCODE)
        _check_len(cls, frame, 0)
        return cls(frame_id=frame.id)


@dataclass(frozen=True, slots=True)
class SysStatusRequest(_Empty):
    """Host asks for SYS_STATUS (port 1 opcode 1, no data)."""

    PORT: ClassVar[int] = Port.SYS
    OPCODE: ClassVar[int] = SYS_STATUS


@dataclass(frozen=True, slots=True)
class SysStatus:
    """Base's SYS_STATUS: ``timestamp`` u32, ``voltage_raw`` u32 (volts = raw/100 + offset; 0 is a glitch),
    ``brake`` u8 (non-zero = engaged)."""

    timestamp: int
    voltage_raw: int
    brake: int
    frame_id: int = field(default=0, kw_only=True)
    _FMT: ClassVar[struct.Struct] = struct.Struct(">IIB")

    def to_frame(self) -> Frame:
        data = _pack(self._FMT, "SysStatus", self.timestamp, self.voltage_raw, self.brake)
        return Frame(Port.SYS, SYS_STATUS, data, self.frame_id)

    @classmethod
    def from_frame(cls, frame: Frame) -> Self:
        _check_frame(cls, frame, Port.SYS, SYS_STATUS)
        _check_len(cls, frame, cls._FMT.size)
        return cls(*cls._FMT.unpack(frame.data), frame_id=frame.id)


@dataclass(frozen=True, slots=True)
class AxisSetDir:
    """Velocity command for one axis: ``velocity`` = |v| counts/s, ``acceleration`` counts/s², ``torque``,
    ``direction`` 1 if v >= 0 else 0 (all unsigned)."""

    axis: int
    velocity: int
    acceleration: int
    torque: int
    direction: int
    frame_id: int = field(default=0, kw_only=True)
    _FMT: ClassVar[struct.Struct] = struct.Struct(">BIIIB")

    def to_frame(self) -> Frame:
        data = _pack(
            self._FMT, "AxisSetDir", self.axis, self.velocity, self.acceleration, self.torque, self.direction
        )
        return Frame(Port.MOT, MOT_AXIS_SET_DIR, data, self.frame_id)

    @classmethod
    def from_frame(cls, frame: Frame) -> Self:
        _check_frame(cls, frame, Port.MOT, MOT_AXIS_SET_DIR)
        _check_len(cls, frame, cls._FMT.size)
        return cls(*cls._FMT.unpack(frame.data), frame_id=frame.id)

    @property
    def signed_velocity(self) -> int:
        """Velocity in counts/s with the direction applied."""
        return self.velocity if self.direction else -self.velocity


@dataclass(frozen=True, slots=True)
class AxisSetPos:
    """Position command for one axis (``position`` 0 zeroes the counter); all fields unsigned."""

    axis: int
    velocity: int
    acceleration: int
    torque: int
    position: int
    frame_id: int = field(default=0, kw_only=True)
    _FMT: ClassVar[struct.Struct] = struct.Struct(">BIIII")

    def to_frame(self) -> Frame:
        data = _pack(
            self._FMT, "AxisSetPos", self.axis, self.velocity, self.acceleration, self.torque, self.position
        )
        return Frame(Port.MOT, MOT_AXIS_SET_POS, data, self.frame_id)

    @classmethod
    def from_frame(cls, frame: Frame) -> Self:
        _check_frame(cls, frame, Port.MOT, MOT_AXIS_SET_POS)
        _check_len(cls, frame, cls._FMT.size)
        return cls(*cls._FMT.unpack(frame.data), frame_id=frame.id)


@dataclass(frozen=True, slots=True)
class SetDefaults(_Empty):
    """MOT_SET_DEFAULTS (port 2 opcode 10)."""

    PORT: ClassVar[int] = Port.MOT
    OPCODE: ClassVar[int] = MOT_SET_DEFAULTS


@dataclass(frozen=True, slots=True)
class BrakeSet(_Empty):
    """MOT_BRAKE_SET (port 2 opcode 11)."""

    PORT: ClassVar[int] = Port.MOT
    OPCODE: ClassVar[int] = MOT_BRAKE_SET


@dataclass(frozen=True, slots=True)
class BrakeRelease(_Empty):
    """MOT_BRAKE_RELEASE (port 2 opcode 12)."""

    PORT: ClassVar[int] = Port.MOT
    OPCODE: ClassVar[int] = MOT_BRAKE_RELEASE


@dataclass(frozen=True, slots=True)
class SystemReportRequest:
    """Turn motor reports on: ``period_us`` u32 (100000 = 10 Hz), ``axis_mask`` u32 (3 = both); 0/0 = off."""

    period_us: int
    axis_mask: int
    frame_id: int = field(default=0, kw_only=True)
    _FMT: ClassVar[struct.Struct] = struct.Struct(">II")

    def to_frame(self) -> Frame:
        data = _pack(self._FMT, "SystemReportRequest", self.period_us, self.axis_mask)
        return Frame(Port.MOT, MOT_SYSTEM_REPORT_REQ, data, self.frame_id)

    @classmethod
    def from_frame(cls, frame: Frame) -> Self:
        _check_frame(cls, frame, Port.MOT, MOT_SYSTEM_REPORT_REQ)
        _check_len(cls, frame, cls._FMT.size)
        return cls(*cls._FMT.unpack(frame.data), frame_id=frame.id)


@dataclass(frozen=True, slots=True)
class SystemReport:
    """Per-axis motor report: ``rv`` u32 (meaning unknown), ``timestamp`` u32, ``axis`` u8, then signed
    32-bit ``position`` (cumulative counter, wraps), ``velocity``, ``acceleration``, ``torque``."""

    rv: int
    timestamp: int
    axis: int
    position: int
    velocity: int
    acceleration: int
    torque: int
    frame_id: int = field(default=0, kw_only=True)
    _FMT: ClassVar[struct.Struct] = struct.Struct(">IIBiiii")

    def to_frame(self) -> Frame:
        data = _pack(
            self._FMT,
            "SystemReport",
            self.rv,
            self.timestamp,
            self.axis,
            self.position,
            self.velocity,
            self.acceleration,
            self.torque,
        )
        return Frame(Port.MOT, MOT_SYSTEM_REPORT, data, self.frame_id)

    @classmethod
    def from_frame(cls, frame: Frame) -> Self:
        _check_frame(cls, frame, Port.MOT, MOT_SYSTEM_REPORT)
        _check_len(cls, frame, cls._FMT.size)
        return cls(*cls._FMT.unpack(frame.data), frame_id=frame.id)


@dataclass(frozen=True, slots=True)
class JoystickRequest(_Empty):
    """JSTK GET_STATE request (port 3 opcode 0, no data). The reply's layout is not confirmed, so a reply
    decodes as :class:`UnknownMessage`."""

    PORT: ClassVar[int] = Port.JSTK
    OPCODE: ClassVar[int] = JSTK_GET_STATE


@dataclass(frozen=True, slots=True)
class SonarRun:
    """SONAR_RUN (ID 4): ``echo_delay_us`` (30000), ``ping_delay_us``, ``set_delay_us`` u32, ``mode`` u8
    (2 on, 0 off)."""

    echo_delay_us: int
    ping_delay_us: int
    set_delay_us: int
    mode: int
    frame_id: int = field(default=SONAR_FRAME_ID, kw_only=True)
    _FMT: ClassVar[struct.Struct] = struct.Struct(">IIIB")

    def to_frame(self) -> Frame:
        data = _pack(self._FMT, "SonarRun", self.echo_delay_us, self.ping_delay_us, self.set_delay_us, self.mode)
        return Frame(Port.SONAR, SONAR_RUN, data, self.frame_id)

    @classmethod
    def from_frame(cls, frame: Frame) -> Self:
        _check_frame(cls, frame, Port.SONAR, SONAR_RUN)
        _check_len(cls, frame, cls._FMT.size)
        return cls(*cls._FMT.unpack(frame.data), frame_id=frame.id)


@dataclass(frozen=True, slots=True)
class SonarReport:
    """SONAR_REPORT: ``retval`` u32, ``timestamp`` u32, then ``readings`` = (sonar_id u8, raw range u16)
    pairs; zero readings (LEN 8) is legal. Raw 0x7FFE / 0x7FFF mean no echo."""

    retval: int
    timestamp: int
    readings: tuple[tuple[int, int], ...] = ()
    frame_id: int = field(default=0, kw_only=True)
    _HEAD: ClassVar[struct.Struct] = struct.Struct(">II")
    _READING: ClassVar[struct.Struct] = struct.Struct(">BH")

    def to_frame(self) -> Frame:
        parts = [_pack(self._HEAD, "SonarReport", self.retval, self.timestamp)]
        parts.extend(_pack(self._READING, "SonarReport reading", sid, raw) for sid, raw in self.readings)
        return Frame(Port.SONAR, SONAR_REPORT, b"".join(parts), self.frame_id)

    @classmethod
    def from_frame(cls, frame: Frame) -> Self:
        _check_frame(cls, frame, Port.SONAR, SONAR_REPORT)
        n = len(frame.data)
        if n < 8 or (n - 8) % 3:
            raise ProtocolError(f"SonarReport has 8 + 3k data bytes, got {n}")
        retval, timestamp = cls._HEAD.unpack_from(frame.data, 0)
        readings = tuple(cls._READING.iter_unpack(frame.data[8:]))
        return cls(retval, timestamp, readings, frame_id=frame.id)


@dataclass(frozen=True, slots=True)
class DioReportsRequest:
    """DIO_REPORTS_REQ: ``period_us`` u32 (100000; a hold-off between reports; 0 = off)."""

    period_us: int
    frame_id: int = field(default=0, kw_only=True)
    _FMT: ClassVar[struct.Struct] = struct.Struct(">I")

    def to_frame(self) -> Frame:
        return Frame(Port.DIO, DIO_REPORTS_REQ, _pack(self._FMT, "DioReportsRequest", self.period_us), self.frame_id)

    @classmethod
    def from_frame(cls, frame: Frame) -> Self:
        _check_frame(cls, frame, Port.DIO, DIO_REPORTS_REQ)
        _check_len(cls, frame, cls._FMT.size)
        return cls(*cls._FMT.unpack(frame.data), frame_id=frame.id)


@dataclass(frozen=True, slots=True)
class DioReport:
    """DIO_REPORT on change: ``timestamp`` u32, ``address`` u8 (0x40 + n = bumper panel n), ``data`` u16."""

    timestamp: int
    address: int
    data: int
    frame_id: int = field(default=0, kw_only=True)
    _FMT: ClassVar[struct.Struct] = struct.Struct(">IBH")

    def to_frame(self) -> Frame:
        data = _pack(self._FMT, "DioReport", self.timestamp, self.address, self.data)
        return Frame(Port.DIO, DIO_REPORT, data, self.frame_id)

    @classmethod
    def from_frame(cls, frame: Frame) -> Self:
        _check_frame(cls, frame, Port.DIO, DIO_REPORT)
        _check_len(cls, frame, cls._FMT.size)
        return cls(*cls._FMT.unpack(frame.data), frame_id=frame.id)


@dataclass(frozen=True, slots=True)
class IrRun:
    """IR_RUN: five u32 ``params`` and a u8 ``mode`` (meaning unknown; "on" = (0, 70, 10, 20, 150), 2)."""

    params: tuple[int, ...]
    mode: int
    frame_id: int = field(default=0, kw_only=True)
    _FMT: ClassVar[struct.Struct] = struct.Struct(">IIIIIB")

    def to_frame(self) -> Frame:
        if len(self.params) != 5:
            raise ProtocolError(f"IrRun needs 5 params, got {len(self.params)}")
        return Frame(Port.IR, IR_RUN, _pack(self._FMT, "IrRun", *self.params, self.mode), self.frame_id)

    @classmethod
    def from_frame(cls, frame: Frame) -> Self:
        _check_frame(cls, frame, Port.IR, IR_RUN)
        _check_len(cls, frame, cls._FMT.size)
        *params, mode = cls._FMT.unpack(frame.data)
        return cls(tuple(params), mode, frame_id=frame.id)


@dataclass(frozen=True, slots=True)
class IrReport:
    """IR_REPORT: DATA byte 0 = number of banks, then one 13-byte block of u8 readings per bank."""

    banks: tuple[bytes, ...]
    frame_id: int = field(default=0, kw_only=True)

    def to_frame(self) -> Frame:
        for k, block in enumerate(self.banks):
            if len(block) != IR_BANK_BLOCK_LEN:
                raise ProtocolError(f"IrReport bank {k} has {len(block)} bytes, needs {IR_BANK_BLOCK_LEN}")
        if len(self.banks) > 19:  # 1 + 13 * 19 = 248 <= 255
            raise ProtocolError(f"IrReport: {len(self.banks)} banks do not fit one frame")
        return Frame(Port.IR, IR_REPORT, bytes((len(self.banks),)) + b"".join(self.banks), self.frame_id)

    @classmethod
    def from_frame(cls, frame: Frame) -> Self:
        _check_frame(cls, frame, Port.IR, IR_REPORT)
        data = frame.data
        if not data:
            raise ProtocolError("IrReport has no data (needs the bank count)")
        nbanks = data[0]
        _check_len(cls, frame, 1 + IR_BANK_BLOCK_LEN * nbanks)
        blocks = tuple(data[1 + IR_BANK_BLOCK_LEN * k : 1 + IR_BANK_BLOCK_LEN * (k + 1)] for k in range(nbanks))
        return cls(blocks, frame_id=frame.id)


@dataclass(frozen=True, slots=True)
class UnknownMessage:
    """A well-formed frame whose (port, opcode, LEN) no message class claims."""

    frame: Frame

    def to_frame(self) -> Frame:
        return self.frame

    @classmethod
    def from_frame(cls, frame: Frame) -> Self:
        return cls(frame)


Message: TypeAlias = (
    SysStatusRequest
    | SysStatus
    | AxisSetDir
    | AxisSetPos
    | SetDefaults
    | BrakeSet
    | BrakeRelease
    | SystemReportRequest
    | SystemReport
    | JoystickRequest
    | SonarRun
    | SonarReport
    | DioReportsRequest
    | DioReport
    | IrRun
    | IrReport
    | UnknownMessage
)

# (port, opcode) -> [(data length or None for "variable", class)]. Both directions share ports and
# opcodes (SYS_STATUS request and reply), so LEN tells them apart.
_Decoder: TypeAlias = "type[Message]"
_TABLE: dict[tuple[int, int], tuple[tuple[int | None, _Decoder], ...]] = {
    (Port.SYS, SYS_STATUS): ((0, SysStatusRequest), (9, SysStatus)),
    (Port.MOT, MOT_AXIS_SET_DIR): ((14, AxisSetDir),),
    (Port.MOT, MOT_AXIS_SET_POS): ((17, AxisSetPos),),
    (Port.MOT, MOT_SET_DEFAULTS): ((0, SetDefaults),),
    (Port.MOT, MOT_BRAKE_SET): ((0, BrakeSet),),
    (Port.MOT, MOT_BRAKE_RELEASE): ((0, BrakeRelease),),
    (Port.MOT, MOT_SYSTEM_REPORT_REQ): ((8, SystemReportRequest),),
    (Port.MOT, MOT_SYSTEM_REPORT): ((25, SystemReport),),
    (Port.JSTK, JSTK_GET_STATE): ((0, JoystickRequest),),
    (Port.SONAR, SONAR_RUN): ((13, SonarRun),),
    (Port.SONAR, SONAR_REPORT): ((None, SonarReport),),
    (Port.DIO, DIO_REPORTS_REQ): ((4, DioReportsRequest),),
    (Port.DIO, DIO_REPORT): ((7, DioReport),),
    (Port.IR, IR_RUN): ((21, IrRun),),
    (Port.IR, IR_REPORT): ((None, IrReport),),
}


def decode_message(frame: Frame) -> Message:
    """The typed message in ``frame``.

    Returns :class:`UnknownMessage` for a (port, opcode) the spec does not list, and for a JSTK reply.
    Raises :class:`ProtocolError` for a listed (port, opcode) whose LEN fits none of its messages (for
    example the Magellan IR packet with a stray extra byte), so callers can drop and count it.
    """
    candidates = _TABLE.get((frame.port, frame.opcode))
    if candidates is None:
        return UnknownMessage(frame)
    n = len(frame.data)
    for length, cls in candidates:
        if length is None or length == n:
            return cls.from_frame(frame)
    if frame.port == Port.JSTK:
        return UnknownMessage(frame)  # the reply's layout is unconfirmed
    expected = " or ".join(f"{length} for {cls.__name__}" for length, cls in candidates)
    raise ProtocolError(f"port {frame.port} opcode {frame.opcode}: LEN {n} fits no message (expected {expected})")
