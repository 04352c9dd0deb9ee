"""Map files: ROS map_server PGM + YAML, and PNG pictures in the paper's gray scale.

**map_server / Nav2 format** (conventions.md). ``<stem>.pgm`` is a binary PGM (``P5``, maxval 255) in
*trinary* mode: 254 free, 0 occupied, 205 unknown. Images are stored top row first, so the file is the grid
flipped vertically (grid row 0, at the origin's y, is the image's bottom row). ``<stem>.yaml``::

    image: <stem>.pgm
    mode: trinary
    resolution: <m/cell>
    origin: [x, y, yaw]        # the lower-left pixel's pose; yaw 0
    negate: 0
    occupied_thresh: 0.65
    free_thresh: 0.196

Cells are classified with the grid's :meth:`~mapping.OccupancyGrid.trinary` rule (``p = (v + 1) / 2``,
occupied above 0.65, free below 0.25 — Nav2's defaults). The YAML's ``free_thresh`` is the *loader's*
threshold, and must lie below the unknown gray's ``(255 − 205) / 255 = 0.196``: with 0.25 in the file,
map_server loads every unknown cell as free (ros-navigation/navigation2 #5278, which made Nav2's saver write
0.196 in trinary mode as ROS 1's map_saver always did). So the file says 0.196 unless told otherwise.

**PNG pictures** (paper 000 section 4.1, figures 9–13): value +1 black, −1 white, 0 (and unobserved)
mid-gray, north up; optionally the robot's path as a polyline, the robot as a circle, and ground-truth walls
overlaid in colour. Encoded here with zlib + struct (mapping may not use cv2).
"""

from __future__ import annotations

import itertools
import logging
import math
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import TypedDict, Unpack

import numpy as np
import numpy.typing as npt

from mapping.grid import FREE_THRESH, OCCUPIED_THRESH, OccupancyGrid

log = logging.getLogger(__name__)

PGM_FREE = 254
PGM_OCCUPIED = 0
PGM_UNKNOWN = 205
YAML_FREE_THRESH = 0.196  # below (255 - 205) / 255, so unknown stays unknown when the map is loaded

Color = tuple[int, int, int]
PATH_COLOR: Color = (220, 30, 30)
ROBOT_COLOR: Color = (30, 90, 230)
TRUTH_COLOR: Color = (40, 170, 60)


class MapFileError(ValueError):
    """A map file (PGM, YAML) that cannot be read: names the file and what was wrong."""


# --- PGM + YAML ---------------------------------------------------------------------------------------------


def trinary_to_pgm(trinary: npt.NDArray[np.int8]) -> npt.NDArray[np.uint8]:
    """Grid-ordered trinary (+1 occupied, −1 free, 0 unknown) to map_server pixels, flipped (top row first)."""
    img = np.full(trinary.shape, PGM_UNKNOWN, dtype=np.uint8)
    img[trinary > 0] = PGM_OCCUPIED
    img[trinary < 0] = PGM_FREE
    return np.ascontiguousarray(img[::-1])


def encode_pgm(image: npt.NDArray[np.uint8], comment: str = "") -> bytes:
    """A binary PGM (``P5``, maxval 255) of an 8-bit image given top row first."""
    if image.ndim != 2 or image.dtype != np.uint8:
        raise ValueError(f"encode_pgm: need a 2-D uint8 image, got {image.dtype} shape {image.shape}")
    rows, cols = image.shape
    head = "P5\n" + (f"# {comment}\n" if comment else "") + f"{cols} {rows}\n255\n"
    return head.encode("ascii") + np.ascontiguousarray(image).tobytes()


def decode_pgm(data: bytes, name: str = "<pgm>") -> npt.NDArray[np.uint8]:
    """The image (top row first) of a binary 8-bit PGM; :class:`MapFileError` if it is not one."""
    fields: list[bytes] = []
    pos = 0
    while len(fields) < 4:
        while pos < len(data) and data[pos : pos + 1].isspace():
            pos += 1
        if pos < len(data) and data[pos : pos + 1] == b"#":
            end = data.find(b"\n", pos)
            pos = len(data) if end < 0 else end + 1
            continue
        start = pos
        while pos < len(data) and not data[pos : pos + 1].isspace():
            pos += 1
        if start == pos:
            raise MapFileError(f"{name}: truncated PGM header")
        fields.append(data[start:pos])
    pos += 1  # the single whitespace byte after maxval
    if fields[0] != b"P5":
        raise MapFileError(f"{name}: not a binary PGM (magic {fields[0]!r}, expected b'P5')")
    try:
        cols, rows, maxval = (int(f) for f in fields[1:])
    except ValueError as exc:
        raise MapFileError(f"{name}: bad PGM header {fields!r}") from exc
    if maxval != 255:
        raise MapFileError(f"{name}: PGM maxval {maxval}, only 8-bit (255) is supported")
    body = data[pos : pos + rows * cols]
    if len(body) != rows * cols:
        raise MapFileError(f"{name}: PGM body has {len(body)} bytes, header says {rows}x{cols}")
    return np.frombuffer(body, dtype=np.uint8).reshape(rows, cols).copy()


