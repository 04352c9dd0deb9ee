"""Emulation of the rFLEX firmware of a B14r base, sans-IO: bytes in, bytes out, driven by simulated time.

What it emulates (``../shared/specs/rflex.md``, "What a faithful firmware simulator emulates"):

* **Framing.** Every frame it sends is stuffed and carries a running ID number (one counter for all
  frames the base sends, modulo 256; replies may echo the request's ID instead, ``reply_echo_id``).
  Host input goes through the shared :class:`~drivers.rflex.codec.FrameDecoder`, so stuffed and raw
  (unstuffed) host frames are both accepted, as long as a raw frame holds no ``1B``; bad frames and
  messages with an impossible LEN are dropped silently (counted in :attr:`Firmware.stats`).
* **A small input buffer.** Host bytes enter a FIFO of ``rx_buffer_bytes`` that the firmware drains at
  ``rx_rate_bytes_per_s``; bytes that do not fit are lost, so commands written back-to-back get lost
  (or mangled into bad frames) like on the real base. A host pacing ~10 ms between frames loses nothing.
* **Motion.** AXIS_SET_DIR sets one axis' signed velocity target (counts/s → SI through
  :class:`~drivers.rflex.model.ModelConstants`) and acceleration (0 = the default acceleration).
  AXIS_SET_POS sets the axis' position counter to ``position`` (the spec: "position 0 zeroes the
  counter") and commands the axis to stop at the given acceleration (the firmware's position-move
  semantics are undocumented). SET_DEFAULTS stops both axes and restores the default acceleration.
  The robot starts **braked**; BRAKE_RELEASE / BRAKE_SET release and engage it (BRAKE_SET also zeroes
  the targets). The torque field is stored and reported but does not limit motion (its meaning is
  unconfirmed).
* **Motion failsafe.** An axis that has had no motion command (SET_DIR / SET_POS) for ``failsafe_s``
  decelerates to zero at its last acceleration.
* **Motor reports.** After SYSTEM_REPORT_REQ(period, mask) one SYSTEM_REPORT per axis in the mask every
  period: ``position`` on a wrapping 32-bit counter (started at a random offset near 2^31 so the host's
  wrap-around differencing is exercised within a metre of travel), measured velocity (counts/s),
  acceleration over the last period (counts/s²), and a torque that follows the acceleration
  (``rv`` = 0: meaning unknown). 0/0 turns them off.
* **SYS_STATUS** replies: timestamp, voltage_raw from the battery (volts = raw/100 + offset), brake.
* **Sonar.** SONAR_RUN mode ≠ 0 fires *sets* in turn: every ``echo_delay + ping_delay`` one sonar of each
  bank (ids from :class:`~drivers.rflex.model.SonarBankTable`, set s fires index s of every bank that
  has it), then ``set_delay`` after the last set of a cycle. Each set is one SONAR_REPORT with
  ``(id, raw)`` triplets, raw = metres × 1476 or 0x7FFE for no echo. Default banks (8, 8): ids i and
  16 + i fire together (opposite sides of the ring), the full ring every 8 × 30 ms = 240 ms.
* **DIO.** After DIO_REPORTS_REQ(period ≠ 0) a DIO_REPORT at address 0x40 + panel whenever a bumper
  panel's contact bits change (press and release), at most one per panel per ``period`` (the hold-off;
  a change during the hold-off is reported when it ends, if it still holds).
* **IR.** IR_RUN with any non-zero field turns IR on: an IR_REPORT every ``ir_period_s`` (~10 Hz) with
  one 13-byte block per bank (:class:`~drivers.rflex.model.IrLayout`). All zeros turns it off.
* **Faults** from :class:`~drivers.sim.faults.FaultConfig`: corrupted / dropped output bytes, garbage
  bursts, odometry glitches, voltage-0 replies, a stray IR byte, empty sonar reports, mangled input,
  and link drops (silence both ways; the firmware keeps running, so its failsafe stops the robot).

Timestamps in reports are firmware milliseconds (u32, wrapping). Time comes only from :meth:`advance`;
nothing here blocks, sleeps or does I/O.
"""

