"""OccupancyGrid geometry, the Gaussian and log-odds sensor models, and the numba kernel against numpy."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mapping import GaussianSensorModel, LogOddsSensorModel, OccupancyGrid
from mapping.approx import FAST_ANGULAR_TOL, gaussian_coefficients, half_tanh_coefficients
from mapping.kernels import paint_logodds_ring
from mapping.sensor_models import paint_gaussian_numpy

RING = np.deg2rad(11.25 + 22.5 * np.arange(16))


def axis_profile(grid: OccupancyGrid, y: float, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Values and observed flags of the cells containing the points ``(x, y)``."""
    cols, rows = grid.world_to_cell(xs, np.full_like(xs, y))
    return grid.values[rows, cols], grid.observed[rows, cols]


# --- geometry -------------------------------------------------------------------------------------------------


def test_shape_dtypes_and_origin() -> None:
    g = OccupancyGrid(3.0, 2.0, 0.1, origin_m=(-1.0, 0.5))
    assert g.shape == (20, 30) and (g.width, g.height) == (30, 20)
    assert g.values.shape == (20, 30) and g.values.dtype == np.float32
    assert g.observed.shape == (20, 30) and g.observed.dtype == np.bool_
    assert not g.observed.any() and not g.values.any()
    # Cell (0, 0) is at the origin; column grows with x, row with y.
    assert g.world_to_cell(-1.0 + 1e-9, 0.5 + 1e-9) == (0, 0)
    assert g.world_to_cell(-1.0 + 0.25, 0.5 + 0.05) == (2, 0)
    assert g.world_to_cell(-1.0 + 0.05, 0.5 + 0.35) == (0, 3)
    assert g.cell_to_world(0, 0) == pytest.approx((-0.95, 0.55))
    with pytest.raises(ValueError, match=r"writeable|read-only"):
        g.values[0, 0] = 1.0


def test_world_cell_inverse_scalars_and_arrays() -> None:
    g = OccupancyGrid(4.0, 3.0, 0.05, origin_m=(-2.3, 1.7))
    rng = np.random.default_rng(3)
    cols = rng.integers(-5, g.width + 5, 200)
    rows = rng.integers(-5, g.height + 5, 200)
    x, y = g.cell_to_world(cols, rows)
    c2, r2 = g.world_to_cell(x, y)
    assert np.array_equal(c2, cols) and np.array_equal(r2, rows)
    # Any point maps to a cell whose centre is within half a cell.
    px = rng.uniform(-2.3, 1.7, 200)
    py = rng.uniform(1.7, 4.7, 200)
    pc, pr = g.world_to_cell(px, py)
    cx, cy = g.cell_to_world(pc, pr)
    assert np.all(np.abs(cx - px) <= 0.025 + 1e-12) and np.all(np.abs(cy - py) <= 0.025 + 1e-12)
    assert isinstance(g.world_to_cell(0.0, 2.0)[0], int)
    assert isinstance(g.cell_to_world(3, 4)[0], float)
    inside = g.contains(np.array([0, g.width, -1]), np.array([0, 0, 0]))
    assert inside.tolist() == [True, False, False]


def test_bad_construction_and_arguments() -> None:
    with pytest.raises(ValueError, match="resolution_m"):
        OccupancyGrid(1.0, 1.0, 0.0)
    with pytest.raises(ValueError, match="max_range_m"):
        OccupancyGrid(1.0, 1.0, 0.1, max_range_m=-1.0)
    with pytest.raises(ValueError, match="model"):
        OccupancyGrid(1.0, 1.0, 0.1, model="gaussian")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="beam_half_width_rad"):
        GaussianSensorModel(beam_half_width_rad=2.0)
    with pytest.raises(ValueError, match="p_hit"):
        LogOddsSensorModel(p_hit=0.3)
    g = OccupancyGrid(1.0, 1.0, 0.1)
    with pytest.raises(ValueError, match="3 ranges but 2 bearings"):
        g.integrate((0.0, 0.0, 0.0), [1.0, 1.0, 1.0], [0.0, 1.0])
    with pytest.raises(ValueError, match="pose"):
        g.integrate((0.0, math.nan, 0.0), [1.0], [0.0])


