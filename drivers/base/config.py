"""Typed, validated configuration of the base driver (one frozen dataclass, checked once at construction).

Units are in the names: ``*_mps``, ``*_radps``, ``*_mps2``, ``*_radps2``, ``*_s``, ``*_m``. Per-model
constants (counts per metre/radian, torques, sonar scale, voltage offset) live in
:class:`drivers.rflex.model.ModelConstants`; B14r defaults come from ``../shared/specs/rflex.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from drivers.errors import ConfigError
from drivers.rflex.model import B14R, IrLayout, ModelConstants, SonarBankTable


@dataclass(frozen=True)
class BaseConfig:
    """Settings of :class:`drivers.base.BaseDriver`; raises :class:`ConfigError` naming a bad key."""

    model: ModelConstants = B14R
    sonar_banks: SonarBankTable = field(default_factory=SonarBankTable)
    ir_layout: IrLayout = field(default_factory=IrLayout)
    max_v_mps: float = 0.5
    max_w_radps: float = 1.0
    accel_mps2: float = 0.5
    accel_radps2: float = 1.5
    command_period_s: float = 0.1  # both axes resent at this period, zeros included (the firmware failsafe)
    command_timeout_s: float = 1.0  # host-side watchdog: no command for this long -> zero velocity
    write_gap_s: float = 0.01  # quiet time between frames written (the base loses back-to-back frames)
    stuff_host_frames: bool = True
    odom_glitch_m: float = 1.0  # a per-report odometry jump larger than this is discarded
    odom_glitch_rad: float = math.pi / 2  # the same for rotation
    sonar_max_range_m: float = 6.0  # no echo, and anything farther, reads as this
    handshake_timeout_s: float = 3.0  # motor reports must start this soon after the start-up sequence
    reconnect_backoff_s: tuple[float, float] = (0.5, 5.0)  # first and largest wait between reconnect tries
    shutdown_timeout_s: float = 1.0  # the zero-velocity + shutdown sequence gets at most this long
    status_period_s: float = 1.0  # SYS_STATUS (battery, brake) is polled this often
    bump_stops_reverse: bool = True  # a rear-panel contact also clamps v < 0 to 0
    event_queue_size: int = 256  # per events() subscriber; the oldest event is dropped when full
    link_silence_s: float = 2.0  # no byte at all for this long while running counts as a lost link

    def __post_init__(self) -> None:
        positive = (
            "max_v_mps",
            "max_w_radps",
            "accel_mps2",
            "accel_radps2",
            "command_period_s",
            "command_timeout_s",
            "odom_glitch_m",
            "odom_glitch_rad",
            "sonar_max_range_m",
            "handshake_timeout_s",
            "shutdown_timeout_s",
            "status_period_s",
            "link_silence_s",
        )
        for key in positive:
            value = getattr(self, key)
            number = isinstance(value, int | float) and not isinstance(value, bool)
            if not (number and math.isfinite(value) and value > 0):
                raise ConfigError(f"base config: {key} must be a positive number, got {value!r}")
        if not isinstance(self.write_gap_s, int | float) or not 0 <= self.write_gap_s < self.command_period_s / 2:
            raise ConfigError(
                f"base config: write_gap_s must be >= 0 and < command_period_s / 2, got {self.write_gap_s!r}"
            )
        lo_hi = self.reconnect_backoff_s
        if not (isinstance(lo_hi, tuple) and len(lo_hi) == 2 and 0 < lo_hi[0] <= lo_hi[1]):
            raise ConfigError(
                f"base config: reconnect_backoff_s must be (first, largest) with 0 < first <= largest, got {lo_hi!r}"
            )
        size = self.event_queue_size
        if not isinstance(size, int) or size < 1:
            raise ConfigError(f"base config: event_queue_size must be a positive integer, got {size!r}")
        for key, kind in (("model", ModelConstants), ("sonar_banks", SonarBankTable), ("ir_layout", IrLayout)):
            if not isinstance(getattr(self, key), kind):
                raise ConfigError(f"base config: {key} must be a {kind.__name__}, got {getattr(self, key)!r}")

    @classmethod
    def field_names(cls) -> list[str]:
        """The setting names (for a config loader that reports unknown keys)."""
        return [f.name for f in fields(cls)]