from __future__ import annotations

import logging
import math
import random
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt

from drivers.errors import ConfigError, ProtocolError
from drivers.rflex.codec import Frame, FrameDecoder, encode_frame
from drivers.rflex.messages import (
    AxisSetDir,
    AxisSetPos,
    BrakeRelease,
    BrakeSet,
    DioReport,
    DioReportsRequest,
    IrReport,
    IrRun,
    SetDefaults,
    SonarReport,
    SonarRun,
    SysStatus,
    SysStatusRequest,
    SystemReport,
    SystemReportRequest,
    decode_message,
)
from drivers.rflex.model import B14R, BUMPER_BASE_ADDRESS, IrLayout, ModelConstants, SonarBankTable
from drivers.sim.faults import FaultConfig, FaultInjector

_log = logging.getLogger(__name__)

_U32 = 1 << 32
_S32 = 1 << 31
_N_AXES = 2
# Several reports of one kind can fall due in one long step; cap the catch-up so a huge dt cannot stall.
_MAX_EVENTS_PER_STEP = 64
_NEVER_US = 1 << 62  # "no event scheduled" on the integer microsecond time line


class RobotLike(Protocol):
    """What the firmware needs of the simulated robot (:class:`drivers.sim.robot.SimRobot` has it)."""

    brake: bool

    @property
    def encoder_translation_m(self) -> float: ...

    @property
    def encoder_rotation_rad(self) -> float: ...

    @property
    def measured_velocity(self) -> tuple[float, float]: ...

    @property
    def battery_v(self) -> float: ...

    def set_axis_target(self, axis: int, velocity: float, acceleration: float) -> None: ...

    def step(self, dt_s: float) -> None: ...

    def fire_sonar(self, ring_index: int) -> float | None: ...

    def ir_values(self) -> npt.NDArray[np.uint8]: ...

    def bumper_panels(self) -> tuple[int, ...]: ...


@dataclass(frozen=True)
class FirmwareConfig:
    """Settings of the emulated firmware (the undocumented ones are guesses, kept configurable).

    Raises :class:`ConfigError` naming the field when a value is out of range.
    """

    model: ModelConstants = B14R
    sonar_banks: SonarBankTable = field(default_factory=SonarBankTable)
    ir_layout: IrLayout = field(default_factory=IrLayout)
    failsafe_s: float = 0.5
    rx_buffer_bytes: int = 64
    rx_rate_bytes_per_s: float = 4000.0
    counter_start: tuple[int, int] | None = None  # per-axis u32 start of the position counters; None = random
    default_accel_mps2: float = 0.5
    default_accel_radps2: float = 1.5
    ir_period_s: float = 0.1
    reply_echo_id: bool = False

    def __post_init__(self) -> None:
        positive = ("failsafe_s", "rx_rate_bytes_per_s", "default_accel_mps2", "default_accel_radps2", "ir_period_s")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"firmware {name} must be a positive number, got {value!r}")
        if self.rx_buffer_bytes < 1:
            raise ConfigError(f"firmware rx_buffer_bytes must be >= 1, got {self.rx_buffer_bytes}")


def _to_s32(value: int) -> int:
    return ((value + _S32) % _U32) - _S32