@dataclass(frozen=True)
class MapFile:
    """A map read back by :func:`read_map_yaml`.

    ``pixels`` is the image flipped back to grid order (row 0 at the origin's y); ``trinary`` classifies it as
    map_server does (``p = (255 − pixel) / 255``, or ``pixel / 255`` with ``negate``; +1 where
    ``p > occupied_thresh``, −1 where ``p < free_thresh``, 0 otherwise).
    """

    yaml_path: Path
    image_path: Path
    mode: str
    resolution_m: float
    origin: tuple[float, float, float]
    negate: bool
    occupied_thresh: float
    free_thresh: float
    pixels: npt.NDArray[np.uint8]
    trinary: npt.NDArray[np.int8]


def save_map(
    grid: OccupancyGrid,
    path: str | Path,
    *,
    occupied_thresh: float = OCCUPIED_THRESH,
    free_thresh: float = FREE_THRESH,
    yaml_free_thresh: float = YAML_FREE_THRESH,
) -> tuple[Path, Path]:
    """Write ``<stem>.yaml`` and ``<stem>.pgm`` (map_server trinary) for ``grid``; return both paths.

    ``path`` may name the YAML file or the stem (a ``.pgm``/``.yaml`` suffix is replaced). The thresholds
    classify the grid (:meth:`OccupancyGrid.trinary`); ``yaml_free_thresh`` is what the YAML tells the loader
    (see the module docstring). Parent directories are created.
    """
    base = Path(path)
    if base.suffix in (".yaml", ".yml", ".pgm"):
        base = base.with_suffix("")
    base.parent.mkdir(parents=True, exist_ok=True)
    pgm_path = base.with_name(base.name + ".pgm")
    yaml_path = base.with_name(base.name + ".yaml")
    image = trinary_to_pgm(grid.trinary(occupied_thresh, free_thresh))
    pgm_path.write_bytes(encode_pgm(image, comment=f"b14d map, {grid.resolution_m} m/cell"))
    ox, oy = grid.origin_m
    yaml_path.write_text(
        f"image: {pgm_path.name}\n"
        "mode: trinary\n"
        f"resolution: {grid.resolution_m!r}\n"
        f"origin: [{ox!r}, {oy!r}, 0.0]\n"
        "negate: 0\n"
        f"occupied_thresh: {occupied_thresh!r}\n"
        f"free_thresh: {yaml_free_thresh!r}\n",
        encoding="utf-8",
    )
    log.info("map written: %s (%dx%d cells)", yaml_path, grid.width, grid.height)
    return yaml_path, pgm_path


def _yaml_scalar(text: str) -> str:
    text = text.strip()
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"":
        return text[1:-1]
    return text


def _parse_flat_yaml(text: str, name: str) -> dict[str, str]:
    """The ``key: value`` lines of a flat YAML mapping (what map_server files are); values kept as text."""
    out: dict[str, str] = {}
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.split(" #", 1)[0].rstrip() if not raw.lstrip().startswith("#") else ""
        if not line.strip():
            continue
        key, sep, value = line.partition(":")
        if not sep:
            raise MapFileError(f"{name}:{lineno}: expected 'key: value', got {raw!r}")
        out[key.strip()] = value.strip()
    return out