# --- the Gaussian model ---------------------------------------------------------------------------------------


def test_gaussian_shape_free_before_occupied_at_unknown_beyond() -> None:
    g = OccupancyGrid(6.0, 2.0, 0.05, origin_m=(-1.0, -1.025))  # the beam axis y = 0 runs through cell centres
    g.integrate((0.0, 0.0, 0.0), [2.0], [0.0])
    xs = np.arange(0.1, 4.9, 0.05) + 0.025
    v, obs = axis_profile(g, 0.0, xs)
    before = xs < 1.8
    assert obs[before].all() and (v[before] < 0).all()
    # Free space is a Gaussian centred on the sensor: strongest near it.
    assert v[0] < v[np.searchsorted(xs, 1.5)] < 0
    at = np.abs(xs - 2.0) <= 0.05
    assert (v[at] > 0.3).all()
    assert xs[np.argmax(v)] == pytest.approx(2.0, abs=0.05)
    beyond = xs > 2.2
    assert not obs[beyond].any() and (v[beyond] == 0).all()
    # Nothing behind the sensor or outside the beam's cone.
    assert not g.observed[:, : g.world_to_cell(-0.1, 0.0)[0]].any()
    col, row = g.world_to_cell(1.0, 0.6)  # 31° off the axis, the cone is ±15°
    assert not g.observed[row, col]


def test_gaussian_saturates_at_plus_minus_one() -> None:
    g = OccupancyGrid(4.0, 2.0, 0.05, origin_m=(-1.0, -1.0))
    for _ in range(60):
        g.integrate((0.0, 0.0, 0.0), [2.0], [0.0])
    v = g.values
    assert v.max() == 1.0 and v.min() == -1.0
    assert np.all((v >= -1.0) & (v <= 1.0))
    col, row = g.world_to_cell(2.0, 0.0)
    assert v[row, col] == 1.0
    col, row = g.world_to_cell(0.5, 0.0)
    assert v[row, col] == -1.0
    # Later information still moves a saturated cell (paper: "later information can move the values").
    g.integrate((0.0, 0.0, 0.0), [3.0], [0.0])
    col, row = g.world_to_cell(2.0, 0.0)
    assert g.values[row, col] < 1.0


def test_free_space_does_not_overwrite_the_obstacle() -> None:
    # Readings at the same range from a pose on the axis: the cells at the reading only ever go up.
    g = OccupancyGrid(4.0, 2.0, 0.05, origin_m=(-1.0, -1.0))
    g.integrate((0.0, 0.0, 0.0), [2.0], [0.0])
    col, row = g.world_to_cell(2.0, 0.0)
    first = g.values[row, col]
    assert first > 0
    g.integrate((0.0, 0.0, 0.0), [2.0], [0.0])
    assert g.values[row, col] > first


def test_max_range_reading_paints_free_but_no_obstacle() -> None:
    for reading in (3.0, 3.5, math.inf):
        g = OccupancyGrid(5.0, 2.0, 0.05, origin_m=(-1.0, -1.0), max_range_m=3.0)
        g.integrate((0.0, 0.0, 0.0), [reading], [0.0])
        assert g.values.max() <= 0.0, reading
        xs = np.arange(0.1, 2.8, 0.05) + 0.025
        v, obs = axis_profile(g, 0.025, xs)
        assert obs.all() and (v < 0).all(), reading
        v, obs = axis_profile(g, 0.025, np.array([3.3, 3.8]))
        assert not obs.any()