class Firmware:
    """The base's firmware around a simulated robot. See the module docstring for the behaviour.

    ``receive`` queues host bytes (they take effect during the following :meth:`advance` calls),
    ``advance(dt_s)`` runs the firmware and the robot's physics for ``dt_s`` simulated seconds and emits
    the reports that fall due, and ``take_output`` / ``take_chunks`` hand the emitted bytes over.
    """

    def __init__(
        self,
        robot: RobotLike,
        *,
        faults: FaultConfig | None = None,
        seed: int = 0,
        config: FirmwareConfig | None = None,
    ) -> None:
        self.robot = robot
        self.config = cfg = config if config is not None else FirmwareConfig()
        self._model = cfg.model
        rng = random.Random(seed)
        self._faults = FaultInjector(faults, seed=rng.getrandbits(32)) if faults is not None else None
        self._mangle_out = faults is not None and faults.any_output_byte_faults
        # Integer microseconds: periods of 30 ms / 100 ms land exactly on 5 ms steps, with no float drift.
        self._t_us = 0
        self._failsafe_us = round(cfg.failsafe_s * 1e6)
        self._ir_period_us = round(cfg.ir_period_s * 1e6)
        self._seq = 0
        self._decoder = FrameDecoder()
        self._rx = bytearray()
        self._rx_budget = 0.0
        self._out = bytearray()
        self.stats: dict[str, int] = {
            "frames_in": 0, "bad_in": 0, "unknown_in": 0, "rx_overflow_bytes": 0, "frames_out": 0,
            "failsafe_stops": 0, "odom_glitches": 0, "link_dropped_bytes": 0,
        }
        # Motion state per axis, in counts (as the firmware holds it).
        self._cpu = (self._model.trans_counts_per_m, self._model.rot_counts_per_rad)
        self._default_accel = (
            self._model.to_counts(0, cfg.default_accel_mps2), self._model.to_counts(1, cfg.default_accel_radps2)
        )
        self._target = [0, 0]
        self._accel = list(self._default_accel)
        self._torque = [self._model.trans_torque, self._model.rot_torque]
        self._last_motion_us = [0, 0]
        self._failsafe_armed = [True, True]
        if cfg.counter_start is not None:
            start = cfg.counter_start
        else:
            # Near 2^31, where the signed 32-bit report wraps: within ~0.8 m / ~0.9 rad either way.
            start = (_S32 + rng.randint(-(1 << 16), 1 << 16), _S32 + rng.randint(-(1 << 16), 1 << 16))
        self._counter_base = [start[0] - self._encoder_counts(0), start[1] - self._encoder_counts(1)]
        # Motor reports.
        self._report_period_us = 0
        self._report_mask = 0
        self._next_report_us = _NEVER_US
        self._last_report_v = [0, 0]
        self._last_report_us = 0
        # Sonar.
        self._sonar_ids = cfg.sonar_banks.ids_by_bank()
        self._sonar_rings = tuple(
            tuple(r for r in (cfg.sonar_banks.id_to_ring(i) for i in ids) if r is not None) for ids in self._sonar_ids
        )
        self._n_sets = max((len(ids) for ids in self._sonar_ids), default=0)
        self._sonar_interval_us = 30_000
        self._sonar_set_delay_us = 0
        self._sonar_set = 0
        self._next_sonar_us = _NEVER_US
        # DIO.
        self._dio_holdoff_us = 0
        self._dio_on = False
        self._dio_reported: list[int] = []
        self._dio_next_ok_us: list[int] = []
        self._dio_last_seen: tuple[int, ...] = ()
        self._dio_pending = False
        # IR.
        self._next_ir_us = _NEVER_US
        robot.brake = True
        for axis in range(_N_AXES):
            robot.set_axis_target(axis, 0.0, self._accel[axis] / self._cpu[axis])

    # ----------------------------------------------------------------- public API

    @property
    def time_s(self) -> float:
        """Simulated seconds since the firmware started."""
        return self._t_us / 1e6

    @property
    def faults(self) -> FaultConfig | None:
        """The fault configuration in force (None = a perfect link)."""
        return self._faults.config if self._faults is not None else None

    def link_up(self) -> bool:
        """Whether the link carries bytes now (False during a configured link drop)."""
        return self._faults is None or self._faults.link_up(self.time_s)

    def receive(self, data: bytes) -> None:
        """Bytes from the host arriving now. Lost while the link is down or when the input buffer is full."""
        if not data:
            return
        if self._faults is not None:
            if not self._faults.link_up(self.time_s):
                self.stats["link_dropped_bytes"] += len(data)
                return
            data = self._faults.mangle_input(data)
        room = self.config.rx_buffer_bytes - len(self._rx)
        if len(data) > room:
            self.stats["rx_overflow_bytes"] += len(data) - max(room, 0)
            data = data[: max(room, 0)]
        self._rx += data

    def advance(self, dt_s: float) -> None:
        """Run ``dt_s`` simulated seconds: drain input, apply commands, step the robot, emit due reports."""
        if dt_s < 0:
            raise ValueError(f"dt_s must be >= 0, got {dt_s!r}")
        if self._rx:
            self._drain(dt_s)
        t = self._t_us + round(dt_s * 1e6)
        self._t_us = t
        fs = self._failsafe_us
        for axis in (0, 1):
            if self._failsafe_armed[axis] and t - self._last_motion_us[axis] > fs:
                self._failsafe(axis)
        self.robot.step(dt_s)
        if t >= self._next_report_us:
            self._motor_reports(t)
        if t >= self._next_sonar_us:
            self._sonar_sets(t)
        if self._dio_on:
            self._dio(t)
        if t >= self._next_ir_us:
            self._ir_reports(t)

    def take_output(self) -> bytes:
        """All bytes emitted since the last call (possibly empty)."""
        out = bytes(self._out)
        self._out.clear()
        return out

    def take_chunks(self) -> list[bytes]:
        """Like :meth:`take_output`, cut into the chunks the host's reads return (random sizes when the
        ``split`` fault is on, else one chunk); empty list when there is nothing."""
        out = self.take_output()
        if not out:
            return []
        if self._faults is None:
            return [out]
        return self._faults.split(out)

    def position_counter(self, axis: int) -> int:
        """The axis' position counter as the next report would show it (signed 32-bit, wrapped)."""
        return _to_s32(self._counter_base[axis] + self._encoder_counts(axis))

    @property
    def decoder_stats(self) -> dict[str, int]:
        """The input decoder's counters (frames_ok, bad_checksum, ...)."""
        s = self._decoder.stats
        return {
            "frames_ok": s.frames_ok, "bad_checksum": s.bad_checksum, "bad_length": s.bad_length,
            "missing_end": s.missing_end, "bytes_discarded": s.bytes_discarded,
        }

    # ----------------------------------------------------------------- input

    def _drain(self, dt_s: float) -> None:
        self._rx_budget += dt_s * self.config.rx_rate_bytes_per_s
        n = min(len(self._rx), int(self._rx_budget))
        if n <= 0:
            return
        chunk = bytes(self._rx[:n])
        del self._rx[:n]
        # The budget does not accumulate while the buffer is empty: a burst after a quiet spell must not
        # drain instantly.
        self._rx_budget = self._rx_budget - n if self._rx else 0.0
        before_bad = self._decoder.stats.bad_frames
        for frame in self._decoder.feed(chunk):
            self._handle(frame)
        self.stats["bad_in"] += self._decoder.stats.bad_frames - before_bad

    def _handle(self, frame: Frame) -> None:
        try:
            msg = decode_message(frame)
        except ProtocolError:
            self.stats["bad_in"] += 1
            return
        self.stats["frames_in"] += 1
        if isinstance(msg, AxisSetDir):
            self._motion(msg.axis, msg.signed_velocity, msg.acceleration, msg.torque)
        elif isinstance(msg, AxisSetPos):
            if msg.axis in (0, 1):
                self._counter_base[msg.axis] = msg.position - self._encoder_counts(msg.axis)
            self._motion(msg.axis, 0, msg.acceleration, msg.torque)
        elif isinstance(msg, SystemReportRequest):
            self._set_reports(msg)
        elif isinstance(msg, SysStatusRequest):
            self._sys_status(frame.id)
        elif isinstance(msg, SonarRun):
            self._set_sonar(msg)
        elif isinstance(msg, DioReportsRequest):
            self._set_dio(msg.period_us)
        elif isinstance(msg, IrRun):
            on = msg.mode != 0 or any(msg.params)
            self._next_ir_us = self._t_us + self._ir_period_us if on else _NEVER_US
        elif isinstance(msg, BrakeRelease):
            self.robot.brake = False
        elif isinstance(msg, BrakeSet):
            self.robot.brake = True
            for axis in (0, 1):
                self._target[axis] = 0
                self.robot.set_axis_target(axis, 0.0, self._accel[axis] / self._cpu[axis])
        elif isinstance(msg, SetDefaults):
            self._accel = list(self._default_accel)
            self._torque = [self._model.trans_torque, self._model.rot_torque]
            for axis in (0, 1):
                self._target[axis] = 0
                self.robot.set_axis_target(axis, 0.0, self._accel[axis] / self._cpu[axis])
        else:
            # Joystick requests and anything else this base does not answer.
            self.stats["unknown_in"] += 1

    def _motion(self, axis: int, velocity: int, acceleration: int, torque: int) -> None:
        if axis not in (0, 1):
            self.stats["unknown_in"] += 1
            return
        accel = acceleration if acceleration > 0 else self._default_accel[axis]
        self._target[axis] = velocity
        self._accel[axis] = accel
        self._torque[axis] = torque
        self._last_motion_us[axis] = self._t_us
        self._failsafe_armed[axis] = True
        cpu = self._cpu[axis]
        self.robot.set_axis_target(axis, velocity / cpu, accel / cpu)

    def _failsafe(self, axis: int) -> None:
        self._failsafe_armed[axis] = False
        if self._target[axis] != 0:
            self.stats["failsafe_stops"] += 1
            _log.debug("failsafe: axis %d had no motion command for %.3f s, stopping", axis, self.config.failsafe_s)
        self._target[axis] = 0
        self.robot.set_axis_target(axis, 0.0, self._accel[axis] / self._cpu[axis])

    def _set_reports(self, msg: SystemReportRequest) -> None:
        if msg.period_us == 0 or msg.axis_mask == 0:
            self._report_period_us = 0
            self._report_mask = 0
            self._next_report_us = _NEVER_US
            return
        self._report_period_us = max(msg.period_us, 1000)
        self._report_mask = msg.axis_mask & 0b11
        self._next_report_us = self._t_us + self._report_period_us
        self._last_report_us = self._t_us
        mv = self.robot.measured_velocity
        self._last_report_v = [round(mv[0] * self._cpu[0]), round(mv[1] * self._cpu[1])]

    def _set_sonar(self, msg: SonarRun) -> None:
        if msg.mode == 0:
            self._next_sonar_us = _NEVER_US
            return
        self._sonar_interval_us = max(msg.echo_delay_us + msg.ping_delay_us, 1000)
        self._sonar_set_delay_us = msg.set_delay_us
        self._sonar_set = 0
        self._next_sonar_us = self._t_us + self._sonar_interval_us

    def _set_dio(self, period_us: int) -> None:
        self._dio_on = period_us != 0
        self._dio_holdoff_us = period_us
        if self._dio_on and not self._dio_reported:
            n = len(self.robot.bumper_panels())
            self._dio_reported = [0] * n
            self._dio_next_ok_us = [0] * n
            self._dio_last_seen = (0,) * n

    # ----------------------------------------------------------------- output

    def _next_id(self) -> int:
        self._seq = (self._seq + 1) & 0xFF
        return self._seq

    @staticmethod
    def _timestamp(t_us: int) -> int:
        return (t_us // 1000) % _U32

    def _emit(self, frame: Frame) -> None:
        data = encode_frame(frame)
        if self._faults is not None:
            if not self._faults.link_up(self.time_s):
                self.stats["link_dropped_bytes"] += len(data)
                return
            if self._mangle_out:
                data = self._faults.mangle_output(data)
        self._out += data
        self.stats["frames_out"] += 1

    def _encoder_counts(self, axis: int) -> int:
        enc = self.robot.encoder_translation_m if axis == 0 else self.robot.encoder_rotation_rad
        return round(enc * self._cpu[axis])

    def _sys_status(self, request_id: int) -> None:
        raw = self._model.volts_to_raw(self.robot.battery_v)
        if self._faults is not None and self._faults.chance(self._faults.config.voltage_glitch_p):
            raw = 0
        fid = request_id if self.config.reply_echo_id else self._next_id()
        msg = SysStatus(self._timestamp(self._t_us), max(0, min(raw, _U32 - 1)), int(self.robot.brake), frame_id=fid)
        self._emit(msg.to_frame())

    def _motor_reports(self, t: int) -> None:
        n = 0
        while t >= self._next_report_us and n < _MAX_EVENTS_PER_STEP:
            self._next_report_us += self._report_period_us
            n += 1
        if n == _MAX_EVENTS_PER_STEP:
            self._next_report_us = t + self._report_period_us
        # One burst per due period is enough: several due at once (a long step) would repeat the same state.
        stamp = self._timestamp(t)
        mv = self.robot.measured_velocity
        span = (t - self._last_report_us) / 1e6
        self._last_report_us = t
        for axis in (0, 1):
            cpu = self._cpu[axis]
            v = round(mv[axis] * cpu)
            a = round((v - self._last_report_v[axis]) / span) if span > 0 else 0
            self._last_report_v[axis] = v
            if not self._report_mask >> axis & 1:
                continue
            position = self._counter_base[axis] + self._encoder_counts(axis)
            if self._faults is not None:
                jump = self._faults.odometry_glitch()
                if jump:
                    self.stats["odom_glitches"] += 1
                    position += jump
            cmd_a = self._accel[axis]
            torque = round(self._torque[axis] * max(-1.0, min(1.0, a / cmd_a))) if cmd_a > 0 else 0
            report = SystemReport(
                0, stamp, axis, _to_s32(position), _to_s32(v), _to_s32(a), _to_s32(torque), frame_id=self._next_id()
            )
            self._emit(report.to_frame())

    def _sonar_sets(self, t: int) -> None:
        n = 0
        while t >= self._next_sonar_us and n < _MAX_EVENTS_PER_STEP:
            self._fire_set(t)
            n += 1
            self._sonar_set += 1
            self._next_sonar_us += self._sonar_interval_us
            if self._sonar_set >= self._n_sets:
                self._sonar_set = 0
                self._next_sonar_us += self._sonar_set_delay_us
        if n == _MAX_EVENTS_PER_STEP:
            self._next_sonar_us = t + self._sonar_interval_us

    def _fire_set(self, t: int) -> None:
        s = self._sonar_set
        readings: list[tuple[int, int]] = []
        model = self._model
        for ids, rings in zip(self._sonar_ids, self._sonar_rings, strict=True):
            if s < len(rings):
                readings.append((ids[s], model.sonar_m_to_raw(self.robot.fire_sonar(rings[s]))))
        if self._faults is not None and self._faults.chance(self._faults.config.sonar_empty_p):
            readings = []
        self._emit(SonarReport(0, self._timestamp(t), tuple(readings), frame_id=self._next_id()).to_frame())

    def _dio(self, t: int) -> None:
        panels = self.robot.bumper_panels()
        if panels == self._dio_last_seen and not self._dio_pending:
            return
        self._dio_last_seen = panels
        pending = False
        for p, bits in enumerate(panels[: len(self._dio_reported)]):
            if bits == self._dio_reported[p]:
                continue
            if t < self._dio_next_ok_us[p]:
                pending = True  # report it when the hold-off ends, if it still holds
                continue
            self._dio_reported[p] = bits
            self._dio_next_ok_us[p] = t + self._dio_holdoff_us
            msg = DioReport(self._timestamp(t), BUMPER_BASE_ADDRESS + p, bits & 0xFFFF, frame_id=self._next_id())
            self._emit(msg.to_frame())
        self._dio_pending = pending

    def _ir_reports(self, t: int) -> None:
        period = self._ir_period_us
        self._next_ir_us += period
        if self._next_ir_us <= t:  # a step longer than the period: one report, then back on the grid
            self._next_ir_us = t + period
        values = self.robot.ir_values()
        layout = self.config.ir_layout
        ring_values: Sequence[int] = values[: layout.n_sensors].tolist()
        blocks = layout.blocks_from_ring(tuple(ring_values))
        frame = IrReport(blocks, frame_id=self._next_id()).to_frame()
        if self._faults is not None and self._faults.chance(self._faults.config.ir_extra_byte_p):
            # Magellan's stray byte: LEN says one more than the blocks hold.
            frame = Frame(frame.port, frame.opcode, frame.data + self._faults.random_bytes(1), frame.id)
        self._emit(frame)
