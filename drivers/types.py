"""Plain values handed along the data path (``../shared/DESIGN.md``): frozen dataclasses and arrays.

Arrays inside these values are treated as read-only by convention; producers never mutate an array
after handing it on. Sonar and IR arrays are in **ring order** (``drivers.geometry``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Odometry:
    """Pose integrated from the wheel encoders, and the measured velocities."""

    stamp_s: float
    x_m: float
    y_m: float
    theta_rad: float
    v_mps: float
    w_radps: float


@dataclass(frozen=True, slots=True)
class SonarScan:
    """Latest range of each of the 16 sonars, ring order.

    ``ranges_m[k]`` is ``max_range_m`` where sonar k heard no echo. ``stamps_s[k]`` is when sonar k was
    last read (``-inf`` if never), so consumers can reject stale readings.
    """

    stamp_s: float
    ranges_m: FloatArray
    stamps_s: FloatArray
    max_range_m: float


@dataclass(frozen=True, slots=True)
class IrScan:
    """Raw readings of the 16 infrared proximity sensors (ring order; larger = nearer)."""

    stamp_s: float
    values: npt.NDArray[np.int64]


@dataclass(frozen=True, slots=True)
class BumpState:
    """Bumper contacts: one bool per panel (``panels``), and whether any is pressed."""

    stamp_s: float
    panels: tuple[bool, ...]

    @property
    def any(self) -> bool:
        return any(self.panels)


@dataclass(frozen=True, slots=True)
class VisualSonar:
    """Eight visual-sonar columns, left to right: heights in [0, 1] (1 = no edge) and ground ranges."""

    stamp_s: float
    heights: FloatArray
    ranges_m: FloatArray


@dataclass(frozen=True, slots=True)
class VelocityCommand:
    """Body velocity request: translation (m/s, forward positive), rotation (rad/s, CCW positive)."""

    v_mps: float
    w_radps: float

    @staticmethod
    def zero() -> VelocityCommand:
        return VelocityCommand(0.0, 0.0)


@dataclass(frozen=True, slots=True)
class Observation:
    """Everything a behaviour or the fusion stage sees at one instant."""

    stamp_s: float
    odom: Odometry
    sonar: SonarScan | None = None
    ir: IrScan | None = None
    bump: BumpState | None = None
    vsonar: VisualSonar | None = None
    battery_v: float | None = None
    extras: dict[str, float] = field(default_factory=dict)