def read_map_yaml(path: str | Path) -> MapFile:
    """Read a map_server YAML and its image (binary PGM only), as map_server would.

    Raises:
        MapFileError: missing key, unreadable value, unsupported image, or a file that cannot be parsed.
        OSError: a file cannot be opened.
    """
    yaml_path = Path(path)
    keys = _parse_flat_yaml(yaml_path.read_text(encoding="utf-8"), str(yaml_path))
    required = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
    missing = [k for k in required if k not in keys]
    if missing:
        raise MapFileError(f"{yaml_path}: missing key(s) {', '.join(missing)}")
    try:
        resolution = float(keys["resolution"])
        origin_txt = keys["origin"].strip()
        if not (origin_txt.startswith("[") and origin_txt.endswith("]")):
            raise ValueError(f"origin must be a list [x, y, yaw], got {origin_txt!r}")
        origin_vals = [float(v) for v in origin_txt[1:-1].split(",")]
        if len(origin_vals) != 3:
            raise ValueError(f"origin must have three numbers, got {origin_txt!r}")
        negate = bool(int(_yaml_scalar(keys["negate"])))
        occ = float(keys["occupied_thresh"])
        free = float(keys["free_thresh"])
    except ValueError as exc:
        raise MapFileError(f"{yaml_path}: {exc}") from exc
    mode = _yaml_scalar(keys.get("mode", "trinary"))
    image_path = Path(_yaml_scalar(keys["image"]))
    if not image_path.is_absolute():
        image_path = yaml_path.parent / image_path
    if image_path.suffix.lower() != ".pgm":
        raise MapFileError(f"{yaml_path}: image {image_path.name}: only binary PGM images are supported")
    img = decode_pgm(image_path.read_bytes(), str(image_path))
    pixels = np.ascontiguousarray(img[::-1])
    p = pixels.astype(np.float64) / 255.0 if negate else (255.0 - pixels.astype(np.float64)) / 255.0
    trinary = np.zeros(pixels.shape, dtype=np.int8)
    trinary[p > occ] = 1
    trinary[p < free] = -1
    return MapFile(
        yaml_path=yaml_path, image_path=image_path, mode=mode, resolution_m=resolution,
        origin=(origin_vals[0], origin_vals[1], origin_vals[2]), negate=negate, occupied_thresh=occ,
        free_thresh=free, pixels=pixels, trinary=trinary,
    )


# --- PNG ----------------------------------------------------------------------------------------------------


def encode_png(image: npt.NDArray[np.uint8]) -> bytes:
    """A PNG of an 8-bit gray ``(H, W)`` or RGB ``(H, W, 3)`` image given top row first (filter 0, zlib 6)."""
    if image.dtype != np.uint8 or not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)):
        raise ValueError(f"encode_png: need uint8 (H, W) or (H, W, 3), got {image.dtype} shape {image.shape}")
    height, width = image.shape[:2]
    if height == 0 or width == 0:
        raise ValueError("encode_png: empty image")
    color_type = 0 if image.ndim == 2 else 2
    rows = np.ascontiguousarray(image).reshape(height, -1)
    raw = np.concatenate([np.zeros((height, 1), dtype=np.uint8), rows], axis=1).tobytes()

    def chunk(tag: bytes, payload: bytes) -> bytes:
        return struct.pack(">I", len(payload)) + tag + payload + struct.pack(">I", zlib.crc32(tag + payload))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, color_type, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b"")


def values_to_gray(values: npt.NDArray[np.floating]) -> npt.NDArray[np.uint8]:
    """The paper's gray scale in grid order: +1 → 0 (black), 0 → 128 (mid-gray), −1 → 255 (white)."""
    v = np.clip(np.nan_to_num(np.asarray(values, dtype=np.float64)), -1.0, 1.0)
    return np.rint(127.5 * (1.0 - v)).astype(np.uint8)


class _Canvas:
    """An RGB image (top row first) of a grid at ``scale`` pixels per cell, drawn on in world coordinates."""

    def __init__(self, rgb: npt.NDArray[np.uint8], origin_m: tuple[float, float], resolution_m: float, scale: int):
        self.rgb = rgb
        self.origin = origin_m
        self.px_per_m = scale / resolution_m

    def to_px(self, x: npt.NDArray[np.float64], y: npt.NDArray[np.float64]) -> tuple[
        npt.NDArray[np.float64], npt.NDArray[np.float64]
    ]:
        height = self.rgb.shape[0]
        return (x - self.origin[0]) * self.px_per_m, height - (y - self.origin[1]) * self.px_per_m

    def dots(self, x: npt.NDArray[np.float64], y: npt.NDArray[np.float64], color: Color, width_px: int) -> None:
        u, v = self.to_px(x, y)
        height, width = self.rgb.shape[:2]
        half = (width_px - 1) / 2.0
        for du in range(width_px):
            for dv in range(width_px):
                cu = np.floor(u - half + du).astype(np.int64)
                cv = np.floor(v - half + dv).astype(np.int64)
                ok = (cu >= 0) & (cu < width) & (cv >= 0) & (cv < height)
                self.rgb[cv[ok], cu[ok]] = color

    def polyline(self, xy: npt.NDArray[np.float64], color: Color, width_px: int) -> None:
        if len(xy) == 1:
            self.dots(xy[:, 0], xy[:, 1], color, width_px)
        for (x0, y0), (x1, y1) in itertools.pairwise(xy):
            length_px = math.hypot(x1 - x0, y1 - y0) * self.px_per_m
            t = np.linspace(0.0, 1.0, max(2, math.ceil(length_px * 2) + 1))
            self.dots(x0 + t * (x1 - x0), y0 + t * (y1 - y0), color, width_px)

    def circle(self, cx: float, cy: float, radius_m: float, color: Color, width_px: int) -> None:
        n = max(16, math.ceil(2 * math.pi * radius_m * self.px_per_m * 2))
        a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
        self.dots(cx + radius_m * np.cos(a), cy + radius_m * np.sin(a), color, width_px)


