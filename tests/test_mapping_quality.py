"""Map quality against ground truth: perfect, degraded and empty maps, and the truth raster."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mapping import OccupancyGrid, map_quality, rasterize_truth, score_cells
from mapping.quality import dilate

RES = 0.05
ORIGIN = (-0.5, -0.5)
SHAPE = (60, 80)  # 4 m x 3 m
ROOM = np.array([[0.0, 0.0, 3.0, 0.0], [3.0, 0.0, 3.0, 2.0], [3.0, 2.0, 0.0, 2.0], [0.0, 2.0, 0.0, 0.0]])
PILLAR = np.array([[2.0, 1.0, 0.2]])


def perfect_map() -> tuple[np.ndarray, np.ndarray]:
    """Truth-occupied cells +1, the room's inside -1, the outside unobserved."""
    _, occ = rasterize_truth(SHAPE, ORIGIN, RES, ROOM, PILLAR)
    xc = ORIGIN[0] + (np.arange(SHAPE[1]) + 0.5) * RES
    yc = ORIGIN[1] + (np.arange(SHAPE[0]) + 0.5) * RES
    inside = (xc[None, :] > 0) & (xc[None, :] < 3) & (yc[:, None] > 0) & (yc[:, None] < 2)
    values = np.where(occ, 1.0, np.where(inside, -1.0, 0.0)).astype(np.float32)
    return values, occ | inside


def test_truth_raster_walls_and_solid_circle() -> None:
    wall, occ = rasterize_truth(SHAPE, ORIGIN, RES, ROOM, PILLAR)
    # Room perimeter: 2 * (60 + 40) cells give or take the corners; the pillar's rim about 2*pi*0.2/0.05 cells.
    assert 190 <= np.count_nonzero(wall) <= 260
    col, row = int((2.0 - ORIGIN[0]) / RES), int((1.0 - ORIGIN[1]) / RES)
    assert occ[row, col] and not wall[row, col]  # inside the pillar: occupied, not a wall cell
    col, row = int((1.0 - ORIGIN[0]) / RES), int((0.0 - ORIGIN[1]) / RES)
    assert wall[row, col] and not wall[row + 2, col]
    assert (wall <= occ).all()


def test_perfect_map_scores_one() -> None:
    values, observed = perfect_map()
    q = score_cells(values, observed, ORIGIN, RES, ROOM, PILLAR)
    assert q.cell_accuracy == 1.0 and q.wall_coverage == 1.0
    assert q.occupied_precision == 1.0 and q.free_accuracy == 1.0 and q.observed_wall_coverage == 1.0
    assert q.classified_cells == np.count_nonzero(observed) and q.truth_wall_cells > 0
    assert "acc  1.000" in q.as_row()


def test_degraded_maps_score_lower() -> None:
    values, observed = perfect_map()
    # Horns: half the bottom wall reads free.
    holes = values.copy()
    bottom = int((0.0 - ORIGIN[1]) / RES)
    half = slice(int((0.0 - ORIGIN[0]) / RES), int((1.5 - ORIGIN[0]) / RES))
    holes[bottom - 1 : bottom + 2, half] = -1.0
    q = score_cells(holes, observed, ORIGIN, RES, ROOM, PILLAR)
    assert q.cell_accuracy < 1.0 and q.free_accuracy < 1.0
    assert 0.75 < q.wall_coverage < 0.95
    # The whole map shifted by three cells diagonally: walls missed, occupied cells in free space.
    shifted = np.roll(values, (3, 3), axis=(0, 1))
    q2 = score_cells(shifted, np.roll(observed, (3, 3), axis=(0, 1)), ORIGIN, RES, ROOM, PILLAR)
    assert q2.wall_coverage < 0.2 and q2.occupied_precision < 0.2 and q2.cell_accuracy < q.cell_accuracy
    # One cell of blur is tolerated by default and not with tolerance 0.
    blurred = np.where(dilate(values > 0, 1), 1.0, values).astype(np.float32)
    assert score_cells(blurred, observed, ORIGIN, RES, ROOM, PILLAR).cell_accuracy == 1.0
    assert score_cells(blurred, observed, ORIGIN, RES, ROOM, PILLAR, tolerance_cells=0).cell_accuracy < 1.0
    # Random noise hurts accuracy roughly in proportion.
    rng = np.random.default_rng(0)
    noisy = np.where(observed & (rng.random(values.shape) < 0.2), -values, values).astype(np.float32)
    q3 = score_cells(noisy, observed, ORIGIN, RES, ROOM, PILLAR)
    assert 0.7 < q3.cell_accuracy < 0.9


