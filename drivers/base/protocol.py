"""Sans-IO host side of the rFLEX base protocol: frames to send, and reports turned into typed values.

No I/O, no asyncio, no clock reads: callers pass ``now_s`` in. Facts relied on (``../shared/specs/rflex.md``):

* Start-up (what host drivers do): SET_DEFAULTS; AXIS_SET_DIR velocity 0 with the configured acceleration
  and torque 0 on both axes; SYSTEM_REPORT_REQ(100000 µs, mask 3); DIO_REPORTS_REQ(100000); BRAKE_RELEASE;
  SONAR_RUN(30000, 0, 0, 2); IR_RUN(0, 70, 10, 20, 150, 2). Shutdown is the reverse, after zero velocity.
* Velocity: AXIS_SET_DIR per axis with |v| in counts/s, acceleration in counts/s², the model's torque
  (30000 / 35000), direction 1 if v >= 0. Both axes are sent every time.
* Motor reports: one SYSTEM_REPORT per axis per period; ``position`` is a cumulative signed 32-bit counter
  that wraps, so consecutive values are differenced modulo 2^32. Jumps larger than ``odom_glitch_m`` (or
  ``odom_glitch_rad``) per report are glitches seen on real robots: the delta is discarded and counted,
  and the new counter value becomes the reference (so a counter reset costs one report, not all later ones).
* Sonar: ids are ``bank * 16 + index``, mapped to ring order by the bank table; raw / 1476 = metres;
  0x7FFE / 0x7FFF = no echo -> ``sonar_max_range_m`` (as does anything farther).
* IR: DATA byte 0 = bank count, then 13-byte blocks mapped to ring order by the IR layout.
* DIO: address 0x40 + panel, low 4 bits = contacts (panel 0 front, panel 1 rear); 0x31 = heading index.
* SYS_STATUS: volts = raw/100 + offset, raw 0 is a glitch (ignored, counted); brake byte non-zero = engaged.

Pose convention: x forward, y left, theta CCW (``drivers.geometry``); a positive rotation counter is CCW.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from drivers.base.config import BaseConfig
from drivers.errors import ProtocolError
from drivers.geometry import N_IR, N_SONARS, wrap_angle_rad
from drivers.rflex import messages as m
from drivers.rflex.codec import Frame, encode_frame
from drivers.rflex.model import (
    BUMPER_BASE_ADDRESS,
    BUMPER_PANELS,
    DIO_REPORT_PERIOD_US,
    FRONT_PANEL,
    HEADING_INDEX_ADDRESS,
    IR_MODE_ON,
    IR_ON_PARAMS,
    SONAR_ECHO_DELAY_US,
    SONAR_MODE_ON,
    SYSTEM_REPORT_AXIS_MASK,
    SYSTEM_REPORT_PERIOD_US,
)
from drivers.types import BumpState, IrScan, Odometry, SonarScan

logger = logging.getLogger(__name__)

REAR_PANEL = 1
_WRAP = 1 << 32
_HALF = 1 << 31


@dataclass(frozen=True, slots=True)
class BatteryReading:
    """A SYS_STATUS reply: battery volts and whether the brake is engaged."""

    stamp_s: float
    voltage_v: float
    brake: bool


BaseEvent = Odometry | SonarScan | IrScan | BumpState | BatteryReading


def wrap_delta_s32(new: int, old: int) -> int:
    """``new - old`` on a wrapping 32-bit counter (either signed or unsigned view), in [-2^31, 2^31)."""
    return (new - old + _HALF) % _WRAP - _HALF


class BaseProtocol:
    """State of one base link: what to send, and what the received frames mean.

    :meth:`handle` takes every decoded frame and returns the values it produced; :attr:`counters` holds
    the protocol-level error counts (frame-level ones live in the decoder). One instance per link
    session keeps the odometry reference; :meth:`reset_link` starts a new session keeping the pose.
    """

    def __init__(self, config: BaseConfig) -> None:
        self.config = config
        self.model = config.model
        self.counters: dict[str, int] = {
            "odom_glitches": 0,
            "bad_messages": 0,
            "unknown_messages": 0,
            "voltage_glitches": 0,
            "unknown_sonar_ids": 0,
            "unknown_dio": 0,
            "motor_reports": 0,
            "sonar_reports": 0,
            "ir_reports": 0,
            "dio_reports": 0,
            "status_reports": 0,
        }
        # Pose, integrated across link sessions.
        self.x_m = 0.0
        self.y_m = 0.0
        self.theta_rad = 0.0
        self.v_mps = 0.0
        self.w_radps = 0.0
        self._last_pos: list[int | None] = [None, None]
        self._axes_since_emit: set[int] = set()
        self.odometry: Odometry | None = None
        n_sonar = config.sonar_banks.n_sonars
        self._sonar_m: npt.NDArray[np.float64] = np.full(n_sonar, config.sonar_max_range_m)
        self._sonar_stamp: npt.NDArray[np.float64] = np.full(n_sonar, -np.inf)
        self.sonar: SonarScan | None = None
        self._ir: npt.NDArray[np.int64] = np.zeros(config.ir_layout.n_sensors, dtype=np.int64)
        self.ir: IrScan | None = None
        self.bump_bits: list[int] = [0] * BUMPER_PANELS
        self.bump: BumpState | None = None
        self.battery: BatteryReading | None = None
        self.brake_engaged: bool | None = None
        if n_sonar != N_SONARS or config.ir_layout.n_sensors != N_IR:
            logger.warning(
                "sonar banks %s give %d sonars and IR layout %s gives %d sensors; b14d assumes 16 of each",
                config.sonar_banks.banks,
                n_sonar,
                config.ir_layout.banks,
                config.ir_layout.n_sensors,
            )

    # -- frames to send -----------------------------------------------------------------------------

    def encode(self, msg: m.Message) -> bytes:
        """One message as wire bytes (host stuffing per config)."""
        return encode_frame(msg.to_frame(), stuff=self.config.stuff_host_frames)

    def axis_frames(self, v_mps: float, w_radps: float, *, torque: bool = True) -> list[bytes]:
        """AXIS_SET_DIR for translation then rotation. ``torque=False`` sends torque 0 (the start-up form)."""
        cfg = self.config
        out = []
        for axis, value, accel in ((0, v_mps, cfg.accel_mps2), (1, w_radps, cfg.accel_radps2)):
            counts = self.model.to_counts(axis, abs(value))
            acc = self.model.to_counts(axis, accel)
            tq = self.model.torque(axis) if torque else 0
            out.append(self.encode(m.AxisSetDir(axis, counts, acc, tq, 1 if value >= 0 else 0)))
        return out

    def startup_frames(self) -> list[bytes]:
        """Defaults, zero velocities, odometry and DIO reports on, brake release, sonar and IR on, status."""
        return [
            self.encode(m.SetDefaults()),
            *self.axis_frames(0.0, 0.0, torque=False),
            self.encode(m.SystemReportRequest(SYSTEM_REPORT_PERIOD_US, SYSTEM_REPORT_AXIS_MASK)),
            self.encode(m.DioReportsRequest(DIO_REPORT_PERIOD_US)),
            self.encode(m.BrakeRelease()),
            self.encode(m.SonarRun(SONAR_ECHO_DELAY_US, 0, 0, SONAR_MODE_ON)),
            self.encode(m.IrRun(IR_ON_PARAMS, IR_MODE_ON)),
            self.status_request(),
        ]

    def shutdown_frames(self) -> list[bytes]:
        """Zero velocities first, then the start-up in reverse: IR off, sonar off, brake on, DIO and
        odometry reports off."""
        return [
            *self.axis_frames(0.0, 0.0),
            self.encode(m.IrRun((0, 0, 0, 0, 0), 0)),
            self.encode(m.SonarRun(0, 0, 0, 0)),
            self.encode(m.BrakeSet()),
            self.encode(m.DioReportsRequest(0)),
            self.encode(m.SystemReportRequest(0, 0)),
        ]

    def status_request(self) -> bytes:
        return self.encode(m.SysStatusRequest())

    def brake_frame(self, engage: bool) -> bytes:
        return self.encode(m.BrakeSet() if engage else m.BrakeRelease())

    # -- received frames ------------------------------------------------------------------------------

    def reset_link(self) -> None:
        """A new link session: the counters' references are unknown again (the pose is kept)."""
        self._last_pos = [None, None]
        self._axes_since_emit.clear()

    @property
    def front_contact(self) -> bool:
        return self.bump_bits[FRONT_PANEL] != 0

    @property
    def rear_contact(self) -> bool:
        return len(self.bump_bits) > REAR_PANEL and self.bump_bits[REAR_PANEL] != 0

    def handle(self, frame: Frame, now_s: float) -> list[BaseEvent]:
        """Interpret one decoded frame received at ``now_s``; return the values it produced (maybe none)."""
        try:
            msg = m.decode_message(frame)
        except ProtocolError as exc:
            self.counters["bad_messages"] += 1
            logger.debug("dropped a bad message: %s", exc)
            return []
        if isinstance(msg, m.SystemReport):
            return self._motor(msg, now_s)
        if isinstance(msg, m.SonarReport):
            return self._sonar(msg, now_s)
        if isinstance(msg, m.IrReport):
            return self._ir_report(msg, now_s)
        if isinstance(msg, m.DioReport):
            return self._dio(msg, now_s)
        if isinstance(msg, m.SysStatus):
            return self._status(msg, now_s)
        # Anything else (host-direction messages echoed, joystick, unknown opcodes) carries nothing for us.
        self.counters["unknown_messages"] += 1
        return []

    def _motor(self, msg: m.SystemReport, now_s: float) -> list[BaseEvent]:
        self.counters["motor_reports"] += 1
        axis = msg.axis
        if axis not in (0, 1):
            self.counters["bad_messages"] += 1
            return []
        last = self._last_pos[axis]
        self._last_pos[axis] = msg.position
        speed = self.model.from_counts(axis, msg.velocity)
        if axis == 0:
            self.v_mps = speed
        else:
            self.w_radps = speed
        if last is not None:
            delta = self.model.from_counts(axis, wrap_delta_s32(msg.position, last))
            limit = self.config.odom_glitch_m if axis == 0 else self.config.odom_glitch_rad
            if abs(delta) > limit:
                self.counters["odom_glitches"] += 1
                logger.warning("odometry glitch on axis %d: %.3f per report discarded", axis, delta)
            elif axis == 0:
                self.x_m += delta * math.cos(self.theta_rad)
                self.y_m += delta * math.sin(self.theta_rad)
            else:
                self.theta_rad = wrap_angle_rad(self.theta_rad + delta)
        # One Odometry per period: when both axes have reported, or an axis repeats without the other.
        if axis in self._axes_since_emit or len(self._axes_since_emit | {axis}) == 2:
            self._axes_since_emit.clear()
            self.odometry = Odometry(now_s, self.x_m, self.y_m, self.theta_rad, self.v_mps, self.w_radps)
            return [self.odometry]
        self._axes_since_emit.add(axis)
        return []

    def _sonar(self, msg: m.SonarReport, now_s: float) -> list[BaseEvent]:
        self.counters["sonar_reports"] += 1
        max_m = self.config.sonar_max_range_m
        table = self.config.sonar_banks
        updated = False
        for sonar_id, raw in msg.readings:
            ring = table.id_to_ring(sonar_id)
            if ring is None:
                self.counters["unknown_sonar_ids"] += 1
                continue
            range_m = self.model.sonar_raw_to_m(raw)
            self._sonar_m[ring] = max_m if range_m is None else min(range_m, max_m)
            self._sonar_stamp[ring] = now_s
            updated = True
        if not updated:
            return []
        self.sonar = SonarScan(now_s, self._sonar_m.copy(), self._sonar_stamp.copy(), max_m)
        return [self.sonar]

    def _ir_report(self, msg: m.IrReport, now_s: float) -> list[BaseEvent]:
        self.counters["ir_reports"] += 1
        values = self.config.ir_layout.ring_values(msg.banks)
        for ring, value in enumerate(values):
            if value is not None:
                self._ir[ring] = value
        self.ir = IrScan(now_s, self._ir.copy())
        return [self.ir]

    def _dio(self, msg: m.DioReport, now_s: float) -> list[BaseEvent]:
        self.counters["dio_reports"] += 1
        panel = msg.address - BUMPER_BASE_ADDRESS
        if not 0 <= panel < BUMPER_PANELS:
            if msg.address != HEADING_INDEX_ADDRESS:
                self.counters["unknown_dio"] += 1
            return []
        self.bump_bits[panel] = msg.data & 0x0F
        self.bump = BumpState(now_s, tuple(bits != 0 for bits in self.bump_bits))
        return [self.bump]

    def _status(self, msg: m.SysStatus, now_s: float) -> list[BaseEvent]:
        self.counters["status_reports"] += 1
        self.brake_engaged = msg.brake != 0
        volts = self.model.volts(msg.voltage_raw)
        if volts is None:
            self.counters["voltage_glitches"] += 1
            return []
        self.battery = BatteryReading(now_s, volts, msg.brake != 0)
        return [self.battery]
