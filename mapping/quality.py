"""Map quality against ground truth: cell accuracy and wall coverage.

Ground truth is the world's walls as an ``(N, 4)`` array of segments ``x0, y0, x1, y1`` plus circles
``(M, 3)`` ``cx, cy, r`` (cylinders), metres, rasterised onto the grid's cells:

* *wall cells*: cells a segment or a circle's rim passes through (sampled every quarter cell);
* *truth occupied*: wall cells plus the cells whose centres lie inside a circle (a solid cylinder).

A cell of the map is *classified* occupied when observed with a value above ``occupied_above``, free when
observed with a value below ``free_below`` (by default: the value's sign). Scores:

* **cell accuracy** — over classified cells, the fraction classified right: an occupied cell is right when a
  truth-occupied cell lies within ``tolerance_cells`` (Chebyshev distance; sonar blurs a wall over a cell or
  two, and the paper's figures are judged the same way), a free cell is right when it is not truth-occupied
  and, with ``free_space_seed_m`` given, lies in the free space reachable from that point (4-connected flood fill
  through the cells that are not truth-occupied): free space painted *behind* a wall — paper 000's "horns",
  which "wrongly indicate free space", and its illusory holes in corners — is then an error, as it is for a
  robot planning a path through it. Without a seed every cell off the walls counts as free (an open world);
* **wall coverage** — the fraction of truth wall cells with a cell classified occupied within
  ``tolerance_cells``;
* also ``occupied_precision`` and ``free_accuracy`` (the two halves of the accuracy) and
  ``observed_wall_coverage`` (coverage over the wall cells that have an observed cell within tolerance, i.e.
  discounting walls the robot never looked at) and ``leaked_free_cells`` (free cells outside the reachable
  free space; 0 without a seed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypedDict, Unpack

import numba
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
    leaked_free_cells: int = 0

    def as_row(self) -> str:
        """One line for a table: accuracy, coverage, precision, free accuracy, counts."""
        return (
            f"acc {self.cell_accuracy:6.3f}  cover {self.wall_coverage:6.3f}  occ-prec {self.occupied_precision:6.3f}"
            f"  free-acc {self.free_accuracy:6.3f}  seen-cover {self.observed_wall_coverage:6.3f}"
            f"  cells {self.classified_cells}  leaked {self.leaked_free_cells}"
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


@numba.njit(cache=True)
def _flood_fill(blocked: npt.NDArray[np.bool_], row: int, col: int) -> npt.NDArray[np.bool_]:  # pragma: no cover
    """Cells 4-connected to ``(row, col)`` through cells that are not ``blocked`` (the start included)."""
    rows, cols = blocked.shape
    reached = np.zeros((rows, cols), dtype=np.bool_)
    stack = np.empty(rows * cols, dtype=np.int64)
    reached[row, col] = True
    stack[0] = row * cols + col
    top = 1
    while top > 0:
        top -= 1
        r, c = divmod(stack[top], cols)
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            nr, nc = r + dr, c + dc
            if 0 <= nr < rows and 0 <= nc < cols and not reached[nr, nc] and not blocked[nr, nc]:
                reached[nr, nc] = True
                stack[top] = nr * cols + nc
                top += 1
    return reached


def reachable_free_space(
    truth_occupied: npt.NDArray[np.bool_], origin_m: tuple[float, float], resolution_m: float,
    seed_m: tuple[float, float],
) -> npt.NDArray[np.bool_]:
    """The truly free cells: those reachable from ``seed_m`` (world, metres) without crossing a truth-occupied cell.

    Raises ``ValueError`` when the seed lies outside the grid or on a truth-occupied cell.
    """
    rows, cols = truth_occupied.shape
    col = math.floor((seed_m[0] - origin_m[0]) / resolution_m)
    row = math.floor((seed_m[1] - origin_m[1]) / resolution_m)
    if not (0 <= row < rows and 0 <= col < cols):
        raise ValueError(f"free_space_seed_m {seed_m!r} is outside the grid")
    if truth_occupied[row, col]:
        raise ValueError(f"free_space_seed_m {seed_m!r} lies on a wall or obstacle")
    return np.asarray(_flood_fill(np.ascontiguousarray(truth_occupied), row, col), dtype=np.bool_)


def _ratio(num: int, den: int) -> float:
    return num / den if den else math.nan


class ScoreOptions(TypedDict, total=False):
    """The keyword arguments of :func:`score_cells` (meaning and defaults there), for functions that pass
    them on unchanged, so the defaults are stated once."""

    tolerance_cells: int
    occupied_above: float
    free_below: float
    free_space_seed_m: tuple[float, float] | None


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
    free_space_seed_m: tuple[float, float] | None = None,
) -> MapQuality:
    """Score cell arrays in grid order (``values`` in [-1, 1], ``observed`` bool, same shape) against the truth.

    A cell is classified occupied when observed and ``value > occupied_above``, free when observed and
    ``value < free_below`` (defaults: the sign of the value; cells at exactly 0 are unclassified).
    ``free_space_seed_m``: a point of the free space (e.g. where the robot started); free cells not reachable
    from it count as wrong (module docstring).

    Raises:
        ValueError: shapes differ, a negative tolerance, ``free_below > occupied_above``, or a seed outside the
        grid or on a wall.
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
    truly_free = ~truth_occ
    if free_space_seed_m is not None:
        truly_free = reachable_free_space(truth_occ, origin_m, resolution_m, free_space_seed_m)
    free_right = int(np.count_nonzero(free & truly_free))
    leaked = int(np.count_nonzero(free & ~truly_free & ~truth_occ))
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
        leaked_free_cells=leaked,
    )
