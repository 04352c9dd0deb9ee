"""Visual sonar (paper 000 section 1.3, figure 2; Horswill 1994): eight crude ranges from one gray image.

The image is edge-detected (Gaussian blur, then Canny or a vertical Sobel), split into eight columns left to
right, and in every pixel column the *lowest* edge pixel is searched from the image bottom up (skipping a
bottom margin). A column's value is a robust statistic of its pixel columns' lowest edges: a low percentile of
their heights, so a wall that covers only part of a column is still reported while isolated specks are not.

Outputs, per column ``V1 … V8`` (left to right, V4 and V5 central):

* ``heights``: the height of the lowest edge above the image bottom as a fraction of the image height, in
  ``[0, 1)``, measured to the edge pixel's centre; exactly ``1.0`` means *no edge found* (free floor up to the
  top of the image). Low = near obstacle, high = free, as in the paper.
* ``ranges_m``: the ground distance of that edge from the flat-floor pinhole formula
  ``d = h / tan(tilt + atan((v - cy) / fy))`` (conventions.md), ``v`` the edge row (rows grow downward),
  ``cy = (H - 1) / 2``, ``fy = fx = (W / 2) / tan(hfov / 2)`` (square pixels). ``d`` is the *forward* distance
  along the camera's heading (every pixel of one row sees the floor at the same forward distance); the
  distance along a column's own bearing is ``d / cos(bearing)`` (:meth:`CameraGeometry.column_bearings_rad`).
  Columns with no edge, or an edge at or above the horizon, read ``max_range_m``; all values are clipped to it.

The assumptions are the paper's: flat floor, obstacles touch the floor, untextured floor. Floor marks and
carpet seams break the last one and are reported as obstacles (figure 2b) — fusion with sonar fixes that.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt
from numba import njit

from drivers.errors import ConfigError
from drivers.geometry import N_VSONAR
from drivers.types import FloatArray, VisualSonar

Detector = Literal["canny", "sobel"]
GrayImage = npt.NDArray[np.uint8]


@dataclass(frozen=True, slots=True)
class CameraGeometry:
    """Where the camera sits and how it looks: the only calibration visual sonar needs.

    ``height_m`` is the optical centre's height above the floor, ``tilt_deg`` the pitch below the horizontal,
    ``hfov_deg`` the horizontal field of view. Defaults suit a B14 (about 0.6 m tall) with the camera on a
    pan-tilt head on top, pitched so the floor from ~0.45 m to ~3.7 m ahead fills a 4:3 image.
    """

    height_m: float = 0.75
    tilt_deg: float = 35.0
    hfov_deg: float = 60.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.height_m) and self.height_m > 0):
            raise ConfigError(f"camera height_m must be > 0, got {self.height_m!r}")
        if not (math.isfinite(self.tilt_deg) and -89.0 < self.tilt_deg < 89.0):
            raise ConfigError(f"camera tilt_deg must be in (-89, 89), got {self.tilt_deg!r}")
        if not (math.isfinite(self.hfov_deg) and 1.0 <= self.hfov_deg <= 170.0):
            raise ConfigError(f"camera hfov_deg must be in [1, 170], got {self.hfov_deg!r}")

    def focal_px(self, width_px: int) -> float:
        """Focal length in pixels (fx = fy) for an image ``width_px`` wide."""
        return (width_px / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    @staticmethod
    def principal_point(width_px: int, height_px: int) -> tuple[float, float]:
        """``(cx, cy)``: the image centre in pixel-centre coordinates (pixel (0, 0) is at (0, 0))."""
        return (width_px - 1) / 2.0, (height_px - 1) / 2.0

    def row_to_range_m(self, rows: npt.ArrayLike, width_px: int, height_px: int) -> FloatArray:
        """Forward ground distance of the floor seen at image row(s) ``rows`` (may be fractional).

        ``inf`` at or above the horizon. Not clipped.
        """
        v = np.asarray(rows, dtype=np.float64)
        _, cy = self.principal_point(width_px, height_px)
        angle = math.radians(self.tilt_deg) + np.arctan((v - cy) / self.focal_px(width_px))
        with np.errstate(divide="ignore"):
            d = np.where(angle > 1e-9, self.height_m / np.tan(np.maximum(angle, 1e-9)), np.inf)
        return np.asarray(d, dtype=np.float64)

    def range_to_row(self, range_m: float, width_px: int, height_px: int) -> float:
        """Inverse of :meth:`row_to_range_m`: the (fractional) row where the floor at ``range_m`` appears."""
        if not range_m > 0:
            raise ValueError(f"range_m must be > 0, got {range_m!r}")
        _, cy = self.principal_point(width_px, height_px)
        angle = math.atan(self.height_m / range_m) - math.radians(self.tilt_deg)
        return cy + self.focal_px(width_px) * math.tan(angle)

    def column_bearings_rad(self, width_px: int, n_columns: int = N_VSONAR) -> FloatArray:
        """Bearing of each column's centre in the camera frame, left to right (CCW positive: left > 0)."""
        bounds = column_bounds(width_px, n_columns)
        centres = (bounds[:-1] + bounds[1:] - 1) / 2.0
        cx, _ = self.principal_point(width_px, 2)
        return np.asarray(-np.arctan((centres - cx) / self.focal_px(width_px)), dtype=np.float64)


