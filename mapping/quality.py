"""Map quality against ground truth: cell accuracy and wall coverage.

Ground truth is the world's walls as an ``(N, 4)`` array of segments ``x0, y0, x1, y1`` plus circles
``(M, 3)`` ``cx, cy, r`` (cylinders), metres, rasterised onto the grid's cells:

* *wall cells*: cells a segment or a circle's rim passes through (sampled every quarter cell);
* *truth occupied*: wall cells plus the cells whose centres lie inside a circle (a solid cylinder).

A cell of the map is *classified* occupied when observed with a value above ``occupied_above``, free when
observed with a value below ``free_below`` (by default: the value's sign). Scores:

* **cell accuracy** — over classified cells, the fraction classified right: an occupied cell is right when a
  truth-occupied cell lies within ``tolerance_cells`` (Chebyshev distance; sonar blurs a wall over a cell or
  two, and the paper's figures are judged the same way), a free cell is right when it is not truth-occupied;
* **wall coverage** — the fraction of truth wall cells with a cell classified occupied within
  ``tolerance_cells``;
* also ``occupied_precision`` and ``free_accuracy`` (the two halves of the accuracy) and
  ``observed_wall_coverage`` (coverage over the wall cells that have an observed cell within tolerance, i.e.
  discounting walls the robot never looked at).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypedDict, Unpack

import numpy as np
import numpy.typing as npt

from mapping.grid import OccupancyGrid


@dataclass(frozen=True, slots=True)
class MapQuality:
    """Scores in [0, 1] (NaN when their denominator is empty) and the counts behind them."""

    cell_accuracy: float
    wall_coverage: float
    occupied_precision: float
    free_accuracy: float
    observed_wall_coverage: float
    classified_cells: int
    occupied_cells: int
    truth_wall_cells: int

    def as_row(self) -> str:
        """One line for a table: accuracy, coverage, precision, free accuracy, counts."""
        return (
            f"acc {self.cell_accuracy:6.3f}  cover {self.wall_coverage:6.3f}  occ-prec {self.occupied_precision:6.3f}"
            f"  free-acc {self.free_accuracy:6.3f}  seen-cover {self.observed_wall_coverage:6.3f}"
            f"  cells {self.classified_cells}"
        )


def _mark_points(mask: npt.NDArray[np.bool_], col: npt.NDArray[np.int64], row: npt.NDArray[np.int64]) -> None:
    rows, cols = mask.shape
    ok = (col >= 0) & (col < cols) & (row >= 0) & (row < rows)
    mask[row[ok], col[ok]] = True


def rasterize_truth(
    shape: tuple[int, int],
    origin_m: tuple[float, float],
    resolution_m: float,
    segments: npt.ArrayLike,
    circles: npt.ArrayLike | None = None,
) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """``(wall, occupied)`` bool masks of shape ``(rows, cols)`` in grid order (see the module docstring)."""
    wall = np.zeros(shape, dtype=np.bool_)
    ox, oy = origin_m
    step = resolution_m / 4.0
    segs = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    for x0, y0, x1, y1 in segs:
        n = max(2, math.ceil(math.hypot(x1 - x0, y1 - y0) / step) + 1)
        t = np.linspace(0.0, 1.0, n)
        xs, ys = x0 + t * (x1 - x0), y0 + t * (y1 - y0)
        _mark_points(wall, np.floor((xs - ox) / resolution_m).astype(np.int64),
                     np.floor((ys - oy) / resolution_m).astype(np.int64))
    occupied = wall.copy()
    if circles is not None:
        circ = np.asarray(circles, dtype=np.float64).reshape(-1, 3)
        xc = ox + (np.arange(shape[1]) + 0.5) * resolution_m
        yc = oy + (np.arange(shape[0]) + 0.5) * resolution_m
        for cx, cy, r in circ:
            n = max(16, math.ceil(2 * math.pi * r / step))
            a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
            xs, ys = cx + r * np.cos(a), cy + r * np.sin(a)
            cols = np.floor((xs - ox) / resolution_m).astype(np.int64)
            rows = np.floor((ys - oy) / resolution_m).astype(np.int64)
            _mark_points(wall, cols, rows)
            _mark_points(occupied, cols, rows)
            inside = (xc[None, :] - cx) ** 2 + (yc[:, None] - cy) ** 2 <= r * r
            occupied |= inside
    return wall, occupied


def dilate(mask: npt.NDArray[np.bool_], cells: int) -> npt.NDArray[np.bool_]:
    """``mask`` grown by ``cells`` in every direction (a (2k+1)² square, i.e. Chebyshev distance ≤ k)."""
    if cells <= 0:
        return mask.copy()
    rows, cols = mask.shape
    padded = np.pad(mask, cells)
    out = np.zeros_like(mask)
    for dr in range(2 * cells + 1):
        for dc in range(2 * cells + 1):
            out |= padded[dr : dr + rows, dc : dc + cols]
    return out


def _ratio(num: int, den: int) -> float:
    return num / den if den else math.nan


class ScoreOptions(TypedDict, total=False):
    """The keyword arguments of :func:`score_cells` (meaning and defaults there), for functions that pass
    them on unchanged, so the defaults are stated once."""

    tolerance_cells: int
    occupied_above: float
    free_below: float


def map_quality(
    grid: OccupancyGrid, segments: npt.ArrayLike, circles: npt.ArrayLike | None = None, **options: Unpack[ScoreOptions]
) -> MapQuality:
    """Score ``grid`` against the truth (module docstring); see :func:`score_cells` for the arguments."""
    return score_cells(grid.values, grid.observed, grid.origin_m, grid.resolution_m, segments, circles, **options)


def score_cells(  # noqa: PLR0917
    values: npt.NDArray[np.floating],
    observed: npt.NDArray[np.bool_],
    origin_m: tuple[float, float],
    resolution_m: float,
    segments: npt.ArrayLike,
    circles: npt.ArrayLike | None = None,
    *,
    tolerance_cells: int = 1,
    occupied_above: float = 0.0,
    free_below: float = 0.0,
) -> MapQuality:
    """Score cell arrays in grid order (``values`` in [-1, 1], ``observed`` bool, same shape) against the truth.

    A cell is classified occupied when observed and ``value > occupied_above``, free when observed and
    ``value < free_below`` (defaults: the sign of the value; cells at exactly 0 are unclassified).

    Raises:
        ValueError: shapes differ, a negative tolerance, or ``free_below > occupied_above``.
    """
    if values.shape != observed.shape or values.ndim != 2:
        raise ValueError(f"score_cells: values {values.shape} and observed {observed.shape} must be equal 2-D shapes")
    if tolerance_cells < 0:
        raise ValueError(f"score_cells: tolerance_cells must be >= 0, got {tolerance_cells!r}")
    if free_below > occupied_above:
        raise ValueError(f"score_cells: free_below {free_below!r} above occupied_above {occupied_above!r}")
    shape = (int(values.shape[0]), int(values.shape[1]))
    wall, truth_occ = rasterize_truth(shape, origin_m, resolution_m, segments, circles)
    occ = observed & (values > occupied_above)
    free = observed & (values < free_below)
    near_truth = dilate(truth_occ, tolerance_cells)
    occ_right = int(np.count_nonzero(occ & near_truth))
    free_right = int(np.count_nonzero(free & ~truth_occ))
    n_occ = int(np.count_nonzero(occ))
    n_free = int(np.count_nonzero(free))
    n_wall = int(np.count_nonzero(wall))
    covered = wall & dilate(occ, tolerance_cells)
    seen_wall = wall & dilate(observed, tolerance_cells)
    return MapQuality(
        cell_accuracy=_ratio(occ_right + free_right, n_occ + n_free),
        wall_coverage=_ratio(int(np.count_nonzero(covered)), n_wall),
        occupied_precision=_ratio(occ_right, n_occ),
        free_accuracy=_ratio(free_right, n_free),
        observed_wall_coverage=_ratio(int(np.count_nonzero(covered & seen_wall)), int(np.count_nonzero(seen_wall))),
        classified_cells=n_occ + n_free,
        occupied_cells=n_occ,
        truth_wall_cells=n_wall,
    )
