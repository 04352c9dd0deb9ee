"""The simulator's 2-D world: walls (polylines with a material), cylinders and floor marks.

The world file (TOML) is a public contract documented in the README. Materials: ``"smooth"`` reflects
sonar specularly, ``"styrofoam"`` diffusely (paper 000 section 3.4). Units: metres, heading in degrees::

    name = "bu-lab"                    # required, non-empty
    [robot]
    start = [0.5, 0.5, 0.0]            # required: x_m, y_m, heading_deg
    [[walls]]                          # a polyline of >= 2 points; closed = true joins last to first
    points = [[0.0, 0.0], [3.5, 0.0], [3.5, 2.0], [0.0, 2.0]]
    closed = true                      # optional, default false; needs >= 3 points, first not repeated
    material = "smooth"                # optional, default "smooth"; or "styrofoam"
    [[cylinders]]
    center = [1.0, 1.0]
    radius = 0.10                      # > 0
    material = "smooth"                # optional, default "smooth"
    [[floor_marks]]                    # tape, seams, sills: visible to a camera, not obstacles
    points = [[1.0, 0.2], [1.0, 1.8]]
    width_m = 0.05                     # optional, default 0.05, > 0

:func:`load_world` takes a built-in name (:func:`builtin_worlds`: ``bu-lab``, ``office``, ``corridor``,
packaged as ``drivers/sim/worlds/*.toml``) or a path, and raises :class:`~drivers.errors.WorldError`
naming the file and the place (``walls[2].points``) for anything malformed.

(Data model written first so the camera renderer and the sensor models can share it; the TOML loader,
validation and the built-in worlds live in this module too.)
"""

from __future__ import annotations

import importlib.resources
import math
import tomllib
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from drivers.errors import WorldError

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


# ---------------------------------------------------------------------------------------------------------------
# TOML loader and validation
# ---------------------------------------------------------------------------------------------------------------

_BUILTIN_FILES: dict[str, str] = {"bu-lab": "bu_lab.toml", "office": "office.toml", "corridor": "corridor.toml"}
_TOP_KEYS = frozenset({"name", "robot", "walls", "cylinders", "floor_marks"})
_ROBOT_KEYS = frozenset({"start"})
_WALL_KEYS = frozenset({"points", "closed", "material"})
_CYLINDER_KEYS = frozenset({"center", "radius", "material"})
_MARK_KEYS = frozenset({"points", "width_m"})
# Clearance the robot's start needs from every wall and cylinder: the B14 body (14 inch diameter).
_START_CLEARANCE_M = 0.178


def builtin_worlds() -> tuple[str, ...]:
    """Names of the worlds packaged with b14d (resolvable by :func:`load_world`)."""
    return tuple(_BUILTIN_FILES)


def load_world(name_or_path: str | Path) -> World:
    """Load a world from a built-in name (see :func:`builtin_worlds`) or a TOML file path.

    Raises :class:`drivers.errors.WorldError` naming the file and the place in it (``walls[2].points``)
    for unknown keys, wrong types, polygons marked closed with fewer than 3 points or with the first
    point repeated at the end, unknown materials, and a robot start that overlaps a wall or a cylinder
    (closer than the body radius, 0.178 m) or lies inside a closed wall nested in another one (a box in
    the room; a single enclosing closed wall is taken to be the room itself).
    """
    key = str(name_or_path)
    if key in _BUILTIN_FILES:
        resource = importlib.resources.files("drivers.sim.worlds").joinpath(_BUILTIN_FILES[key])
        text = resource.read_text(encoding="utf-8")
        return parse_world(text, source=f"<built-in world {key}>")
    path = Path(key)
    if not path.is_file():
        raise WorldError(
            f"world {key!r}: not a built-in world ({', '.join(builtin_worlds())}) and no such file"
        )
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise WorldError(f"{path}: cannot read world file: {exc}") from exc
    return parse_world(text, source=str(path))