@dataclass(frozen=True, slots=True)
class VisualSonarParams:
    """Visual sonar settings (the ``[vsonar]`` config table; see :func:`params_from_mapping`).

    ``blur_ksize``: Gaussian kernel (odd; 0 or 1 = no blur). ``detector``: ``"canny"`` (thresholds
    ``canny_low``/``canny_high`` on the gradient magnitude) or ``"sobel"`` (``|dI/dy| >= sobel_threshold``, only
    horizontal-ish edges, cheaper). ``bottom_margin_frac``: fraction of the image height at the bottom that is
    not searched (robot body, border artefacts). ``column_percentile``: which low percentile of a column's
    pixel-column heights is reported (0 = the single lowest edge, 50 = the median).
    """

    geometry: CameraGeometry = field(default_factory=CameraGeometry)
    n_columns: int = N_VSONAR
    blur_ksize: int = 5
    detector: Detector = "canny"
    canny_low: float = 40.0
    canny_high: float = 100.0
    sobel_threshold: float = 60.0
    bottom_margin_frac: float = 0.02
    column_percentile: float = 25.0
    max_range_m: float = 6.0

    def __post_init__(self) -> None:
        if self.n_columns < 1:
            raise ConfigError(f"vsonar n_columns must be >= 1, got {self.n_columns!r}")
        if self.blur_ksize < 0 or (self.blur_ksize > 1 and self.blur_ksize % 2 == 0):
            raise ConfigError(f"vsonar blur_ksize must be 0, 1 or an odd number, got {self.blur_ksize!r}")
        if self.detector not in ("canny", "sobel"):
            raise ConfigError(f"vsonar detector must be 'canny' or 'sobel', got {self.detector!r}")
        if not 0 <= self.canny_low <= self.canny_high:
            raise ConfigError(f"vsonar needs 0 <= canny_low <= canny_high, got {self.canny_low!r}, {self.canny_high!r}")
        if not self.sobel_threshold > 0:
            raise ConfigError(f"vsonar sobel_threshold must be > 0, got {self.sobel_threshold!r}")
        if not 0 <= self.bottom_margin_frac < 0.5:
            raise ConfigError(f"vsonar bottom_margin_frac must be in [0, 0.5), got {self.bottom_margin_frac!r}")
        if not 0 <= self.column_percentile <= 100:
            raise ConfigError(f"vsonar column_percentile must be in [0, 100], got {self.column_percentile!r}")
        if not (math.isfinite(self.max_range_m) and self.max_range_m > 0):
            raise ConfigError(f"vsonar max_range_m must be > 0, got {self.max_range_m!r}")


_GEOMETRY_KEYS = frozenset(f.name for f in fields(CameraGeometry))
_PARAM_KEYS = frozenset(f.name for f in fields(VisualSonarParams)) - {"geometry"}