def render_map(
    grid: OccupancyGrid,
    *,
    path_xy: npt.ArrayLike | None = None,
    robot_pose: tuple[float, float, float] | None = None,
    robot_radius_m: float = 0.178,
    truth_segments: npt.ArrayLike | None = None,
    truth_circles: npt.ArrayLike | None = None,
    scale: int = 1,
    path_color: Color = PATH_COLOR,
    robot_color: Color = ROBOT_COLOR,
    truth_color: Color = TRUTH_COLOR,
) -> npt.NDArray[np.uint8]:
    """The grid as an RGB picture ``(rows·scale, cols·scale, 3)``, top row first (north up).

    Args:
        path_xy: ``(N, 2)`` world points of the robot's path, drawn as a polyline.
        robot_pose: ``(x, y, theta)``: the robot drawn as a circle with a heading tick.
        truth_segments: ``(N, 4)`` wall segments ``x0, y0, x1, y1`` overlaid; ``truth_circles`` ``(M, 3)``
            circles ``cx, cy, r``.
        scale: pixels per cell (an integer ≥ 1).
    """
    if scale < 1:
        raise ValueError(f"render_map: scale must be >= 1, got {scale!r}")
    gray = values_to_gray(grid.values)[::-1]
    if scale > 1:
        gray = np.repeat(np.repeat(gray, scale, axis=0), scale, axis=1)
    rgb = np.ascontiguousarray(np.repeat(gray[:, :, None], 3, axis=2))
    canvas = _Canvas(rgb, grid.origin_m, grid.resolution_m, scale)
    line_px = max(1, scale // 2)
    if truth_segments is not None:
        for x0, y0, x1, y1 in np.asarray(truth_segments, dtype=np.float64).reshape(-1, 4):
            canvas.polyline(np.array([[x0, y0], [x1, y1]]), truth_color, line_px)
    if truth_circles is not None:
        for cx, cy, r in np.asarray(truth_circles, dtype=np.float64).reshape(-1, 3):
            canvas.circle(cx, cy, r, truth_color, line_px)
    if path_xy is not None:
        pts = np.asarray(path_xy, dtype=np.float64).reshape(-1, 2)
        if len(pts):
            canvas.polyline(pts, path_color, line_px)
    if robot_pose is not None:
        x, y, theta = (float(v) for v in robot_pose)
        canvas.circle(x, y, robot_radius_m, robot_color, max(1, line_px))
        tip = np.array([[x, y], [x + robot_radius_m * math.cos(theta), y + robot_radius_m * math.sin(theta)]])
        canvas.polyline(tip, robot_color, max(1, line_px))
    return rgb


class RenderOptions(TypedDict, total=False):
    """The keyword arguments of :func:`render_map` (meaning and defaults there), for functions that pass
    them on unchanged, so the defaults are stated once."""

    path_xy: npt.ArrayLike | None
    robot_pose: tuple[float, float, float] | None
    robot_radius_m: float
    truth_segments: npt.ArrayLike | None
    truth_circles: npt.ArrayLike | None
    scale: int
    path_color: Color
    robot_color: Color
    truth_color: Color


def write_png(path: str | Path, grid: OccupancyGrid, **options: Unpack[RenderOptions]) -> Path:
    """Render ``grid`` with :func:`render_map` (same keyword arguments) and write it as a PNG; return the path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    rgb = render_map(grid, **options)
    out.write_bytes(encode_png(rgb))
    return out