def parse_world(text: str, *, source: str = "<string>") -> World:
    """Parse and validate world TOML text; ``source`` names the file in error messages."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise WorldError(f"{source}: not valid TOML: {exc}") from exc
    return _Parser(source).world(doc)


class _Parser:
    """Validates one decoded TOML document; every error names ``source`` and the place."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, place: str, what: str) -> WorldError:
        return WorldError(f"{self.source}: {place}: {what}")

    def keys(self, table: object, allowed: frozenset[str], place: str) -> dict[str, Any]:
        if not isinstance(table, dict):
            raise self.fail(place, f"expected a table, got {type(table).__name__}")
        for k in table:
            if k not in allowed:
                where = f"{place}.{k}" if place else k
                raise self.fail(where, f"unknown key (allowed: {', '.join(sorted(allowed))})")
        return table

    def number(self, value: object, place: str) -> float:
        # bool is an int subclass in Python; `true` is not a coordinate
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(place, f"expected a number, got {type(value).__name__} {value!r}")
        if not math.isfinite(float(value)):
            raise self.fail(place, f"expected a finite number, got {value!r}")
        return float(value)

    def point(self, value: object, place: str) -> tuple[float, float]:
        if not isinstance(value, list) or len(value) != 2:
            raise self.fail(place, f"expected a point [x_m, y_m], got {value!r}")
        return self.number(value[0], f"{place}[0]"), self.number(value[1], f"{place}[1]")

    def points(self, value: object, place: str, min_points: int) -> tuple[tuple[float, float], ...]:
        if not isinstance(value, list):
            raise self.fail(place, f"expected a list of points, got {type(value).__name__}")
        pts = tuple(self.point(p, f"{place}[{i}]") for i, p in enumerate(value))
        if len(pts) < min_points:
            raise self.fail(place, f"needs at least {min_points} points, got {len(pts)}")
        for i, (a, b) in enumerate(pairwise(pts)):
            if a == b:
                raise self.fail(f"{place}[{i + 1}]", f"repeats the previous point {a}")
        return pts

    def material(self, table: dict[str, Any], place: str) -> Material:
        value = table.get("material", "smooth")
        for m in MATERIALS:
            if value == m:
                return m
        raise self.fail(f"{place}.material", f"unknown material {value!r} (known: {', '.join(MATERIALS)})")

    def array_of_tables(self, doc: dict[str, Any], key: str) -> list[object]:
        value = doc.get(key, [])
        if not isinstance(value, list):
            raise self.fail(key, f"expected an array of tables ([[{key}]]), got {type(value).__name__}")
        return value

    def wall(self, table: object, place: str) -> Wall:
        t = self.keys(table, _WALL_KEYS, place)
        if "points" not in t:
            raise self.fail(f"{place}.points", "missing")
        closed = t.get("closed", False)
        if not isinstance(closed, bool):
            raise self.fail(f"{place}.closed", f"expected true or false, got {closed!r}")
        pts = self.points(t["points"], f"{place}.points", 3 if closed else 2)
        if closed and pts[0] == pts[-1]:
            raise self.fail(
                f"{place}.points", "closed polygon repeats its first point at the end (closed = true joins them)"
            )
        return Wall(points=pts, closed=closed, material=self.material(t, place))

    def cylinder(self, table: object, place: str) -> Cylinder:
        t = self.keys(table, _CYLINDER_KEYS, place)
        for k in ("center", "radius"):
            if k not in t:
                raise self.fail(f"{place}.{k}", "missing")
        radius = self.number(t["radius"], f"{place}.radius")
        if radius <= 0.0:
            raise self.fail(f"{place}.radius", f"must be > 0, got {radius}")
        return Cylinder(center=self.point(t["center"], f"{place}.center"), radius=radius,
                        material=self.material(t, place))

    def floor_mark(self, table: object, place: str) -> FloorMark:
        t = self.keys(table, _MARK_KEYS, place)
        if "points" not in t:
            raise self.fail(f"{place}.points", "missing")
        width = self.number(t.get("width_m", 0.05), f"{place}.width_m")
        if width <= 0.0:
            raise self.fail(f"{place}.width_m", f"must be > 0, got {width}")
        return FloorMark(points=self.points(t["points"], f"{place}.points", 2), width_m=width)

    def world(self, doc: dict[str, Any]) -> World:
        self.keys(doc, _TOP_KEYS, "")
        name = doc.get("name")
        if not isinstance(name, str) or not name:
            raise self.fail("name", f"expected a non-empty string, got {name!r}")
        robot = self.keys(doc.get("robot", {}), _ROBOT_KEYS, "robot")
        if "start" not in robot:
            raise self.fail("robot.start", "missing (expected [x_m, y_m, heading_deg])")
        start_raw = robot["start"]
        if not isinstance(start_raw, list) or len(start_raw) != 3:
            raise self.fail("robot.start", f"expected [x_m, y_m, heading_deg], got {start_raw!r}")
        sx, sy, sh = (self.number(v, f"robot.start[{i}]") for i, v in enumerate(start_raw))
        walls = tuple(self.wall(t, f"walls[{i}]") for i, t in enumerate(self.array_of_tables(doc, "walls")))
        cylinders = tuple(
            self.cylinder(t, f"cylinders[{i}]") for i, t in enumerate(self.array_of_tables(doc, "cylinders"))
        )
        marks = tuple(
            self.floor_mark(t, f"floor_marks[{i}]") for i, t in enumerate(self.array_of_tables(doc, "floor_marks"))
        )
        if not walls and not cylinders:
            raise self.fail("walls", "a world needs at least one wall or cylinder")
        for i, wall in enumerate(walls):
            for j, (a, b) in enumerate(wall.segments()):
                d = _point_segment_distance((sx, sy), a, b)
                if d < _START_CLEARANCE_M:
                    raise self.fail(
                        "robot.start",
                        f"robot body (radius {_START_CLEARANCE_M} m) at ({sx}, {sy}) overlaps walls[{i}] "
                        f"segment {j} (distance {d:.3f} m)",
                    )
        for i, cyl in enumerate(cylinders):
            d = math.hypot(sx - cyl.center[0], sy - cyl.center[1]) - cyl.radius
            if d < _START_CLEARANCE_M:
                raise self.fail(
                    "robot.start",
                    f"robot body (radius {_START_CLEARANCE_M} m) at ({sx}, {sy}) overlaps cylinders[{i}] "
                    f"(clearance {d:.3f} m)",
                )
        # a robot may sit inside one closed wall (its room) but not inside a second one (a box in the room)
        enclosing = [i for i, w in enumerate(walls) if w.closed and _inside(sx, sy, w.points)]
        if len(enclosing) >= 2:
            inner = min(enclosing, key=lambda i: abs(_area(walls[i].points)))
            raise self.fail("robot.start", f"robot at ({sx}, {sy}) is inside the closed wall walls[{inner}]")
        return World(name=name, start=(sx, sy, sh), walls=walls, cylinders=cylinders, floor_marks=marks)


def _point_segment_distance(p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    ax, ay = a
    dx, dy = b[0] - ax, b[1] - ay
    L2 = dx * dx + dy * dy
    t = 0.0 if L2 == 0.0 else max(0.0, min(1.0, ((p[0] - ax) * dx + (p[1] - ay) * dy) / L2))
    return math.hypot(p[0] - (ax + t * dx), p[1] - (ay + t * dy))


def _inside(x: float, y: float, pts: tuple[tuple[float, float], ...]) -> bool:
    """Even-odd point-in-polygon test."""
    inside = False
    n = len(pts)
    for i in range(n):
        (x0, y0), (x1, y1) = pts[i], pts[(i + 1) % n]
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    return inside


def _area(pts: tuple[tuple[float, float], ...]) -> float:
    n = len(pts)
    return 0.5 * sum(pts[i][0] * pts[(i + 1) % n][1] - pts[(i + 1) % n][0] * pts[i][1] for i in range(n))