def test_invalid_readings_are_skipped() -> None:
    g = OccupancyGrid(4.0, 4.0, 0.05, origin_m=(-2.0, -2.0))
    g.integrate((0.0, 0.0, 0.0), [math.nan, 0.0, -1.0], [0.0, 1.0, 2.0])
    assert not g.observed.any()
    g.integrate((0.0, 0.0, 0.0), [math.nan, 1.0], [0.0, math.pi / 2])
    assert g.observed.any()
    assert not g.observed[:, g.world_to_cell(0.5, 0.0)[0] :].any()  # only the +y beam was painted


def test_ring_radius_offset_and_heading() -> None:
    g = OccupancyGrid(6.0, 6.0, 0.05, origin_m=(-3.0, -3.0))
    g.integrate((0.0, 0.0, math.pi / 2), [1.5], [0.0], ring_radius_m=0.5)  # beam along +y from (0, 0.5)
    ys = np.arange(0.0, 2.9, 0.05) + 0.025
    cols, rows = g.world_to_cell(np.full_like(ys, 0.025), ys)
    v = g.values[rows, cols]
    assert ys[np.argmax(v)] == pytest.approx(2.0, abs=0.05)
    assert not g.observed[rows[ys < 0.45], cols[ys < 0.45]].any()  # nothing inside the ring
    # A bearing in the robot frame adds to the heading: bearing -pi/2 at heading pi/2 looks along +x.
    g2 = OccupancyGrid(6.0, 6.0, 0.05, origin_m=(-3.0, -3.0))
    g2.integrate((0.0, 0.0, math.pi / 2), [1.5], [-math.pi / 2], ring_radius_m=0.5)
    v2, _ = axis_profile(g2, 0.025, np.arange(0.0, 2.9, 0.05) + 0.025)
    assert (np.arange(0.0, 2.9, 0.05) + 0.025)[np.argmax(v2)] == pytest.approx(2.0, abs=0.05)


def wall_reading(sx: float, sy: float, angle: float, wall_x: float, half_width: float, max_range: float,
                 sonar: bool) -> float:
    """Range to the vertical wall ``x = wall_x``: along the beam axis (what the fused virtual sensors predict),
    or, with ``sonar``, to the nearest wall point inside the cone (what a sonar echo measures)."""
    a = math.remainder(angle, 2 * math.pi)
    off = max(0.0, abs(a) - half_width) if sonar else abs(a)
    if off >= math.pi / 2:
        return max_range
    return min(max_range, (wall_x - sx) / math.cos(off))


def paint_wall(model: GaussianSensorModel | LogOddsSensorModel, wall_x: float, sonar: bool) -> OccupancyGrid:
    g = OccupancyGrid(4.0, 4.0, 0.05, origin_m=(-1.0, -2.0), max_range_m=6.0, model=model)
    rng = np.random.default_rng(7)
    for _ in range(60):
        x, y, th = rng.uniform(-0.5, 1.0), rng.uniform(-1.0, 1.0), rng.uniform(-math.pi, math.pi)
        ranges = []
        for b in RING:
            ang = th + b
            sx, sy = x + 0.18 * math.cos(ang), y + 0.18 * math.sin(ang)
            ranges.append(wall_reading(sx, sy, ang, wall_x, model.beam_half_width_rad, 6.0, sonar))
        g.integrate((x, y, th), ranges, RING, ring_radius_m=0.18)
    return g


def ridge_offset_cells(g: OccupancyGrid, wall_x: float) -> np.ndarray:
    """Per row of the wall's middle stretch: centroid of the positive cells near the wall minus the wall's column."""
    wall_col = g.world_to_cell(wall_x, 0.0)[0]
    _, row_lo = g.world_to_cell(0.0, -0.8)
    _, row_hi = g.world_to_cell(0.0, 0.8)
    cols = np.arange(wall_col - 8, wall_col + 7)
    pos = np.clip(g.values[row_lo:row_hi, cols[0] : cols[-1] + 1], 0.0, None)
    assert (pos.sum(axis=1) > 0).all()
    return np.asarray((pos * cols).sum(axis=1) / pos.sum(axis=1) - wall_col)