def params_from_mapping(values: Mapping[str, object], *, where: str = "vsonar") -> VisualSonarParams:
    """Build :class:`VisualSonarParams` from a flat table (e.g. TOML ``[vsonar]``).

    Keys: every field of :class:`VisualSonarParams` except ``geometry``, plus ``height_m``, ``tilt_deg`` and
    ``hfov_deg`` of :class:`CameraGeometry`. Raises :class:`ConfigError` naming ``where.key`` for an unknown key
    or a value of the wrong type or range.
    """
    unknown = sorted(set(values) - _GEOMETRY_KEYS - _PARAM_KEYS)
    if unknown:
        known = ", ".join(sorted(_GEOMETRY_KEYS | _PARAM_KEYS))
        raise ConfigError(f"unknown key {where}.{unknown[0]} (known: {known})")
    geo: dict[str, float] = {}
    rest: dict[str, object] = {}
    for key, value in values.items():
        if key in _GEOMETRY_KEYS:
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"{where}.{key} must be a number, got {value!r}")
            geo[key] = float(value)
        elif key in ("n_columns", "blur_ksize"):
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"{where}.{key} must be an integer, got {value!r}")
            rest[key] = value
        elif key == "detector":
            if not isinstance(value, str):
                raise ConfigError(f"{where}.{key} must be a string, got {value!r}")
            rest[key] = value
        else:
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"{where}.{key} must be a number, got {value!r}")
            rest[key] = float(value)
    try:
        return VisualSonarParams(geometry=CameraGeometry(**geo), **rest)  # type: ignore[arg-type]
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def column_bounds(width_px: int, n_columns: int = N_VSONAR) -> npt.NDArray[np.int64]:
    """Pixel-column boundaries of the ``n_columns`` columns: column k spans ``[b[k], b[k + 1])``."""
    if width_px < n_columns:
        raise ValueError(f"image width {width_px} px is narrower than {n_columns} columns")
    return np.rint(np.linspace(0, width_px, n_columns + 1)).astype(np.int64)


@dataclass(frozen=True, slots=True)
class VisualSonarDetail:
    """Everything :func:`analyze` found, for :func:`annotate` and debugging.

    ``edge_rows[u]``: lowest edge row of pixel column ``u`` (-1 = none). ``rows[k]``: the row reported for column
    ``k`` (-1 = none). ``bounds``: column boundaries (see :func:`column_bounds`). ``search_limit``: rows at and
    below this index were not searched (the bottom margin).
    """

    heights: FloatArray
    ranges_m: FloatArray
    rows: npt.NDArray[np.int64]
    edge_rows: npt.NDArray[np.int64]
    bounds: npt.NDArray[np.int64]
    search_limit: int
    params: VisualSonarParams

    def as_visual_sonar(self, stamp_s: float) -> VisualSonar:
        return VisualSonar(stamp_s=stamp_s, heights=self.heights, ranges_m=self.ranges_m)


def _as_gray(image: npt.NDArray[np.generic]) -> GrayImage:
    arr = np.asarray(image)
    if arr.ndim == 3 and arr.shape[2] in (3, 4):
        code = cv2.COLOR_BGR2GRAY if arr.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        arr = cv2.cvtColor(np.ascontiguousarray(arr, dtype=np.uint8), code)
    if arr.ndim != 2:
        raise ValueError(f"expected a gray (H, W) or BGR (H, W, 3) image, got shape {arr.shape}")
    if arr.dtype != np.uint8:
        raise ValueError(f"expected a uint8 image, got dtype {arr.dtype}")
    return np.ascontiguousarray(arr)


def _edge_response(img: GrayImage, params: VisualSonarParams) -> tuple[npt.NDArray[np.integer], int]:
    """The detector's raw output and the threshold at which a pixel counts as an edge."""
    k = params.blur_ksize
    blurred = cv2.GaussianBlur(img, (k, k), 0) if k > 1 else img
    if params.detector == "canny":
        return np.asarray(cv2.Canny(blurred, params.canny_low, params.canny_high), dtype=np.uint8), 1
    grad = np.asarray(cv2.Sobel(blurred, cv2.CV_16S, 0, 1, ksize=3), dtype=np.int16)
    return grad, math.ceil(params.sobel_threshold)


def edge_map(image: GrayImage, params: VisualSonarParams) -> npt.NDArray[np.bool_]:
    """The boolean edge image the column search runs on (same shape as ``image``)."""
    response, threshold = _edge_response(_as_gray(image), params)
    return np.asarray(np.abs(response.astype(np.int32)) >= threshold)


@njit(cache=True)
def _lowest_edges(response: npt.NDArray[np.integer], threshold: int, limit: int) -> npt.NDArray[np.int64]:
    """Per pixel column, the largest row below ``limit`` where ``|response| >= threshold`` (-1: none).

    Scans whole rows upward from the bottom (contiguous memory) and stops once every column has its edge.
    """
    width = response.shape[1]
    rows = np.full(width, -1, dtype=np.int64)
    missing = width
    for i in range(limit - 1, -1, -1):
        for j in range(width):
            if rows[j] < 0 and abs(response[i, j]) >= threshold:
                rows[j] = i
                missing -= 1
        if missing == 0:
            break
    return rows