def test_empty_grid_and_map_quality_on_a_grid() -> None:
    g = OccupancyGrid(4.0, 3.0, RES, origin_m=ORIGIN)
    q = map_quality(g, ROOM, PILLAR)
    assert math.isnan(q.cell_accuracy) and q.wall_coverage == 0.0 and q.classified_cells == 0
    ring = np.deg2rad(11.25 + 22.5 * np.arange(16))
    g.integrate((1.0, 1.0, 0.0), np.full(16, 0.7), ring)
    q = map_quality(g, ROOM, PILLAR)
    assert q.classified_cells > 0 and q.free_accuracy > 0.9
    assert q.wall_coverage < 0.2 and q.observed_wall_coverage <= 1.0


def test_bad_arguments() -> None:
    values, observed = perfect_map()
    with pytest.raises(ValueError, match="shape"):
        score_cells(values, observed[:, :-1], ORIGIN, RES, ROOM)
    with pytest.raises(ValueError, match="tolerance"):
        score_cells(values, observed, ORIGIN, RES, ROOM, tolerance_cells=-1)


def test_free_space_behind_a_wall_is_wrong_with_a_seed() -> None:
    """Paper 000's horns: free space painted through the wall. Off the walls it used to count as right; with the
    robot's start as the seed only the room's inside is truly free."""
    from mapping import reachable_free_space

    values, observed = perfect_map()
    _, occ = rasterize_truth(SHAPE, ORIGIN, RES, ROOM, PILLAR)
    inside = reachable_free_space(occ, ORIGIN, RES, (1.0, 1.0))
    # the room's inside minus the pillar: about 3 m x 2 m of 5 cm cells, less the walls and the pillar
    assert 2000 < np.count_nonzero(inside) < 2400 and not (inside & occ).any()
    col, row = int((-0.3 - ORIGIN[0]) / RES), int((1.0 - ORIGIN[1]) / RES)
    assert not inside[row, col]  # outside the left wall
    assert score_cells(values, observed, ORIGIN, RES, ROOM, PILLAR, free_space_seed_m=(1.0, 1.0)).cell_accuracy == 1.0
    # a horn: a strip of free cells through the left wall and 0.4 m beyond it
    horn = values.copy()
    obs = observed.copy()
    r0, r1 = int((0.9 - ORIGIN[1]) / RES), int((1.1 - ORIGIN[1]) / RES)
    c0, c1 = int((-0.4 - ORIGIN[0]) / RES), int((0.05 - ORIGIN[0]) / RES)
    horn[r0:r1, c0:c1] = -1.0
    obs[r0:r1, c0:c1] = True
    open_world = score_cells(horn, obs, ORIGIN, RES, ROOM, PILLAR)
    closed = score_cells(horn, obs, ORIGIN, RES, ROOM, PILLAR, free_space_seed_m=(1.0, 1.0))
    strip = np.zeros(SHAPE, dtype=np.bool_)
    strip[r0:r1, c0:c1] = True
    xc = ORIGIN[0] + (np.arange(SHAPE[1]) + 0.5) * RES
    behind = strip & (xc[None, :] < 0.0) & ~occ  # the strip's cells behind the wall (cell centres x < 0)
    assert open_world.leaked_free_cells == 0 and closed.leaked_free_cells == np.count_nonzero(behind) >= 5 * 7
    assert closed.free_accuracy < open_world.free_accuracy and closed.cell_accuracy < open_world.cell_accuracy
    assert closed.wall_coverage == open_world.wall_coverage < 1.0  # the wall cells of the horn read free
    with pytest.raises(ValueError, match="outside the grid"):
        score_cells(values, observed, ORIGIN, RES, ROOM, PILLAR, free_space_seed_m=(9.0, 9.0))
    with pytest.raises(ValueError, match="wall"):
        score_cells(values, observed, ORIGIN, RES, ROOM, PILLAR, free_space_seed_m=(2.0, 1.0))  # in the pillar