@pytest.mark.parametrize(
    ("model", "sonar"),
    [
        (GaussianSensorModel(), True),
        (GaussianSensorModel(), False),
        (LogOddsSensorModel(), True),
        # Ray-like ranges belong with a ray-like beam: a wide flat arc at an axis range smears behind the wall.
        (LogOddsSensorModel(beam_half_width_rad=0.05), False),
    ],
    ids=["gaussian-sonar-cone", "gaussian-axis-range", "logodds-sonar-cone", "logodds-narrow-axis-range"],
)
def test_wall_seen_from_many_poses_converges_to_a_line(
    model: GaussianSensorModel | LogOddsSensorModel, sonar: bool
) -> None:
    # Cone echoes (raw sonar) come from the nearest wall point, so an oblique beam's arc lies in front of the
    # wall: the ridge sits up to a cell or two inside the room and nothing behind the wall is ever painted.
    # Axis ranges (what the fused sensors predict) put an oblique beam's arc across the wall; the part behind
    # it is never cleared by a later beam, so that ridge leans a little behind the wall instead.
    wall_x = 2.0 + 0.012
    g = paint_wall(model, wall_x, sonar)
    offset = ridge_offset_cells(g, wall_x)
    assert abs(float(np.median(offset))) <= 1.5, offset
    wall_col = g.world_to_cell(wall_x, 0.0)[0]
    _, row_lo = g.world_to_cell(0.0, -0.8)
    _, row_hi = g.world_to_cell(0.0, 0.8)
    assert (g.values[row_lo:row_hi, wall_col] > 0.2).all()
    assert (g.values[row_lo:row_hi, wall_col - 10] < 0).all()  # in front of the wall: free
    if sonar:
        assert np.all((offset >= -2.0) & (offset <= 0.5)), offset
        assert not g.observed[:, wall_col + 3 :].any()
    else:
        assert np.all(np.abs(offset) <= 2.5), offset


# --- the numba kernel against the numpy reference --------------------------------------------------------------


def test_kernel_matches_numpy_reference() -> None:
    model = GaussianSensorModel()
    g = OccupancyGrid(5.0, 4.0, 0.05, origin_m=(-2.5, -2.0), max_range_m=3.0, model=model)
    ref_v = np.zeros(g.shape, np.float32)
    ref_o = np.zeros(g.shape, np.bool_)
    rng = np.random.default_rng(11)
    for _ in range(8):
        pose = (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-4, 4))
        ranges = rng.uniform(0.05, 3.5, 16)
        g.integrate(pose, ranges, RING, ring_radius_m=0.18)
        paint_gaussian_numpy(ref_v, ref_o, g.origin_m, g.resolution_m, pose=pose, ranges_m=ranges,
                             bearings_rad=RING, ring_radius_m=0.18, max_range_m=3.0, model=model)
    # Cells on a beam's edge may fall either way by rounding; the kernel's polynomials differ from exact
    # exp/atan2 by ~1e-7 per cell (test_kernel_per_cell_error_against_exact_functions).
    assert np.count_nonzero(g.observed != ref_o) <= 3
    same = g.observed & ref_o
    assert np.abs(g.values[same] - ref_v[same]).max() < 2e-3
    assert np.abs(g.values[same] - ref_v[same]).mean() < 2e-4


