"""World files: the built-in worlds and every validation error, each naming the file and the place."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from drivers.errors import WorldError
from drivers.sim.world import builtin_worlds, load_world, parse_world

GOOD = """
name = "t"
[robot]
start = [0.5, 0.5, 0.0]
[[walls]]
points = [[0.0, 0.0], [3.0, 0.0], [3.0, 2.0], [0.0, 2.0]]
closed = true
material = "smooth"
[[cylinders]]
center = [2.0, 1.0]
radius = 0.1
material = "styrofoam"
[[floor_marks]]
points = [[1.0, 0.2], [1.0, 1.8]]
width_m = 0.05
"""


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "w.toml"
    p.write_text(text)
    return p


def test_good_file_round_trips(tmp_path: Path) -> None:
    w = load_world(_write(tmp_path, GOOD))
    assert w.name == "t"
    assert w.start == (0.5, 0.5, 0.0)
    assert len(w.walls) == 1 and w.walls[0].closed and w.walls[0].material == "smooth"
    assert len(w.walls[0].segments()) == 4
    assert w.cylinders[0].material == "styrofoam" and w.cylinders[0].radius == 0.1
    assert w.floor_marks[0].width_m == 0.05


def test_builtins_load_by_name() -> None:
    assert set(builtin_worlds()) == {"bu-lab", "office", "corridor"}
    for name in builtin_worlds():
        w = load_world(name)
        assert w.name == name
        segs, _ = w.segment_array()
        assert segs.shape[1] == 4 and len(segs) >= 4


def test_office_has_boxes_and_cylinders_corridor_has_doorway() -> None:
    office = load_world("office")
    assert len(office.cylinders) >= 2
    assert sum(1 for w in office.walls if w.closed) >= 3  # room + boxes
    corridor = load_world("corridor")
    segs, _ = corridor.segment_array()
    # the doorway: a gap in the corridor's upper wall (y = 1.6) between x = 3.5 and 4.4
    upper = segs[np.isclose(segs[:, 1], 1.6) & np.isclose(segs[:, 3], 1.6)]
    covered = [(min(s[0], s[2]), max(s[0], s[2])) for s in upper]
    assert not any(a < 3.95 < b for a, b in covered)


def _turn_deg(a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]) -> float:
    cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
    return math.copysign(90.0, cross)


def test_bu_lab_is_l_shaped_about_2_by_3_5_with_one_convex_corner_and_60_percent_styrofoam() -> None:
    w = load_world("bu-lab")
    x0, y0, x1, y1 = w.bounds()
    assert 3.2 <= x1 - x0 <= 3.8 and 1.8 <= y1 - y0 <= 2.2
    segs, mats = w.segment_array()
    # the walls chain into one closed loop: list its vertices in order
    loop = [tuple(segs[0, :2])] + [tuple(s[2:]) for s in segs]
    assert np.allclose(loop[0], loop[-1])
    verts = loop[:-1]
    turns = [_turn_deg(verts[i - 1], verts[i], verts[(i + 1) % len(verts)]) for i in range(len(verts))]
    assert len(verts) == 6
    # counter-clockwise loop: left turns are concave corners seen from inside, right turns convex
    assert sorted(turns) == [-90.0] + [90.0] * 5
    lengths = np.hypot(segs[:, 2] - segs[:, 0], segs[:, 3] - segs[:, 1])
    frac = lengths[mats == 1].sum() / lengths.sum()
    assert 0.55 <= frac <= 0.68


@pytest.mark.parametrize(
    ("text", "place"),
    [
        (GOOD.replace('name = "t"', 'name = "t"\ncolour = "red"'), "colour"),
        (GOOD.replace("start = [0.5, 0.5, 0.0]", "start = [0.5, 0.5, 0.0]\nspeed = 1"), "robot.speed"),
        (GOOD.replace('closed = true\nmaterial = "smooth"', 'closed = true\nmaterial = "smooth"\nheight = 1'),
         "walls[0].height"),
        (GOOD.replace("radius = 0.1", "radius = 0.1\nheight = 1"), "cylinders[0].height"),
        (GOOD.replace("width_m = 0.05", "width_m = 0.05\ncolor = 1"), "floor_marks[0].color"),
    ],
)
def test_unknown_keys_are_named(tmp_path: Path, text: str, place: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(WorldError) as err:
        load_world(path)
    assert str(path) in str(err.value)
    assert f"{place}: unknown key" in str(err.value)


@pytest.mark.parametrize(
    ("old", "new", "place"),
    [
        ('name = "t"', "name = 3", "name"),
        ("start = [0.5, 0.5, 0.0]", 'start = [0.5, "a", 0.0]', "robot.start[1]"),
        ("start = [0.5, 0.5, 0.0]", "start = [0.5, 0.5]", "robot.start"),
        ("closed = true", 'closed = "yes"', "walls[0].closed"),
        ("[[0.0, 0.0], [3.0, 0.0],", "[[0.0, 0.0], [3.0, true],", "walls[0].points[1][1]"),
        ("[[0.0, 0.0], [3.0, 0.0],", "[[0.0, 0.0], [3.0],", "walls[0].points[1]"),
        ("radius = 0.1", "radius = -0.1", "cylinders[0].radius"),
        ("radius = 0.1", 'radius = "big"', "cylinders[0].radius"),
        ("center = [2.0, 1.0]", "center = 2.0", "cylinders[0].center"),
        ("width_m = 0.05", "width_m = 0", "floor_marks[0].width_m"),
    ],
)
def test_wrong_types_are_named(tmp_path: Path, old: str, new: str, place: str) -> None:
    assert old in GOOD
    path = _write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(WorldError) as err:
        load_world(path)
    assert str(err.value).startswith(f"{path}: {place}: ")


def test_closed_polygon_with_too_few_points(tmp_path: Path) -> None:
    text = GOOD.replace("[[0.0, 0.0], [3.0, 0.0], [3.0, 2.0], [0.0, 2.0]]", "[[0.0, 0.0], [3.0, 0.0]]")
    with pytest.raises(WorldError, match=r"walls\[0\]\.points: needs at least 3 points"):
        load_world(_write(tmp_path, text))


def test_closed_polygon_repeating_its_first_point(tmp_path: Path) -> None:
    text = GOOD.replace("[3.0, 2.0], [0.0, 2.0]]", "[3.0, 2.0], [0.0, 2.0], [0.0, 0.0]]")
    with pytest.raises(WorldError, match=r"walls\[0\]\.points: closed polygon repeats its first point"):
        load_world(_write(tmp_path, text))


def test_second_wall_error_names_its_index(tmp_path: Path) -> None:
    text = GOOD + '\n[[walls]]\npoints = [[2.5, 1.5], [2.8, 1.5]]\nmaterial = "glass"\n'
    with pytest.raises(WorldError, match=r"walls\[1\]\.material: unknown material 'glass'"):
        load_world(_write(tmp_path, text))


def test_open_wall_needs_two_points(tmp_path: Path) -> None:
    text = GOOD + "\n[[walls]]\npoints = [[2.5, 1.5]]\n"
    with pytest.raises(WorldError, match=r"walls\[1\]\.points: needs at least 2 points"):
        load_world(_write(tmp_path, text))


def test_robot_start_on_a_wall(tmp_path: Path) -> None:
    text = GOOD.replace("start = [0.5, 0.5, 0.0]", "start = [0.1, 0.5, 0.0]")
    with pytest.raises(WorldError, match=r"robot\.start: .*overlaps walls\[0\] segment 3"):
        load_world(_write(tmp_path, text))


def test_robot_start_outside_room_but_crossing_wall(tmp_path: Path) -> None:
    text = GOOD.replace("start = [0.5, 0.5, 0.0]", "start = [3.05, 1.0, 0.0]")
    with pytest.raises(WorldError, match=r"robot\.start: .*overlaps walls\[0\]"):
        load_world(_write(tmp_path, text))


def test_robot_start_inside_a_cylinder(tmp_path: Path) -> None:
    text = GOOD.replace("start = [0.5, 0.5, 0.0]", "start = [2.0, 1.0, 0.0]")
    with pytest.raises(WorldError, match=r"robot\.start: .*overlaps cylinders\[0\]"):
        load_world(_write(tmp_path, text))


def test_robot_start_inside_a_box_in_the_room(tmp_path: Path) -> None:
    box = '\n[[walls]]\npoints = [[1.0, 0.5], [2.5, 0.5], [2.5, 1.8], [1.0, 1.8]]\nclosed = true\n'
    text = GOOD.replace("start = [0.5, 0.5, 0.0]", "start = [1.5, 1.2, 0.0]").replace("center = [2.0, 1.0]",
                                                                                      "center = [0.5, 1.5]")
    load_world(_write(tmp_path, text))  # fine without the box
    with pytest.raises(WorldError, match=r"robot\.start: .*inside the closed wall walls\[1\]"):
        load_world(_write(tmp_path, text + box))


def test_missing_robot_start(tmp_path: Path) -> None:
    text = GOOD.replace("start = [0.5, 0.5, 0.0]", "")
    with pytest.raises(WorldError, match=r"robot\.start: missing"):
        load_world(_write(tmp_path, text))


def test_bad_toml_names_the_file(tmp_path: Path) -> None:
    path = _write(tmp_path, "name = \n")
    with pytest.raises(WorldError, match="not valid TOML") as err:
        load_world(path)
    assert str(path) in str(err.value)


def test_unknown_name_lists_builtins() -> None:
    with pytest.raises(WorldError, match="bu-lab, office, corridor"):
        load_world("no-such-world")


def test_parse_world_uses_source_name() -> None:
    with pytest.raises(WorldError, match=r"^mine\.toml: name: "):
        parse_world(GOOD.replace('name = "t"', 'name = ""'), source="mine.toml")