def analyze(image: npt.NDArray[np.generic], params: VisualSonarParams | None = None) -> VisualSonarDetail:
    """Run visual sonar on one image (gray uint8, or BGR which is converted). Raises ``ValueError`` on a bad
    image (wrong shape or dtype, narrower than the number of columns, or too short to search)."""
    p = params if params is not None else VisualSonarParams()
    img = _as_gray(image)
    height_px, width_px = img.shape
    bounds = column_bounds(width_px, p.n_columns)
    limit = height_px - round(p.bottom_margin_frac * height_px)
    if limit < 2:
        raise ValueError(f"image height {height_px} px leaves nothing to search above the bottom margin")
    response, threshold = _edge_response(img, p)
    edge_rows = _lowest_edges(response, threshold, limit)
    found = edge_rows >= 0
    # Per pixel column height above the image bottom, to the pixel centre; 1.0 = none.
    pix_heights = np.where(found, (height_px - 0.5 - edge_rows) / height_px, 1.0)
    n = p.n_columns
    heights = np.empty(n, dtype=np.float64)
    for k in range(n):
        seg = pix_heights[bounds[k]:bounds[k + 1]]
        # "lower" order statistic: always an actual pixel column's value, never a blend of "edge" and "none".
        idx = math.floor(p.column_percentile / 100.0 * (seg.size - 1))
        heights[k] = np.partition(seg, idx)[idx]
    has = heights < 1.0
    rows = np.where(has, np.rint(height_px - 0.5 - heights * height_px), -1).astype(np.int64)
    ranges = p.geometry.row_to_range_m(np.where(has, rows, 0), width_px, height_px)
    ranges = np.where(has, np.minimum(ranges, p.max_range_m), p.max_range_m)
    return VisualSonarDetail(heights=heights, ranges_m=np.asarray(ranges, dtype=np.float64), rows=rows,
                             edge_rows=edge_rows, bounds=bounds, search_limit=limit, params=p)


def extract(image: npt.NDArray[np.generic], params: VisualSonarParams | None = None, *,
            stamp_s: float = 0.0) -> VisualSonar:
    """:func:`analyze` reduced to the :class:`drivers.types.VisualSonar` value the data path carries."""
    return analyze(image, params).as_visual_sonar(stamp_s)


def annotate(image: npt.NDArray[np.generic], result: VisualSonarDetail, *,
             scale: int | None = None) -> npt.NDArray[np.uint8]:
    """A BGR picture of what the sensor saw, ``scale`` times the image size (default: about 640 px wide, so the
    labels are legible).

    Yellow: column boundaries; dark cyan: the bottom margin line; red dots: each pixel column's lowest edge;
    green bar: the value reported for the column; labels ``Vk height range``; ``--`` where nothing was found.
    """
    gray = _as_gray(image)
    height_px, width_px = gray.shape
    if scale is None:
        scale = max(1, round(640 / width_px))
    if scale < 1:
        raise ValueError(f"scale must be >= 1, got {scale}")
    big = cv2.resize(gray, (width_px * scale, height_px * scale), interpolation=cv2.INTER_NEAREST)
    out = np.ascontiguousarray(cv2.cvtColor(big, cv2.COLOR_GRAY2BGR))
    s = scale

    def y_of(row: float) -> int:
        return round((row + 0.5) * s)

    cv2.line(out, (0, y_of(result.search_limit - 0.5)), (width_px * s - 1, y_of(result.search_limit - 0.5)),
             (128, 128, 0), 1)
    for u, row in enumerate(result.edge_rows):
        if row >= 0:
            cv2.circle(out, (round((u + 0.5) * s), y_of(float(row))), max(1, s // 2), (0, 0, 255), -1)
    font = cv2.FONT_HERSHEY_SIMPLEX
    text_scale = width_px * s / 640.0  # labels sized to the output width (an 8th of it per column)
    font_scale = 0.64 * text_scale
    for k in range(len(result.heights)):
        x0, x1 = int(result.bounds[k]) * s, int(result.bounds[k + 1]) * s
        if k > 0:
            cv2.line(out, (x0, 0), (x0, height_px * s - 1), (0, 220, 220), 1)
        if result.rows[k] >= 0:
            y = y_of(float(result.rows[k]))
            cv2.line(out, (x0 + 2, y), (x1 - 3, y), (0, 255, 0), max(2, s))
            labels = [f"V{k + 1}", f"{result.heights[k]:.2f}", f"{result.ranges_m[k]:.2f}m"]
        else:
            labels = [f"V{k + 1}", "1.00", "--"]
        for i, text in enumerate(labels):
            org = (x0 + 3, round((17 + 15 * i) * text_scale))
            cv2.putText(out, text, org, font, font_scale, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(out, text, org, font, font_scale, (255, 255, 255), 1, cv2.LINE_AA)
    return np.asarray(out, dtype=np.uint8)