@pytest.mark.parametrize(
    ("half_width", "free_sigma", "occ_sigma", "fast", "tol"),
    [
        (0.2618, 0.2, 0.12, True, 5e-7),  # the defaults: the fast path (one polynomial in sin^2 phi)
        (1.2, 0.2, 0.12, False, 5e-6),  # wide beam, narrow Gaussian: the general path (phi^2 polynomial + exp)
        (1.2, 0.6, 0.3, False, 5e-6),
        (1.55, 0.2, 0.12, False, 5e-6),  # almost a half-plane
        (0.05, 0.2, 0.12, True, 5e-7),
    ],
)
def test_kernel_per_cell_error_against_exact_functions(
    half_width: float, free_sigma: float, occ_sigma: float, fast: bool, tol: float
) -> None:
    # One reading at a time on a fresh grid (no saturation): every painted cell against exact exp/atan2.
    model = GaussianSensorModel(beam_half_width_rad=half_width, free_angular_sigma_rad=free_sigma,
                                occupied_angular_sigma_rad=occ_sigma)
    rng = np.random.default_rng(5)
    worst = 0.0
    n_cells = 0
    for k in range(16):
        g = OccupancyGrid(4.0, 4.0, 0.05, origin_m=(-2.0, -2.0), max_range_m=1.5, model=model)
        assert g._gauss is not None and g._gauss.fast is fast
        pose = (rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-4.0, 4.0))
        reading = (0.3, 1.0, 1.5, math.inf)[k % 4] if k < 8 else rng.uniform(0.05, 1.6)
        bearing = float(RING[k])
        g.integrate(pose, [reading], [bearing], ring_radius_m=0.18)
        ref_v = np.zeros(g.shape, np.float32)
        ref_o = np.zeros(g.shape, np.bool_)
        paint_gaussian_numpy(ref_v, ref_o, g.origin_m, g.resolution_m, pose=pose, ranges_m=np.array([reading]),
                             bearings_rad=np.array([bearing]), ring_radius_m=0.18, max_range_m=1.5, model=model)
        assert np.count_nonzero(g.observed != ref_o) <= 1  # a cell exactly on an edge may go either way
        assert not g.values[~g.observed].any()  # nothing outside the beam moved
        same = g.observed & ref_o
        n_cells += int(same.sum())
        worst = max(worst, float(np.abs(g.values[same].astype(np.float64) - ref_v[same]).max(initial=0.0)))
    assert n_cells > 300
    assert worst < tol, worst


def test_gaussian_coefficients_for_any_half_width() -> None:
    for half_width in np.linspace(0.01, math.pi / 2 - 1e-3, 23):
        for sigma in (0.03, 0.2, 1.0):
            gc = gaussian_coefficients(float(half_width), 0.75, sigma, sigma)
            assert gc.angular_error < (FAST_ANGULAR_TOL if gc.fast else 3e-6), (half_width, sigma, gc)
            assert np.all(np.isfinite(gc.coef))
    default = GaussianSensorModel()
    gc = gaussian_coefficients(default.beam_half_width_rad, default.free_radial_sigma_frac,
                               default.free_angular_sigma_rad, default.occupied_angular_sigma_rad)
    assert gc.fast and gc.angular_error < 2e-7
    for bad in (0.0, math.pi / 2, 2.0):
        with pytest.raises(ValueError, match="half_width_rad"):
            gaussian_coefficients(bad, 0.75, 0.2, 0.12)


def test_robot_off_grid_and_beams_leaving_it() -> None:
    g = OccupancyGrid(2.0, 2.0, 0.05)
    g.integrate((10.0, 10.0, 0.0), np.full(16, 2.0), RING)
    assert not g.observed.any()
    g.integrate((-0.5, 1.0, 0.0), np.full(16, 5.0), RING, ring_radius_m=0.18)
    assert g.observed.any() and np.isfinite(g.values).all()
    g.integrate((1.0, 1.0, 0.0), np.full(16, 4.0), RING)  # every beam runs off the grid
    assert g.observed.sum() > 0.5 * g.observed.size


# --- the log-odds model ---------------------------------------------------------------------------------------


