"""The simulator's 2-D world: walls (polylines with a material), cylinders and floor marks.

The world file (TOML) is a public contract documented in the README. Materials: ``"smooth"`` reflects
sonar specularly, ``"styrofoam"`` diffusely (paper 000 section 3.4).

(Data model written first so the camera renderer and the sensor models can share it; the TOML loader,
validation and the built-in worlds live in this module too.)
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise
from typing import Literal

import numpy as np
import numpy.typing as npt

Material = Literal["smooth", "styrofoam"]
MATERIALS: tuple[Material, ...] = ("smooth", "styrofoam")


@dataclass(frozen=True, slots=True)
class Wall:
    """A polyline of wall; ``closed`` joins the last point to the first."""

    points: tuple[tuple[float, float], ...]
    closed: bool
    material: Material

    def segments(self) -> list[tuple[tuple[float, float], tuple[float, float]]]:
        pts = list(self.points)
        segs = list(pairwise(pts))
        if self.closed and len(pts) > 2:
            segs.append((pts[-1], pts[0]))
        return segs


@dataclass(frozen=True, slots=True)
class Cylinder:
    center: tuple[float, float]
    radius: float
    material: Material


@dataclass(frozen=True, slots=True)
class FloorMark:
    """Tape, seams, sills: visible to a camera, not an obstacle."""

    points: tuple[tuple[float, float], ...]
    width_m: float


@dataclass(frozen=True, slots=True)
class World:
    name: str
    start: tuple[float, float, float]  # x_m, y_m, heading_deg (as in the file)
    walls: tuple[Wall, ...]
    cylinders: tuple[Cylinder, ...] = ()
    floor_marks: tuple[FloorMark, ...] = ()

    def segment_array(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int8]]:
        """All wall segments as an (N, 4) array ``x0, y0, x1, y1`` and their materials (0 smooth, 1 styrofoam)."""
        rows: list[tuple[float, float, float, float]] = []
        mats: list[int] = []
        for wall in self.walls:
            for (x0, y0), (x1, y1) in wall.segments():
                rows.append((x0, y0, x1, y1))
                mats.append(MATERIALS.index(wall.material))
        return np.asarray(rows, dtype=np.float64).reshape(-1, 4), np.asarray(mats, dtype=np.int8)

    def bounds(self) -> tuple[float, float, float, float]:
        """``xmin, ymin, xmax, ymax`` of everything in the world."""
        xs: list[float] = []
        ys: list[float] = []
        for wall in self.walls:
            xs += [p[0] for p in wall.points]
            ys += [p[1] for p in wall.points]
        for cyl in self.cylinders:
            xs += [cyl.center[0] - cyl.radius, cyl.center[0] + cyl.radius]
            ys += [cyl.center[1] - cyl.radius, cyl.center[1] + cyl.radius]
        return min(xs), min(ys), max(xs), max(ys)
