"""Simulated infrared proximity sensors (16 on the body, ring order per ``drivers.geometry``).

Each sensor sits on the body surface (``body_radius_m``) at its ring bearing and looks radially out.
It sees the distance ``d`` along its axis from the body to the first surface (one axis ray plus two
rays at +-``half_cone_rad``, the nearest counts) and reads

    value = 255 * (1 - d / range_m) ** gamma * (0.6 + 0.4 cos a)  (+ noise, clipped to 0..255)

so 0 = nothing within ``range_m`` (0.30 m), larger = nearer, and a wall met obliquely (incidence
``a``) reads a little lower. With the defaults a wall square to a sensor 10 cm from the body reads 170
(a wall square to the heading, 10 cm ahead, reads about 165 on the two front sensors; 150 is ~12 cm).
The sensor whose axis is nearest the wall normal has the shortest axis distance, so it reads the
highest value and crosses any threshold first: *which* frontal IR fires tells the angle of approach
(paper 000 figure 1, section 5.1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numba import njit

from drivers.errors import ConfigError
from drivers.sim.geometry2d import cast_ray


@dataclass(frozen=True, slots=True)
class IrModel:
    """Parameters of the simulated IR proximity sensors."""

    range_m: float = 0.30
    gamma: float = 1.0
    half_cone_rad: float = math.radians(5.0)
    noise_counts: float = 2.0

    def __post_init__(self) -> None:
        if self.range_m <= 0.0:
            raise ConfigError(f"IR range_m must be > 0, got {self.range_m}")


@njit(cache=True)
def ir_readings(  # noqa: PLR0917 - numba kernel: flat positional arguments
    x: float,
    y: float,
    theta: float,
    bearings: npt.NDArray[np.float64],
    body_radius: float,
    segs: npt.NDArray[np.float64],
    cyls: npt.NDArray[np.float64],
    range_m: float,
    gamma: float,
    half_cone: float,
    noise_counts: float,
    normals: npt.NDArray[np.float64],
) -> npt.NDArray[np.uint8]:  # pragma: no cover - compiled
    """Readings of IR sensors at ``bearings`` (robot frame) for a robot at ``(x, y, theta)``.

    ``normals``: one N(0,1) draw per sensor (the caller's seeded generator).
    """
    n = bearings.shape[0]
    out = np.zeros(n, dtype=np.uint8)
    for k in range(n):
        a = theta + bearings[k]
        ca = math.cos(a)
        sa = math.sin(a)
        best = math.inf
        best_cos = 1.0
        for j in range(3):
            off = (j - 1) * half_cone
            dx = math.cos(a + off)
            dy = math.sin(a + off)
            ox = x + body_radius * ca
            oy = y + body_radius * sa
            # origin on the body surface; t_min negative up to the body radius catches walls at contact
            t, nx, ny, s = cast_ray(ox, oy, dx, dy, segs, cyls, -0.02, range_m)
            if s >= 0 and t < best:
                best = max(t, 0.0)
                best_cos = -(nx * dx + ny * dy)
        if best < range_m:
            v = 255.0 * (1.0 - best / range_m) ** gamma * (0.6 + 0.4 * best_cos) + noise_counts * normals[k]
            out[k] = np.uint8(min(255.0, max(0.0, round(v))))
    return out