def test_logodds_once_per_ring_occupied_wins_and_clamps() -> None:
    m = LogOddsSensorModel()
    g = OccupancyGrid(4.0, 2.0, 0.05, origin_m=(-1.0, -1.0), model=m)
    # Two beams on the same axis in one ring: the short one's obstacle lies in the long one's free space.
    g.integrate((0.0, 0.0, 0.0), [1.0, 2.5], [0.0, 0.0])
    col, row = g.world_to_cell(1.0, 0.0)
    assert g.values[row, col] == pytest.approx(math.tanh(m.l_hit / 2), abs=1e-6)
    col, row = g.world_to_cell(0.5, 0.0)
    assert g.values[row, col] == pytest.approx(math.tanh(m.l_miss / 2), abs=1e-6)  # once, not twice
    col, row = g.world_to_cell(2.5, 0.0)
    assert g.values[row, col] == pytest.approx(math.tanh(m.l_hit / 2), abs=1e-6)
    for _ in range(30):
        g.integrate((0.0, 0.0, 0.0), [1.0, 2.5], [0.0, 0.0])
    col, row = g.world_to_cell(1.0, 0.0)
    assert g.values[row, col] == pytest.approx(2 * m.p_max - 1, abs=1e-4)
    col, row = g.world_to_cell(0.5, 0.0)
    assert g.values[row, col] == pytest.approx(2 * m.p_min - 1, abs=1e-4)
    lo = g.logodds
    assert lo is not None
    assert lo.min() == pytest.approx(m.l_min, abs=1e-5) and lo.max() == pytest.approx(m.l_max, abs=1e-5)
    assert np.allclose(g.values, np.tanh(lo / 2), atol=1e-6)
    assert not g.observed[:, g.world_to_cell(2.75, 0.0)[0] :].any()


def test_logodds_ring_matches_per_beam_reference() -> None:
    # Reference: each beam's free cells and obstacle arc from the numpy painter (a Gaussian model with the
    # same obstacle thickness; its sign tells free from obstacle), then OctoMap's rule per ring: a cell is
    # updated once, by l_hit if any beam's arc covers it, else by l_miss.
    lm = LogOddsSensorModel()
    res = 0.05
    thick = lm.half_thickness_m(res)
    geo = GaussianSensorModel(beam_half_width_rad=lm.beam_half_width_rad, occupied_radial_sigma_m=thick / 2,
                              cutoff_sigmas=2.0)
    assert geo.half_thickness_m(res) == pytest.approx(thick)
    g = OccupancyGrid(5.0, 4.0, res, origin_m=(-2.5, -2.0), max_range_m=2.0, model=lm)
    ref_l = np.zeros(g.shape, np.float64)
    rng = np.random.default_rng(17)
    for _ in range(12):
        pose = (rng.uniform(-0.8, 0.8), rng.uniform(-0.6, 0.6), rng.uniform(-4, 4))
        ranges = rng.uniform(0.05, 2.3, 16)
        ranges[rng.random(16) < 0.15] = math.nan
        g.integrate(pose, ranges, RING, ring_radius_m=0.18)
        occ = np.zeros(g.shape, np.bool_)
        free = np.zeros(g.shape, np.bool_)
        for r, b in zip(ranges, RING, strict=True):
            v = np.zeros(g.shape, np.float32)
            o = np.zeros(g.shape, np.bool_)
            paint_gaussian_numpy(v, o, g.origin_m, res, pose=pose, ranges_m=np.array([r]), bearings_rad=np.array([b]),
                                 ring_radius_m=0.18, max_range_m=2.0, model=geo)
            occ |= o & (v > 0)
            free |= o & (v < 0)
        step = np.where(occ, lm.l_hit, np.where(free, lm.l_miss, 0.0))
        ref_l = np.clip(ref_l + step, lm.l_min, lm.l_max)
    lo = g.logodds
    assert lo is not None
    differ = np.abs(lo - ref_l) > 1e-5
    assert np.count_nonzero(differ) <= 8, np.count_nonzero(differ)  # beam-edge cells decided by rounding
    assert np.count_nonzero(ref_l) > 2000
    assert np.abs(g.values - np.tanh(lo / 2)).max() < 3e-7


