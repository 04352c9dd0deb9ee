"""Map files: map_server PGM + YAML round trip, and the PNG picture."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from mapping import MapFileError, OccupancyGrid, read_map_yaml, render_map, save_map, write_png
from mapping.export import decode_pgm, encode_pgm, values_to_gray

RING = np.deg2rad(11.25 + 22.5 * np.arange(16))


def painted_grid() -> OccupancyGrid:
    """An asymmetric grid with occupied, free and unknown cells."""
    g = OccupancyGrid(3.0, 2.0, 0.05, origin_m=(-0.5, -0.25))
    for k in range(15):
        g.integrate((0.5 + 0.03 * k, 0.4, 0.2), np.full(16, 0.9), RING, ring_radius_m=0.18)
    return g


def decode_png(data: bytes) -> tuple[int, int, int, np.ndarray]:
    """(width, height, color type, pixels) of an 8-bit, filter-0, non-interlaced PNG, by hand."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, chunks = 8, []
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        tag = data[pos + 4 : pos + 8]
        payload = data[pos + 8 : pos + 8 + length]
        (crc,) = struct.unpack(">I", data[pos + 8 + length : pos + 12 + length])
        assert crc == zlib.crc32(tag + payload), tag
        chunks.append((tag, payload))
        pos += 12 + length
    assert chunks[0][0] == b"IHDR" and chunks[-1][0] == b"IEND"
    width, height, depth, color, comp, filt, interlace = struct.unpack(">IIBBBBB", chunks[0][1])
    assert (depth, comp, filt, interlace) == (8, 0, 0, 0)
    raw = zlib.decompress(b"".join(p for t, p in chunks if t == b"IDAT"))
    channels = {0: 1, 2: 3}[color]
    rows = np.frombuffer(raw, dtype=np.uint8).reshape(height, 1 + width * channels)
    assert (rows[:, 0] == 0).all()  # filter type None on every row
    return width, height, color, rows[:, 1:].reshape(height, width, channels)


def test_pgm_yaml_round_trip_equals_trinary_view(tmp_path: Path) -> None:
    g = painted_grid()
    tri = g.trinary()
    assert {-1, 0, 1} <= set(np.unique(tri).tolist())
    yaml_path, pgm_path = save_map(g, tmp_path / "maps" / "map.yaml")
    assert yaml_path.name == "map.yaml" and pgm_path.name == "map.pgm"
    m = read_map_yaml(yaml_path)
    assert np.array_equal(m.trinary, tri)
    assert m.resolution_m == 0.05 and m.origin == (-0.5, -0.25, 0.0)
    assert m.mode == "trinary" and not m.negate and m.occupied_thresh == 0.65
    assert m.image_path == pgm_path
    assert set(np.unique(m.pixels).tolist()) <= {0, 205, 254}
    text = yaml_path.read_text()
    for key in ("image: map.pgm", "mode: trinary", "resolution:", "origin: [", "negate: 0", "occupied_thresh:",
                "free_thresh:"):
        assert key in text


def test_pgm_is_flipped_top_row_first(tmp_path: Path) -> None:
    g = OccupancyGrid(0.5, 0.4, 0.1)  # 5 columns x 4 rows
    for _ in range(20):
        g.integrate((0.05, 0.05, 0.0), [0.3], [0.0])  # row 0 only: free then the obstacle at x = 0.35
    assert g.trinary()[0].tolist() == [-1, -1, -1, 1, 1]
    assert not g.trinary()[1:].any()
    _, pgm = save_map(g, tmp_path / "tiny")
    img = decode_pgm(pgm.read_bytes())
    assert img.shape == (4, 5)
    # Grid row 0 (at the origin's y) is the image's bottom row.
    assert img[3].tolist() == [254, 254, 254, 0, 0]
    assert (img[:3] == 205).all()


def test_yaml_free_thresh_keeps_unknown_unknown(tmp_path: Path) -> None:
    # 205 gray is p = 0.196: a loader threshold of 0.25 reads unknown as free (navigation2 #5278).
    g = painted_grid()
    m = read_map_yaml(save_map(g, tmp_path / "a")[0])
    assert m.free_thresh < (255 - 205) / 255
    assert np.array_equal(m.trinary == 0, g.trinary() == 0)
    bad = read_map_yaml(save_map(g, tmp_path / "b", yaml_free_thresh=0.25)[0])
    assert not (bad.trinary == 0).any()


def test_map_file_errors(tmp_path: Path) -> None:
    (tmp_path / "x.yaml").write_text("image: x.pgm\nresolution: 0.05\n")
    with pytest.raises(MapFileError, match="origin"):
        read_map_yaml(tmp_path / "x.yaml")
    with pytest.raises(MapFileError, match="P5"):
        decode_pgm(b"P2\n2 2\n255\n0 0 0 0\n")
    with pytest.raises(MapFileError, match="bytes"):
        decode_pgm(b"P5\n4 4\n255\n\x00")
    img = np.arange(12, dtype=np.uint8).reshape(3, 4)
    assert np.array_equal(decode_pgm(encode_pgm(img, comment="hello")), img)


def test_png_is_valid_and_in_the_papers_gray_scale(tmp_path: Path) -> None:
    g = painted_grid()
    out = write_png(tmp_path / "map.png", g)
    width, height, color, px = decode_png(out.read_bytes())
    assert (width, height) == (g.width, g.height) and color == 2
    gray = px[:, :, 0]
    assert np.array_equal(px[:, :, 1], gray) and np.array_equal(px[:, :, 2], gray)
    assert np.array_equal(gray, values_to_gray(g.values)[::-1])
    assert values_to_gray(np.array([1.0, 0.0, -1.0])).tolist() == [0, 128, 255]
    # Unobserved cells are mid-gray; the most occupied cell is the darkest.
    flipped_obs = g.observed[::-1]
    assert (gray[~flipped_obs] == 128).all()
    r, c = np.unravel_index(np.argmax(g.values), g.shape)
    assert gray[g.height - 1 - r, c] == gray.min()


def test_png_overlays_path_robot_and_truth(tmp_path: Path) -> None:
    g = OccupancyGrid(2.0, 1.0, 0.05)
    path = np.array([[0.2, 0.5], [1.0, 0.5]])
    truth = np.array([[0.0, 0.9, 2.0, 0.9]])
    rgb = render_map(g, path_xy=path, robot_pose=(1.5, 0.4, 0.0), robot_radius_m=0.2, truth_segments=truth,
                     truth_circles=[[0.4, 0.2, 0.1]], scale=2)
    assert rgb.shape == (40, 80, 3)
    red = (rgb[:, :, 0] > 200) & (rgb[:, :, 1] < 60)
    green = (rgb[:, :, 1] > 150) & (rgb[:, :, 0] < 60)
    blue = (rgb[:, :, 2] > 200) & (rgb[:, :, 0] < 60)
    # The path at y = 0.5 m is image row 40 - 0.5 / 0.05 * 2 = 20 (north up), from x = 0.2 to 1.0 m.
    ys, xs = np.nonzero(red)
    assert set(ys.tolist()) <= {19, 20} and xs.min() == 8 and xs.max() == 40
    assert green[40 - 36, 10] and green[40 - 36, 70]  # the wall at y = 0.9 m
    assert green.sum() > 80 + 20  # the wall plus the circle
    ys, xs = np.nonzero(blue)
    assert xs.min() >= 60 - 9 and xs.max() <= 60 + 9  # circle of 8 px around x = 1.5 m
    data = write_png(tmp_path / "o.png", g, path_xy=path, scale=3).read_bytes()
    assert decode_png(data)[:2] == (120, 60)
