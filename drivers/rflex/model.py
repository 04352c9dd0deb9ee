"""Per-model constants and sensor layouts of rFLEX bases (``../shared/specs/rflex.md``, "Units").

Facts relied on: B14r 84157.1 translation counts/m and 75055.859 rotation counts/rad, B21r 103000 / 35000;
velocities and accelerations use the same scale per second (per second²); sonar ≈ 1476 raw counts per metre,
0x7FFE / 0x7FFF = no echo; sonar ids are ``bank * 16 + index``; SYS_STATUS volts = raw/100 + 1.2; torques
30000 (translation) and 35000 (rotation); bumper panels report at DIO address 0x40 + n with the low 4 bits
= contacts. The B14r's sonar banks, IR layout and bumper addresses are not public: everything here is a
configurable default (B14 geometry: 16 sonars and 16 IR in ring order, ``drivers.geometry``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import accumulate

from drivers.errors import ConfigError
from drivers.geometry import N_IR, N_SONARS

SYSTEM_REPORT_PERIOD_US = 100_000
SYSTEM_REPORT_AXIS_MASK = 3
DIO_REPORT_PERIOD_US = 100_000
SONAR_ECHO_DELAY_US = 30_000
SONAR_MODE_ON = 2
IR_ON_PARAMS: tuple[int, ...] = (0, 70, 10, 20, 150)
IR_MODE_ON = 2

BUMPER_BASE_ADDRESS = 0x40  # DIO address 0x40 + panel; low 4 bits = contact sectors of that panel
HEADING_INDEX_ADDRESS = 0x31
BUMPER_PANELS = 2
# Bearings (degrees CCW from the heading) of bits 0..3 of each panel: panel 0 front, panel 1 rear.
BUMPER_SECTOR_BEARINGS_DEG: tuple[tuple[float, ...], ...] = (
    (67.5, 22.5, -22.5, -67.5),
    (-112.5, -157.5, 157.5, 112.5),
)
FRONT_PANEL = 0


@dataclass(frozen=True)
class ModelConstants:
    """Unit conversions of one base model. Counts are the firmware's integer units."""

    name: str = "B14r"
    trans_counts_per_m: float = 84157.1
    rot_counts_per_rad: float = 75055.859
    sonar_counts_per_m: float = 1476.0
    voltage_offset_v: float = 1.2
    trans_torque: int = 30000
    rot_torque: int = 35000
    sonar_no_echo_raw: tuple[int, ...] = (0x7FFE, 0x7FFF)

    def __post_init__(self) -> None:
        for key in ("trans_counts_per_m", "rot_counts_per_rad", "sonar_counts_per_m"):
            value = getattr(self, key)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ConfigError(f"model {self.name!r}: {key} must be a positive number, got {value!r}")

    def counts_per_unit(self, axis: int) -> float:
        """Counts per metre (axis 0) or per radian (axis 1)."""
        if axis == 0:
            return self.trans_counts_per_m
        if axis == 1:
            return self.rot_counts_per_rad
        raise ValueError(f"axis must be 0 (translation) or 1 (rotation), got {axis!r}")

    def torque(self, axis: int) -> int:
        """The torque value every host driver sends for ``axis``."""
        return self.trans_torque if axis == 0 else self.rot_torque

    def to_counts(self, axis: int, value: float) -> int:
        """SI value (m, m/s, m/s² for axis 0; rad, rad/s, rad/s² for axis 1) to rounded counts."""
        return round(value * self.counts_per_unit(axis))

    def from_counts(self, axis: int, counts: float) -> float:
        """Counts to SI (m or rad, per second as appropriate)."""
        return counts / self.counts_per_unit(axis)

    def sonar_raw_to_m(self, raw: int) -> float | None:
        """Sonar raw range to metres; None for the no-echo codes."""
        if raw in self.sonar_no_echo_raw:
            return None
        return raw / self.sonar_counts_per_m

    def sonar_m_to_raw(self, range_m: float | None) -> int:
        """Metres to a raw sonar range (for the simulator); None gives the first no-echo code. Clipped to
        below the no-echo codes."""
        if range_m is None:
            return self.sonar_no_echo_raw[0]
        raw = round(max(0.0, range_m) * self.sonar_counts_per_m)
        return min(raw, min(self.sonar_no_echo_raw) - 1)

    def volts(self, voltage_raw: int) -> float | None:
        """SYS_STATUS raw voltage to volts; None for raw 0 (a known glitch)."""
        if voltage_raw == 0:
            return None
        return voltage_raw / 100.0 + self.voltage_offset_v

    def volts_to_raw(self, volts: float) -> int:
        """Inverse of :meth:`volts` (for the simulator); at least 1 so it never looks like the glitch."""
        return max(1, round((volts - self.voltage_offset_v) * 100.0))