def test_logodds_kernel_counts_each_cell_once_per_ring() -> None:
    lm = LogOddsSensorModel()
    res = 0.05
    values = np.zeros((60, 80), np.float32)
    observed = np.zeros_like(values, dtype=np.bool_)
    logodds = np.zeros_like(values)
    ranges = np.array([1.0, 2.5, 6.0, math.nan, 0.7])  # overlapping beams, a miss and a non-reading
    bearings = np.array([0.0, 0.1, -0.2, 1.0, 0.15])
    n = paint_logodds_ring(values, observed, logodds, -1.0, -1.5, res, 0.0, 0.0, 0.0, ranges, bearings, 0.0, 6.0,
                           lm.beam_half_width_rad, lm.half_thickness_m(res), lm.l_hit, lm.l_miss, lm.l_min,
                           lm.l_max, half_tanh_coefficients())
    assert n == np.count_nonzero(observed) > 0
    seen = np.unique(logodds[observed])
    assert seen.shape == (2,) and seen == pytest.approx([lm.l_miss, lm.l_hit], abs=1e-6)  # once each
    assert not logodds[~observed].any() and not values[~observed].any()
    # No readings at all.
    assert paint_logodds_ring(values, observed, logodds, -1.0, -1.5, res, 0.0, 0.0, 0.0, np.zeros(0), np.zeros(0),
                              0.0, 6.0, lm.beam_half_width_rad, 0.05, lm.l_hit, lm.l_miss, lm.l_min, lm.l_max,
                              half_tanh_coefficients()) == 0


@pytest.mark.parametrize(
    "model",
    [
        LogOddsSensorModel(),
        LogOddsSensorModel(p_min=0.0067, p_max=0.9933),
        LogOddsSensorModel(p_min=1e-6, p_max=1 - 1e-6),
    ],
    ids=["default-clamp", "l-up-to-5", "l-up-to-13.8"],  # the Padé approximant, at its limit, and exp
)
def test_half_tanh_accuracy(model: LogOddsSensorModel) -> None:
    m = model
    g = OccupancyGrid(3.0, 1.0, 0.05, origin_m=(-0.5, -0.5), model=m)
    for k in range(40):
        g.integrate((0.0, 0.0, 0.0), [1.5 if k % 3 else 6.0], [0.0])
        lo = g.logodds
        assert lo is not None
        assert np.abs(g.values.astype(np.float64) - np.tanh(lo.astype(np.float64) / 2)).max() < 2e-7


def test_logodds_copy_is_independent() -> None:
    g = OccupancyGrid(3.0, 2.0, 0.05, origin_m=(-0.5, -1.0), model=LogOddsSensorModel())
    g.integrate((0.0, 0.0, 0.0), [1.5], [0.0])
    c = g.copy()
    c.integrate((0.0, 0.0, 0.0), [1.5], [0.0])
    assert c.logodds is not None and g.logodds is not None
    assert not np.array_equal(c.logodds, g.logodds)
    g.integrate((0.0, 0.0, 0.0), [1.5], [0.0])
    assert np.array_equal(c.logodds, g.logodds) and np.array_equal(c.values, g.values)


def test_int8_trinary_reset_copy() -> None:
    g = OccupancyGrid(4.0, 2.0, 0.05, origin_m=(-1.0, -1.0))
    for _ in range(10):
        g.integrate((0.0, 0.0, 0.0), [2.0], [0.0])
    i8 = g.to_int8()
    assert i8.dtype == np.int8 and i8.shape == g.shape
    assert np.array_equal(i8, np.rint(100 * g.values).astype(np.int8))
    tri = g.trinary()
    assert set(np.unique(tri).tolist()) == {-1, 0, 1}
    assert np.all(tri[~g.observed] == 0)
    assert np.all(g.values[tri == 1] > 0.3) and np.all(g.values[tri == -1] < -0.5)
    c = g.copy()
    g.reset()
    assert not g.observed.any() and not g.values.any()
    assert c.observed.any() and np.array_equal(c.to_int8(), i8)
    c.integrate((0.0, 0.0, 0.0), [1.0], [0.0])
    assert not g.observed.any()
