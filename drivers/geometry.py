"""B14 sensor geometry shared by the driver, the simulator, fusion and mapping.

Robot frame: x forward, y left, angles counter-clockwise positive (ROS REP 103), radians.

**Ring order** (the order of every 16-value sonar or IR array in b14d, on the wire and in memory):
index k sits at bearing ``11.25° + 22.5°·k`` counter-clockwise from the heading, wrapped to (-180°, 180°].
So index 0 is the sonar 11.25° left of the heading, index 15 the one 11.25° right of it.

**Dataset order** (paper 000, the dataset CSV): S1…S16 go *clockwise* from the sonar 78.75° left of
the heading, so S4 is 11.25° left (ring 0), S5 11.25° right (ring 15), S1…S8 the frontal eight.
Likewise the frontal infrared sensors I1…I8, I1 leftmost.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

N_SONARS = 16
N_IR = 16
N_VSONAR = 8
SONAR_SPACING_RAD = math.radians(22.5)
FIRST_SONAR_BEARING_RAD = math.radians(11.25)
B14_RING_RADIUS_M = 0.18
B14_BODY_RADIUS_M = 0.178  # 14 inch diameter
SONAR_MAX_RANGE_M = 6.0  # paper 000: readings beyond 6 m (no echo) are clipped to 6 m
# Paper 000 section 5.1: d += c · tan(impact angle). c fitted per impact IR against the simulator's ground truth
# with the collector's default IR threshold (behaviors.wander_collect); to be refitted on a real robot.
TANGENT_C_M = 0.13


def wrap_angle_rad(angle_rad: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    wrapped = math.remainder(angle_rad, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def ring_bearings_rad(n: int = N_SONARS) -> npt.NDArray[np.float64]:
    """Bearings of the ring's sensors in ring order, radians in (-pi, pi]."""
    raw = FIRST_SONAR_BEARING_RAD + SONAR_SPACING_RAD * np.arange(n) * (N_SONARS / n)
    return np.array([wrap_angle_rad(float(b)) for b in raw])


def dataset_to_ring_index(s_number: int) -> int:
    """Ring index of dataset sensor S<s_number> (1-based, clockwise from 78.75° left)."""
    if not 1 <= s_number <= N_SONARS:
        raise ValueError(f"sonar number must be 1..16, got {s_number}")
    return (4 - s_number) % N_SONARS


def ring_to_dataset_order(ring_values: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Reorder 16 ring-ordered values into S1…S16 order."""
    values = np.asarray(ring_values, dtype=np.float64)
    if values.shape[-1] != N_SONARS:
        raise ValueError(f"expected {N_SONARS} values in the last axis, got shape {values.shape}")
    idx = [dataset_to_ring_index(n) for n in range(1, N_SONARS + 1)]
    return values[..., idx]


def dataset_to_ring_order(s_values: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Inverse of :func:`ring_to_dataset_order`."""
    values = np.asarray(s_values, dtype=np.float64)
    if values.shape[-1] != N_SONARS:
        raise ValueError(f"expected {N_SONARS} values in the last axis, got shape {values.shape}")
    out = np.empty_like(values)
    for n in range(1, N_SONARS + 1):
        out[..., dataset_to_ring_index(n)] = values[..., n - 1]
    return out


def frontal_ir_bearing_rad(ir_number: int) -> float:
    """Bearing of frontal infrared I<ir_number> (1 = 78.75° left … 8 = 78.75° right)."""
    if not 1 <= ir_number <= 8:
        raise ValueError(f"frontal IR number must be 1..8, got {ir_number}")
    return math.radians(78.75 - 22.5 * (ir_number - 1))


def ir_ring_index_to_frontal(ring_index: int) -> int | None:
    """Frontal IR number 1…8 of a ring index, or None for a rear sensor."""
    n = (4 - ring_index) % N_IR
    return n if 1 <= n <= 8 else None


def tangent_corrected_m(d_raw_m: float, ir_number: int, c_m: float = TANGENT_C_M) -> float:
    """Section 5.1's correction of a label for frontal IR ``ir_number`` (1..8): ``d_raw_m + c_m·tan|bearing|``."""
    return d_raw_m + c_m * abs(math.tan(frontal_ir_bearing_rad(ir_number)))