B14R = ModelConstants()
B21R = ModelConstants(name="B21r", trans_counts_per_m=103000, rot_counts_per_rad=35000)
MODELS: dict[str, ModelConstants] = {"B14r": B14R, "B21r": B21R}


def _check_banks(kind: str, banks: tuple[int, ...], per_bank_max: int, total_max: int) -> tuple[int, ...]:
    if not isinstance(banks, tuple) or not banks:
        raise ConfigError(f"{kind} banks must be a non-empty tuple of counts, got {banks!r}")
    for k, count in enumerate(banks):
        if not isinstance(count, int) or isinstance(count, bool) or not 0 <= count <= per_bank_max:
            raise ConfigError(f"{kind} bank {k} must hold 0..{per_bank_max} sensors, got {count!r}")
    if sum(banks) > total_max:
        raise ConfigError(f"{kind} banks {banks} hold {sum(banks)} sensors; the ring has {total_max}")
    return tuple(accumulate(banks, initial=0))


@dataclass(frozen=True)
class SonarBankTable:
    """Sonar id (``bank * 16 + index``) to ring index: bank b's first ``banks[b]`` ids fill the ring in turn.

    Default (8, 8): ids 0-7 -> ring 0-7, ids 16-23 -> ring 8-15.
    """

    banks: tuple[int, ...] = (8, 8)

    def __post_init__(self) -> None:
        _check_banks("sonar", self.banks, 16, N_SONARS)

    @property
    def n_sonars(self) -> int:
        return sum(self.banks)

    def id_to_ring(self, sonar_id: int) -> int | None:
        """Ring index of ``sonar_id``, or None for an id outside the table."""
        bank, index = divmod(sonar_id, 16)
        if sonar_id < 0 or bank >= len(self.banks) or index >= self.banks[bank]:
            return None
        return sum(self.banks[:bank]) + index

    def ring_to_id(self, ring: int) -> int:
        """Sonar id of ring index ``ring``; ValueError outside 0..n_sonars-1."""
        if not 0 <= ring < self.n_sonars:
            raise ValueError(f"ring index must be 0..{self.n_sonars - 1}, got {ring!r}")
        for bank, start in enumerate(accumulate(self.banks, initial=0)):
            if ring < start + self.banks[bank]:
                return bank * 16 + (ring - start)
        raise AssertionError("unreachable: ring index checked above")

    def ids_by_bank(self) -> tuple[tuple[int, ...], ...]:
        """The sonar ids of each bank, in firing order (the simulator fires one per bank per set)."""
        return tuple(tuple(b * 16 + i for i in range(count)) for b, count in enumerate(self.banks))


@dataclass(frozen=True)
class IrLayout:
    """IR_REPORT layout: bank b's bytes 0..banks[b]-1 are ring indices in turn (default (8, 8):
    bank b byte i -> ring b*8 + i). Each bank block is 13 bytes; the rest are ignored."""

    banks: tuple[int, ...] = (8, 8)

    def __post_init__(self) -> None:
        _check_banks("IR", self.banks, 13, N_IR)

    @property
    def n_sensors(self) -> int:
        return sum(self.banks)

    def bank_byte_to_ring(self, bank: int, index: int) -> int | None:
        """Ring index of byte ``index`` of bank ``bank``, or None if the layout does not use it."""
        if not 0 <= bank < len(self.banks) or not 0 <= index < self.banks[bank]:
            return None
        return sum(self.banks[:bank]) + index

    def ring_values(self, blocks: tuple[bytes, ...]) -> list[int | None]:
        """Ring-ordered readings (length :attr:`n_sensors`) from IR_REPORT bank blocks; None where the
        report had no such bank."""
        out: list[int | None] = [None] * self.n_sensors
        ring = 0
        for bank, count in enumerate(self.banks):
            block = blocks[bank] if bank < len(blocks) else None
            for i in range(count):
                if block is not None and i < len(block):
                    out[ring] = block[i]
                ring += 1
        return out

    def blocks_from_ring(self, values: list[int] | tuple[int, ...]) -> tuple[bytes, ...]:
        """Inverse of :meth:`ring_values` (for the simulator): 13-byte blocks, unused bytes zero."""
        if len(values) != self.n_sensors:
            raise ValueError(f"expected {self.n_sensors} IR values, got {len(values)}")
        blocks = []
        ring = 0
        for count in self.banks:
            block = bytearray(13)
            for i in range(count):
                block[i] = max(0, min(255, int(values[ring])))
                ring += 1
            blocks.append(bytes(block))
        return tuple(blocks)


def bumper_bearings_rad(panel: int, bits: int) -> tuple[float, ...]:
    """Bearings (radians CCW) of the pressed contacts in the low 4 bits of panel ``panel``'s DIO data."""
    if not 0 <= panel < len(BUMPER_SECTOR_BEARINGS_DEG):
        return ()
    return tuple(math.radians(deg) for k, deg in enumerate(BUMPER_SECTOR_BEARINGS_DEG[panel]) if bits >> k & 1)
