"""Visual sonar extraction on rendered scenes of known geometry, and the calibration formula."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from drivers import vsonar
from drivers.errors import ConfigError
from drivers.sim.camera import SimCameraParams, SimRenderer
from drivers.sim.world import Cylinder, FloorMark, Wall, World
from drivers.types import VisualSonar

W, H = 320, 240
GEO = vsonar.CameraGeometry(height_m=0.75, tilt_deg=35.0, hfov_deg=60.0)


def world_of(walls: tuple[Wall, ...] = (), cylinders: tuple[Cylinder, ...] = (),
             marks: tuple[FloorMark, ...] = ()) -> World:
    return World(name="test", start=(0.0, 0.0, 0.0), walls=walls, cylinders=cylinders, floor_marks=marks)


def render(world: World, pose: tuple[float, float, float] = (0.0, 0.0, 0.0), **kw: object) -> np.ndarray:
    params = SimCameraParams(geometry=GEO, width_px=W, height_px=H, **kw)  # type: ignore[arg-type]
    return SimRenderer(world, params).render(pose)


def expected_height(distance_m: float) -> float:
    """Independent trigonometry: the row where the floor ``distance_m`` ahead is seen, as a height fraction."""
    f = (W / 2) / math.tan(math.radians(60.0) / 2)
    depression = math.atan2(0.75, distance_m)  # angle of the ray below the horizontal
    row = (H - 1) / 2 + f * math.tan(depression - math.radians(35.0))
    return (H - 0.5 - row) / H


@pytest.mark.parametrize("material", ["smooth", "styrofoam"])
@pytest.mark.parametrize("distance_m", [0.6, 1.0, 1.7, 2.6, 3.4])
def test_wall_at_known_distance(distance_m: float, material: str) -> None:
    wall = Wall(points=((distance_m, -10.0), (distance_m, 10.0)), closed=False, material=material)  # type: ignore[arg-type]
    result = vsonar.extract(render(world_of((wall,))), vsonar.VisualSonarParams(geometry=GEO), stamp_s=3.5)
    assert isinstance(result, VisualSonar)
    assert result.stamp_s == 3.5
    assert result.heights.shape == (8,) and result.ranges_m.shape == (8,)
    assert np.all(np.abs(result.heights - expected_height(distance_m)) < 0.02), result.heights
    # ranges_m is the forward distance: a wall square to the heading is at the same forward distance everywhere
    assert np.all(np.abs(result.ranges_m - distance_m) < 0.10 * distance_m), result.ranges_m


def test_heights_grow_with_distance() -> None:
    heights = []
    for d in (0.7, 1.2, 2.0, 3.0):
        wall = Wall(points=((d, -10.0), (d, 10.0)), closed=False, material="smooth")
        heights.append(float(np.median(vsonar.extract(render(world_of((wall,)))).heights)))
    assert heights == sorted(heights) and heights[0] < 0.3 and heights[-1] > 0.85


def test_oblique_wall_forward_distance_per_column() -> None:
    # A wall slanted across the view: nearer on the right. Column k sees it at forward distance x(y_k), where
    # y_k is the lateral offset at which the column's bearing meets the wall line x = 1.5 + 0.5 * y.
    wall = Wall(points=((0.5, -2.0), (2.5, 2.0)), closed=False, material="styrofoam")
    result = vsonar.extract(render(world_of((wall,))))
    bearings = GEO.column_bearings_rad(W)
    assert bearings[0] > 0 > bearings[-1]  # left to right
    # along bearing b: (x, y) = r (cos b, sin b) on x = 1.5 + 0.5 y  ->  x = 1.5 / (1 - 0.5 tan b)
    expected = 1.5 / (1.0 - 0.5 * np.tan(bearings))
    assert np.all(np.abs(result.ranges_m - expected) < 0.15 * expected), (result.ranges_m, expected)
    assert np.all(np.diff(result.ranges_m) < 0)  # nearer to the right


def test_floor_mark_nearer_than_wall_is_reported_as_an_obstacle() -> None:
    # Paper 000 fig. 2b: tape on the floor in front of the wall fools visual sonar. The tape lies across the
    # right half of the view at 1.1 m; the wall is at 2.5 m.
    wall = Wall(points=((2.5, -10.0), (2.5, 10.0)), closed=False, material="styrofoam")
    tape = FloorMark(points=((1.1, -3.0), (1.1, -0.15)), width_m=0.05)
    result = vsonar.extract(render(world_of((wall,), marks=(tape,))))
    left, right = result.ranges_m[:3], result.ranges_m[5:]
    assert np.all(np.abs(left - 2.5) < 0.25), result.ranges_m
    # the near edge of the 5 cm tape is at 1.075 m
    assert np.all(np.abs(right - 1.075) < 0.12), result.ranges_m
    assert np.all(result.heights[5:] < result.heights[:3] - 0.2)


def test_cylinder_is_seen_in_its_column() -> None:
    cyl = Cylinder(center=(1.3, 0.0), radius=0.12, material="smooth")
    result = vsonar.extract(render(world_of(cylinders=(cyl,))))
    # straight ahead: columns V4, V5 see the cylinder's base (front at 1.18 m), the outer ones see free floor
    assert np.all(np.abs(result.ranges_m[3:5] - 1.18) < 0.15), result.ranges_m
    assert np.all(result.heights[[0, 7]] == 1.0)
    assert np.all(result.ranges_m[[0, 7]] == 6.0)


def test_no_obstacle_in_view_reads_free() -> None:
    # Walls far beyond the top of the image (which sees the floor out to ~3.7 m): only textured floor in view.
    room = Wall(points=((30.0, -30.0), (30.0, 30.0), (-30.0, 30.0), (-30.0, -30.0)), closed=True, material="smooth")
    for pose in [(0.0, 0.0, 0.0), (1.0, -2.0, 2.0), (-5.0, 3.0, -1.0)]:
        result = vsonar.extract(render(world_of((room,)), pose))
        assert np.all(result.heights == 1.0), result.heights
        assert np.all(result.ranges_m == 6.0)


def test_isolated_specks_do_not_count() -> None:
    img = np.full((H, W), 120, np.uint8)
    rng = np.random.default_rng(1)
    b = vsonar.column_bounds(W)
    for k in range(8):  # a small dark speck (3 px across) somewhere in every column
        x = int(rng.integers(b[k] + 4, b[k + 1] - 4))
        cv2.circle(img, (x, int(rng.integers(60, H - 10))), 1, 30, -1)
    detail = vsonar.analyze(img)
    assert np.count_nonzero(detail.edge_rows >= 0) > 0  # the edge detector does see them...
    assert np.all(detail.heights == 1.0)  # ...but no column reports them


def test_partial_obstacle_in_a_column_is_reported() -> None:
    # A dark block covering 40% of column V3's width: the 25th percentile reports it.
    img = np.full((H, W), 120, np.uint8)
    b = vsonar.column_bounds(W)
    x0 = int(b[2])
    img[:150, x0:x0 + 16] = 40
    detail = vsonar.analyze(img)
    assert detail.heights[2] == pytest.approx((H - 0.5 - 149) / H, abs=0.02)
    assert detail.rows[2] == pytest.approx(149, abs=3)
    assert detail.heights[1] == 1.0 and detail.heights[3] == 1.0


def test_calibration_formula_against_ray_plane_intersection() -> None:
    # Build each pixel's ray from the intrinsics and an explicit rotation, intersect it with the floor plane,
    # and compare the hit's forward distance with the closed-form d = h / tan(tilt + atan((v - cy) / fy)).
    h, tilt = 0.9, math.radians(28.0)
    geo = vsonar.CameraGeometry(height_m=h, tilt_deg=28.0, hfov_deg=55.0)
    width, height = 640, 480
    f = (width / 2) / math.tan(math.radians(55.0) / 2)
    K_inv = np.linalg.inv(np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]]))
    # camera axes (x right, y down, z forward) -> world (X forward, Y left, Z up), pitched down by tilt
    level = np.array([[0, 0, 1.0], [-1.0, 0, 0], [0, -1.0, 0]])
    pitch = np.array([[math.cos(tilt), 0, math.sin(tilt)], [0, 1, 0], [-math.sin(tilt), 0, math.cos(tilt)]])
    R = pitch @ level
    centre = np.array([0.0, 0.0, h])
    for v in [0.0, 37.5, 120.0, 239.5, 300.0, 479.0]:
        for u in [0.0, 200.0, 639.0]:
            ray = R @ (K_inv @ np.array([u, v, 1.0]))
            assert ray[2] < 0  # looking down at every pixel with this tilt
            hit = centre + (-h / ray[2]) * ray
            assert hit[2] == pytest.approx(0.0, abs=1e-12)
            assert float(geo.row_to_range_m(v, width, height)) == pytest.approx(hit[0], rel=1e-9)
        assert geo.range_to_row(float(geo.row_to_range_m(v, width, height)), width, height) == pytest.approx(v)
    # above the horizon: infinite (the extractor then reports its maximum)
    up = vsonar.CameraGeometry(height_m=0.5, tilt_deg=5.0, hfov_deg=60.0)
    assert math.isinf(float(up.row_to_range_m(0.0, 320, 240)))


def test_sobel_detector_agrees_on_a_wall() -> None:
    wall = Wall(points=((1.4, -10.0), (1.4, 10.0)), closed=False, material="styrofoam")
    result = vsonar.extract(render(world_of((wall,))), vsonar.VisualSonarParams(detector="sobel"))
    assert np.all(np.abs(result.ranges_m - 1.4) < 0.14), result.ranges_m


def test_annotate_draws_columns_edges_and_values() -> None:
    wall = Wall(points=((1.5, -10.0), (1.5, 10.0)), closed=False, material="smooth")
    img = render(world_of((wall,)))
    detail = vsonar.analyze(img)
    out = vsonar.annotate(img, detail, scale=2)
    assert out.shape == (2 * H, 2 * W, 3) and out.dtype == np.uint8
    green = (out[:, :, 1] == 255) & (out[:, :, 0] == 0) & (out[:, :, 2] == 0)
    rows = np.nonzero(green.any(axis=1))[0]
    assert rows.size and abs(float(np.median(rows)) / 2 - float(np.median(detail.rows))) < 3
    red = (out[:, :, 2] == 255) & (out[:, :, 1] == 0) & (out[:, :, 0] == 0)
    assert red.sum() > W  # an edge dot in (nearly) every pixel column


def test_bgr_input_and_bad_images() -> None:
    wall = Wall(points=((1.5, -10.0), (1.5, 10.0)), closed=False, material="smooth")
    gray = render(world_of((wall,)))
    bgr = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    np.testing.assert_array_equal(vsonar.extract(bgr).heights, vsonar.extract(gray).heights)
    with pytest.raises(ValueError, match="uint8"):
        vsonar.analyze(gray.astype(np.float32))
    with pytest.raises(ValueError, match="shape"):
        vsonar.analyze(np.zeros((4, 5, 6, 7), np.uint8))
    with pytest.raises(ValueError, match="narrower"):
        vsonar.analyze(np.zeros((40, 5), np.uint8))


def test_params_validation_and_config_table() -> None:
    with pytest.raises(ConfigError, match="height_m"):
        vsonar.CameraGeometry(height_m=0.0)
    with pytest.raises(ConfigError, match="blur_ksize"):
        vsonar.VisualSonarParams(blur_ksize=4)
    with pytest.raises(ConfigError, match="column_percentile"):
        vsonar.VisualSonarParams(column_percentile=120.0)
    p = vsonar.params_from_mapping({"tilt_deg": 30, "detector": "sobel", "max_range_m": 5})
    assert p.geometry.tilt_deg == 30.0 and p.detector == "sobel" and p.max_range_m == 5.0
    with pytest.raises(ConfigError, match=r"vsonar\.tilt"):
        vsonar.params_from_mapping({"tilt": 30})
    with pytest.raises(ConfigError, match=r"vsonar\.n_columns"):
        vsonar.params_from_mapping({"n_columns": 8.5})
    with pytest.raises(ConfigError, match="hfov_deg"):
        vsonar.params_from_mapping({"hfov_deg": 500})


def test_column_bounds_cover_the_image() -> None:
    for width in (320, 321, 640, 97):
        b = vsonar.column_bounds(width)
        assert b[0] == 0 and b[-1] == width and len(b) == 9 and np.all(np.diff(b) > 0)
