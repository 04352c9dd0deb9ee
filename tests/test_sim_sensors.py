"""Sonar and IR models against hand-computed geometry (seeded, deterministic)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.geometry import ir_ring_index_to_frontal, ring_bearings_rad
from drivers.sim.geometry2d import cast_rays, pack_world
from drivers.sim.ir import IrModel
from drivers.sim.robot import SimParams, SimRobot
from drivers.sim.sonar import SonarModel
from drivers.sim.world import Cylinder, Material, Wall, World, load_world

RING = 0.18
S0_BEARING = math.radians(11.25)  # ring index 0
QUIET = SimParams(sonar=SonarModel(crosstalk_p=0.0))  # geometry tests: no crosstalk


def world_of(*walls: Wall, cylinders: tuple[Cylinder, ...] = ()) -> World:
    return World(name="test", start=(0.0, 0.0, 0.0), walls=walls, cylinders=cylinders)


def wall(points: list[tuple[float, float]], material: Material = "smooth", closed: bool = False) -> Wall:
    return Wall(points=tuple(points), closed=closed, material=material)


def slanted_wall(incidence_deg: float, axis_range_m: float, material: Material) -> Wall:
    """A long straight wall that the axis of a sonar at the origin pointing along +x meets at
    ``axis_range_m`` with the given incidence (angle between the axis and the wall normal)."""
    a = math.radians(incidence_deg)
    hx, hy = axis_range_m, 0.0
    tx, ty = math.sin(a), math.cos(a)  # along the wall; its normal (-cos a, sin a) is `a` off the axis
    return wall([(hx - 5 * tx, hy - 5 * ty), (hx + 5 * tx, hy + 5 * ty)], material)


def robot_with_sonar0_at_origin(w: World, params: SimParams = QUIET, seed: int = 0) -> SimRobot:
    """Robot placed so sonar ring 0 sits at the origin, its axis along +x."""
    r = SimRobot(w, params, seed=seed)
    theta = -S0_BEARING
    cx = -RING * math.cos(theta + S0_BEARING)
    cy = -RING * math.sin(theta + S0_BEARING)
    r.set_pose(cx, cy, theta)
    sx, sy, a = r.sonar_pose(0)
    assert abs(sx) < 1e-12 and abs(sy) < 1e-12 and abs(a) < 1e-12
    return r


def shots(r: SimRobot, n: int = 60) -> list[float | None]:
    return [r.fire_sonar(0) for _ in range(n)]


# --- geometry kernels ------------------------------------------------------------------------------------------

def test_cast_rays_head_on_and_incidence() -> None:
    pk = pack_world(world_of(wall([(2.0, -3.0), (2.0, 3.0)], "styrofoam"), cylinders=(Cylinder((-2.0, 0.0), 0.5,
                                                                                                  "smooth"),)))
    ox = np.zeros(3)
    oy = np.zeros(3)
    ang = np.array([0.0, math.radians(30.0), math.pi])
    dist, inc, mat, sid = cast_rays(ox, oy, ang, pk.segs, pk.seg_mat, pk.cyls, pk.cyl_mat, math.inf)
    assert dist[0] == pytest.approx(2.0)
    assert inc[0] == pytest.approx(0.0, abs=1e-9)
    assert dist[1] == pytest.approx(2.0 / math.cos(math.radians(30.0)))
    assert inc[1] == pytest.approx(math.radians(30.0))
    assert mat[0] == 1 and sid[0] == 0
    assert dist[2] == pytest.approx(1.5) and mat[2] == 0 and sid[2] == 1 and inc[2] == pytest.approx(0.0, abs=1e-9)


def test_cast_rays_miss_is_inf() -> None:
    pk = pack_world(world_of(wall([(2.0, -1.0), (2.0, 1.0)])))
    dist, _, mat, sid = cast_rays(np.zeros(1), np.zeros(1), np.array([math.pi / 2]), pk.segs, pk.seg_mat,
                                    pk.cyls, pk.cyl_mat, math.inf)
    assert math.isinf(dist[0]) and sid[0] == -1 and mat[0] == -1


# --- sonar -----------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("material", ["smooth", "styrofoam"])
def test_head_on_wall_reads_true_range_within_noise(material: Material) -> None:
    r = robot_with_sonar0_at_origin(world_of(wall([(1.5, -3.0), (1.5, 3.0)], material)))
    readings = shots(r)
    assert all(x is not None for x in readings)
    vals = np.array(readings, dtype=float)
    sigma = 0.01 + 0.01 * 1.5
    assert abs(np.median(vals) - 1.5) < 0.02
    assert np.all(np.abs(vals - 1.5) < 5 * sigma)
    assert r.true_sonar_ranges()[0] == pytest.approx(1.5)


def test_smooth_wall_at_45_deg_misses() -> None:
    r = robot_with_sonar0_at_origin(world_of(slanted_wall(45.0, 1.2, "smooth")))
    assert r.true_sonar_ranges()[0] == pytest.approx(1.2)
    assert shots(r) == [None] * 60


def test_smooth_wall_at_45_deg_in_a_room_misses_or_overestimates() -> None:
    # the same slanted wall closing a room: the mirrored beam can come back over a longer path
    room = wall([(-1.0, -2.5), (3.0, -2.5), (3.0, 2.5), (-1.0, 2.5)], "styrofoam", closed=True)
    r = robot_with_sonar0_at_origin(world_of(room, wall([(0.0, 1.2), (2.4, -1.2)], "smooth")))
    assert r.true_sonar_ranges()[0] == pytest.approx(1.2)
    readings = shots(r)
    assert all(x is None or x > 1.2 + 0.3 for x in readings)
    assert any(x is not None for x in readings)  # the two-bounce echo is heard


def test_styrofoam_wall_at_45_deg_hits_near_true_range() -> None:
    r = robot_with_sonar0_at_origin(world_of(slanted_wall(45.0, 1.2, "styrofoam")))
    readings = shots(r)
    assert all(x is not None for x in readings)
    vals = np.array(readings, dtype=float)
    # the nearest part of the cone answers first: between the cone-edge range and the axis range
    edge = 1.2 * math.cos(math.radians(45.0)) / math.cos(math.radians(45.0 - 12.5))
    assert np.all(vals > edge - 0.08)
    assert np.all(vals < 1.2 + 0.1)


def test_concave_smooth_corner_returns_strongly() -> None:
    # two smooth walls meeting at (1.5, 0) at right angles, each at 45 deg to the sonar axis
    corner = wall([(0.5, 1.0), (1.5, 0.0), (0.5, -1.0)], "smooth")
    r = robot_with_sonar0_at_origin(world_of(corner))
    model = QUIET.sonar
    got = [r.fire_sonar_detail(0) for _ in range(60)]
    assert all(x is not None for x, _ in got)
    vals = np.array([x for x, _ in got], dtype=float)
    assert abs(np.median(vals) - 1.5) < 0.05
    assert min(s for _, s in got) >= model.threshold_hi  # a strong (always detected) echo
    # one of those walls alone at the same 45 deg: no echo (the corner made the return)
    r1 = robot_with_sonar0_at_origin(world_of(wall([(0.5, 1.0), (1.5, 0.0)], "smooth")))
    assert all(x is None for x in shots(r1, 20))


def test_smooth_wall_critical_angle() -> None:
    # inside the cone (small incidence): heard; well beyond it: missed
    near = robot_with_sonar0_at_origin(world_of(slanted_wall(8.0, 1.0, "smooth")))
    assert all(x is not None and abs(x - 1.0) < 0.1 for x in shots(near, 30))
    far = robot_with_sonar0_at_origin(world_of(slanted_wall(30.0, 1.0, "smooth")))
    assert sum(x is not None for x in shots(far, 30)) <= 3


def test_minimum_range_gives_the_multiple_echo() -> None:
    r = robot_with_sonar0_at_origin(world_of(wall([(0.08, -3.0), (0.08, 3.0)], "styrofoam")))
    vals = np.array(shots(r, 30), dtype=float)
    assert np.all(vals >= QUIET.sonar.min_range_m)
    assert abs(np.median(vals) - 0.16) < 0.03  # the second multiple of 8 cm


def test_beyond_max_range_is_no_echo() -> None:
    r = robot_with_sonar0_at_origin(world_of(wall([(7.0, -9.0), (7.0, 9.0)], "styrofoam")))
    assert shots(r, 10) == [None] * 10


def test_crosstalk_gives_shorter_readings() -> None:
    w = world_of(wall([(2.0, -3.0), (2.0, 3.0)], "styrofoam"))
    always = SimParams(sonar=SonarModel(crosstalk_p=1.0))
    vals = np.array(shots(robot_with_sonar0_at_origin(w, always), 40), dtype=float)
    assert np.all(vals < 2.0) and np.all(vals >= 0.15)
    assert np.std(vals) > 0.2
    # at the default rate, crosstalk is occasional: a few shorter readings, never longer ones
    default = robot_with_sonar0_at_origin(w, SimParams(), seed=3)
    dv = np.array(shots(default, 400), dtype=float)
    short = np.mean(dv < 2.0 - 0.15)
    assert 0.0 < short < 0.1
    assert np.all(dv < 2.0 + 0.15)


def test_seeded_sonar_is_deterministic() -> None:
    w = load_world("bu-lab")
    a = SimRobot(w, seed=5)
    b = SimRobot(w, seed=5)
    ra = [a.fire_sonar(k % 16) for k in range(64)]
    rb = [b.fire_sonar(k % 16) for k in range(64)]
    assert ra == rb
    c = SimRobot(w, seed=6)
    assert [c.fire_sonar(k % 16) for k in range(64)] != ra


def test_ring_radius_is_configurable() -> None:
    w = world_of(wall([(2.0, -3.0), (2.0, 3.0)], "styrofoam"))
    for radius in (0.18, 0.25):
        r = SimRobot(w, SimParams(ring_radius_m=radius), seed=0)
        r.set_pose(0.0, 0.0, -S0_BEARING)
        assert r.true_sonar_ranges()[0] == pytest.approx(2.0 - radius)


def test_true_sonar_ranges_ring_order() -> None:
    r = SimRobot(load_world("bu-lab"), seed=0)
    r.set_pose(1.0, 1.0, 0.0)
    true = r.true_sonar_ranges()
    bearings = ring_bearings_rad()
    # hand-computed: intersect each axis with the six walls of the L (notch: x >= 2.2 and y >= 1.2)
    for k in (0, 4, 8, 12, 15):
        a = bearings[k]
        sx, sy = 1.0 + RING * math.cos(a), 1.0 + RING * math.sin(a)
        cands = []
        if math.cos(a) > 1e-9:
            t = (3.5 - sx) / math.cos(a)
            if 0 <= sy + t * math.sin(a) <= 1.2:
                cands.append(t)
            t = (2.2 - sx) / math.cos(a)
            if 1.2 <= sy + t * math.sin(a) <= 2.0:
                cands.append(t)
        if math.cos(a) < -1e-9:
            cands.append((0.0 - sx) / math.cos(a))
        if math.sin(a) > 1e-9:
            t = (2.0 - sy) / math.sin(a)
            if sx + t * math.cos(a) <= 2.2:
                cands.append(t)
            t = (1.2 - sy) / math.sin(a)
            if 2.2 <= sx + t * math.cos(a) <= 3.5:
                cands.append(t)
        if math.sin(a) < -1e-9:
            cands.append((0.0 - sy) / math.sin(a))
        assert true[k] == pytest.approx(min(c for c in cands if c > 0)), k


# --- IR --------------------------------------------------------------------------------------------------------

NO_NOISE = SimParams(ir=IrModel(noise_counts=0.0))


def test_ir_nothing_near_reads_zero() -> None:
    r = SimRobot(world_of(wall([(3.0, -3.0), (3.0, 3.0)])), NO_NOISE, seed=0)
    r.set_pose(0.0, 0.0, 0.0)
    assert r.ir_values().dtype == np.uint8
    assert not r.ir_values().any()


def test_ir_head_on_wall_value_and_monotone() -> None:
    r = SimRobot(world_of(wall([(1.0, -3.0), (1.0, 3.0)])), NO_NOISE, seed=0)
    prev = -1
    for gap in (0.28, 0.2, 0.1, 0.05, 0.0):
        r.set_pose(1.0 - 0.178 - gap - 1e-9, 0.0, 0.0)
        v = r.ir_values()
        front = int(max(v[0], v[15]))
        assert front > prev  # larger = nearer
        prev = front
        assert v[0] == v[15]  # symmetric about the heading
        assert v[7] == v[8] == 0  # the rear sees nothing
    r.set_pose(1.0 - 0.178 - 0.1, 0.0, 0.0)
    axis_gap = 0.1 / math.cos(math.radians(11.25)) + 0.178 / math.cos(math.radians(11.25)) - 0.178
    expected = 255 * (1 - axis_gap / 0.3) * (0.6 + 0.4 * math.cos(math.radians(11.25 - 5.0)))
    assert abs(int(r.ir_values()[0]) - expected) <= 6


@pytest.mark.parametrize("ir_number", range(1, 9))
def test_the_frontal_ir_nearest_the_wall_fires_first(ir_number: int) -> None:
    """A wall approached at a slant: the IR whose axis is closest to the wall normal reads highest."""
    bearing = math.radians(78.75 - 22.5 * (ir_number - 1))
    # wall perpendicular to that IR's axis, 10 cm from the body
    d = 0.178 + 0.10
    nx, ny = math.cos(bearing), math.sin(bearing)
    px, py = d * nx, d * ny
    w = world_of(wall([(px - 3 * ny, py + 3 * nx), (px + 3 * ny, py - 3 * nx)], "styrofoam"))
    r = SimRobot(w, NO_NOISE, seed=0)
    r.set_pose(0.0, 0.0, 0.0)
    v = r.ir_values()
    frontal = {ir_ring_index_to_frontal(k): int(v[k]) for k in range(16) if ir_ring_index_to_frontal(k)}
    best = max(frontal, key=lambda n: frontal[n])
    assert best == ir_number
    assert frontal[best] > 100


def test_bu_lab_calibration_resembles_paper_figures_4_and_5() -> None:
    """Regression guard for the calibration (full figures: ``python -m benchmarks sim_sensors``):
    single raw sonars overestimate on average and are noisy; min(S4, S5) is far better, within 10-35 cm."""
    world = load_world("bu-lab")
    r = SimRobot(world, seed=11)
    rng = np.random.default_rng(11)
    s4: list[float] = []
    s5: list[float] = []
    true: list[float] = []
    approaches = 0
    while approaches < 60:
        x, y, th = rng.uniform(0.2, 3.3), rng.uniform(0.2, 1.8), rng.uniform(-math.pi, math.pi)
        if x > 2.0 and y > 1.0:
            continue  # the notch of the L
        try:
            r.set_pose(x, y, th)
        except ValueError:
            continue
        if r.true_distance_ahead() < 0.5:
            continue
        approaches += 1
        while r.true_distance_ahead() > 0.1 and r.true_free_travel() > 0.05:
            a, b = r.fire_sonar(0), r.fire_sonar(15)
            s4.append(6.0 if a is None else a)
            s5.append(6.0 if b is None else b)
            true.append(r.true_distance_ahead())
            x, y, th = r.true_pose()
            step = min(0.2, r.true_free_travel() - 0.02)
            try:
                r.set_pose(x + step * math.cos(th), y + step * math.sin(th), th)
            except ValueError:
                break  # grazing a corner: end this approach
    e4 = np.array(s4) - np.array(true)
    e5 = np.array(s5) - np.array(true)
    em = np.minimum(s4, s5) - np.array(true)
    assert len(true) > 200
    assert np.mean(e4) > 0.1 and np.mean(e5) > 0.1  # overestimates dominate the single sonars
    # (the full calibration run gives 0.40 for this ratio)
    assert np.mean(np.abs(em)) < 0.6 * min(np.mean(np.abs(e4)), np.mean(np.abs(e5)))
    assert 0.10 < np.mean(np.abs(em)) < 0.35
