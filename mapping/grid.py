"""The occupancy grid: a fixed rectangle of square cells in the world frame, painted by a sensor model.

Conventions (paper 000 section 4.1, conventions.md):

* **Cells.** ``values[row, col]`` (float32, shape ``(rows, cols)``, row-major). Cell ``(col, row) = (0, 0)`` is
  the lower-left cell; its lower-left corner is ``origin_m``. Column index grows with world x, row index with
  world y, so row 0 lies at the origin's y (this is ROS ``nav_msgs/OccupancyGrid`` order: cell (1, 0) is next in
  x). Cell ``(col, row)`` covers ``x ∈ [ox + col·res, ox + (col+1)·res)``, ``y ∈ [oy + row·res, oy + (row+1)·res)``.
* **Values** in [-1, 1]: 0 no information, positive occupied (+1 certain), negative free (−1 certain).
  ``observed`` (bool, same shape) tells "never painted" from "painted to exactly 0".
* **Index order.** :meth:`OccupancyGrid.world_to_cell` returns ``(col, row)`` — x first, like the world
  coordinates — while arrays are indexed ``values[row, col]``.

The grid does not grow; readings reaching outside it are clipped to it.
"""

from __future__ import annotations

import logging
import math
from typing import overload

import numpy as np
import numpy.typing as npt

from mapping.approx import GaussianCoefficients, gaussian_coefficients, half_tanh_coefficients
from mapping.kernels import paint_gaussian_ring, paint_logodds_ring
from mapping.sensor_models import GaussianSensorModel, LogOddsSensorModel, SensorModel

log = logging.getLogger(__name__)

# ROS map_server / Nav2 defaults for the trinary view (probability p = (v + 1) / 2).
OCCUPIED_THRESH = 0.65
FREE_THRESH = 0.25


class OccupancyGrid:
    """A 2-D occupancy grid painted with range readings.

    Args:
        width_m, height_m: extent in x and y, metres; the grid has ``round(width_m / resolution_m)`` columns
            and ``round(height_m / resolution_m)`` rows (at least one each).
        resolution_m: cell side, metres.
        origin_m: world ``(x, y)`` of the lower-left corner of cell (0, 0), metres.
        max_range_m: readings at or beyond this are "no obstacle seen": free space to this range, no obstacle.
        model: the sensor model (default :class:`~mapping.sensor_models.GaussianSensorModel`).

    Raises:
        ValueError: on a non-finite or non-positive size, resolution or maximum range, or an unknown model.
    """

    def __init__(
        self,
        width_m: float,
        height_m: float,
        resolution_m: float,
        origin_m: tuple[float, float] = (0.0, 0.0),
        *,
        max_range_m: float = 6.0,
        model: SensorModel | None = None,
    ) -> None:
        for name, value in (("width_m", width_m), ("height_m", height_m), ("resolution_m", resolution_m),
                            ("max_range_m", max_range_m)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"OccupancyGrid {name} must be a finite number > 0, got {value!r}")
        ox, oy = (float(v) for v in origin_m)
        if not (math.isfinite(ox) and math.isfinite(oy)):
            raise ValueError(f"OccupancyGrid origin_m must be finite, got {origin_m!r}")
        if model is None:
            model = GaussianSensorModel()
        if not isinstance(model, GaussianSensorModel | LogOddsSensorModel):
            raise ValueError(f"OccupancyGrid model must be GaussianSensorModel or LogOddsSensorModel, got {model!r}")
        self._res = float(resolution_m)
        self._origin = (ox, oy)
        self._max_range = float(max_range_m)
        self._model: SensorModel = model
        self._cols = max(1, round(width_m / resolution_m))
        self._rows = max(1, round(height_m / resolution_m))
        shape = (self._rows, self._cols)
        self._values = np.zeros(shape, dtype=np.float32)
        self._observed = np.zeros(shape, dtype=np.bool_)
        # Log-odds state, only for the log-odds model; the kernels' polynomial coefficients.
        self._logodds: npt.NDArray[np.float32] | None = None
        self._tanh_coef: npt.NDArray[np.float64] | None = None
        self._gauss: GaussianCoefficients | None = None
        if isinstance(model, GaussianSensorModel):
            self._gauss = gaussian_coefficients(
                model.beam_half_width_rad, model.free_radial_sigma_frac, model.free_angular_sigma_rad,
                model.occupied_angular_sigma_rad,
            )
        else:
            self._logodds = np.zeros(shape, dtype=np.float32)
            self._tanh_coef = half_tanh_coefficients()

    # --- geometry -------------------------------------------------------------------------------------------

    @property
    def resolution_m(self) -> float:
        return self._res

    @property
    def origin_m(self) -> tuple[float, float]:
        """World ``(x, y)`` of the lower-left corner of cell (0, 0)."""
        return self._origin

    @property
    def width(self) -> int:
        """Number of columns (cells along x)."""
        return self._cols

    @property
    def height(self) -> int:
        """Number of rows (cells along y)."""
        return self._rows

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)``, the shape of :attr:`values`."""
        return self._rows, self._cols

    @property
    def width_m(self) -> float:
        return self._cols * self._res

    @property
    def height_m(self) -> float:
        return self._rows * self._res

    @property
    def max_range_m(self) -> float:
        return self._max_range

    @property
    def model(self) -> SensorModel:
        return self._model

    @overload
    def world_to_cell(self, x: float, y: float) -> tuple[int, int]: ...
    @overload
    def world_to_cell(
        self, x: npt.ArrayLike, y: npt.ArrayLike
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]: ...

    def world_to_cell(self, x: npt.ArrayLike, y: npt.ArrayLike) -> tuple[object, object]:
        """``(col, row)`` of the cell containing world point ``(x, y)`` (metres); index ``values[row, col]``.

        Scalars give Python ints, arrays give int64 arrays. Points outside the grid give indices outside
        ``[0, width)`` × ``[0, height)`` (no clipping); check with :meth:`contains`.
        """
        col = np.floor((np.asarray(x, dtype=np.float64) - self._origin[0]) / self._res).astype(np.int64)
        row = np.floor((np.asarray(y, dtype=np.float64) - self._origin[1]) / self._res).astype(np.int64)
        if col.ndim == 0 and row.ndim == 0:
            return int(col), int(row)
        return col, row

    @overload
    def cell_to_world(self, col: int, row: int) -> tuple[float, float]: ...
    @overload
    def cell_to_world(
        self, col: npt.ArrayLike, row: npt.ArrayLike
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...

    def cell_to_world(self, col: npt.ArrayLike, row: npt.ArrayLike) -> tuple[object, object]:
        """World ``(x, y)`` (metres) of the centre of cell ``(col, row)``; scalars give floats, arrays arrays."""
        x = self._origin[0] + (np.asarray(col, dtype=np.float64) + 0.5) * self._res
        y = self._origin[1] + (np.asarray(row, dtype=np.float64) + 0.5) * self._res
        if x.ndim == 0 and y.ndim == 0:
            return float(x), float(y)
        return x, y

    @overload
    def contains(self, col: int, row: int) -> bool: ...
    @overload
    def contains(self, col: npt.ArrayLike, row: npt.ArrayLike) -> npt.NDArray[np.bool_]: ...

    def contains(self, col: npt.ArrayLike, row: npt.ArrayLike) -> bool | npt.NDArray[np.bool_]:
        """Whether cell ``(col, row)`` is inside the grid (element-wise for arrays)."""
        c = np.asarray(col)
        r = np.asarray(row)
        inside = (c >= 0) & (c < self._cols) & (r >= 0) & (r < self._rows)
        return bool(inside) if inside.ndim == 0 else inside

    # --- state ----------------------------------------------------------------------------------------------

    @property
    def values(self) -> npt.NDArray[np.float32]:
        """Cell values in [-1, 1], float32 ``(rows, cols)``: a read-only view of the live array (copy to keep)."""
        view = self._values.view()
        view.flags.writeable = False
        return view

    @property
    def observed(self) -> npt.NDArray[np.bool_]:
        """Cells painted at least once, bool ``(rows, cols)``: a read-only view of the live array."""
        view = self._observed.view()
        view.flags.writeable = False
        return view

    @property
    def logodds(self) -> npt.NDArray[np.float32] | None:
        """The log-odds state for the log-odds model (read-only view), ``None`` for the Gaussian model."""
        if self._logodds is None:
            return None
        view = self._logodds.view()
        view.flags.writeable = False
        return view

    def to_int8(self) -> npt.NDArray[np.int8]:
        """``round(100 · value)`` as int8 ``(rows, cols)``, row-major (the ``grid`` topic's ``data``)."""
        out: npt.NDArray[np.int8] = np.rint(self._values * np.float32(100.0)).astype(np.int8)
        return out

    def trinary(
        self, occupied_thresh: float = OCCUPIED_THRESH, free_thresh: float = FREE_THRESH
    ) -> npt.NDArray[np.int8]:
        """Three-way classification, int8 ``(rows, cols)``: +1 occupied, −1 free, 0 unknown.

        With ``p = (value + 1) / 2``: occupied when observed and ``p > occupied_thresh``, free when observed and
        ``p < free_thresh``, unknown otherwise (ROS map_server's trinary rule, Nav2's default thresholds).
        """
        p = (self._values.astype(np.float64) + 1.0) * 0.5
        out = np.zeros(self.shape, dtype=np.int8)
        out[self._observed & (p > occupied_thresh)] = 1
        out[self._observed & (p < free_thresh)] = -1
        return out

    def reset(self) -> None:
        """Forget everything: all cells unknown and unobserved."""
        self._values.fill(0.0)
        self._observed.fill(False)
        if self._logodds is not None:
            self._logodds.fill(0.0)

    def copy(self) -> OccupancyGrid:
        """An independent deep copy (same geometry, model and cell state)."""
        other = OccupancyGrid.__new__(OccupancyGrid)
        other.__dict__.update(self.__dict__)
        other._values = self._values.copy()
        other._observed = self._observed.copy()
        if self._logodds is not None:
            other._logodds = self._logodds.copy()
        return other

    # --- painting -------------------------------------------------------------------------------------------

    def integrate(
        self,
        pose: tuple[float, float, float] | npt.ArrayLike,
        ranges_m: npt.ArrayLike,
        bearings_rad: npt.ArrayLike,
        ring_radius_m: float = 0.0,
    ) -> None:
        """Paint one ring of range readings taken at ``pose``.

        Args:
            pose: robot ``(x_m, y_m, theta_rad)`` in the world frame.
            ranges_m: one range per bearing, metres, measured from the sensor. At or beyond ``max_range_m``:
                no obstacle seen (free space to ``max_range_m``). NaN or ``<= 0``: no reading, skipped.
            bearings_rad: each sensor's bearing in the robot frame (counter-clockwise from the heading).
            ring_radius_m: the sensors sit on a circle of this radius around the robot centre, each facing
                outward along its bearing; ranges are measured from there.

        Raises:
            ValueError: pose not three finite numbers, ranges and bearings of different lengths, non-finite
                bearings or a negative ring radius.
        """
        p = np.asarray(pose, dtype=np.float64).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"integrate: pose must be three finite numbers (x_m, y_m, theta_rad), got {pose!r}")
        ranges = np.ascontiguousarray(ranges_m, dtype=np.float64).reshape(-1)
        bearings = np.ascontiguousarray(bearings_rad, dtype=np.float64).reshape(-1)
        if ranges.shape != bearings.shape:
            raise ValueError(f"integrate: {ranges.size} ranges but {bearings.size} bearings")
        if not np.all(np.isfinite(bearings)):
            raise ValueError("integrate: bearings_rad must be finite")
        if not (math.isfinite(ring_radius_m) and ring_radius_m >= 0.0):
            raise ValueError(f"integrate: ring_radius_m must be >= 0, got {ring_radius_m!r}")
        ox, oy = self._origin
        model = self._model
        if isinstance(model, GaussianSensorModel):
            g = self._gauss
            assert g is not None
            paint_gaussian_ring(
                self._values, self._observed, ox, oy, self._res, p[0], p[1], p[2], ranges, bearings,
                float(ring_radius_m), self._max_range, model.beam_half_width_rad, model.free_amplitude,
                model.occupied_amplitude, model.radial_sigma_m(self._res), model.half_thickness_m(self._res),
                g.a_frac, g.b_free, g.b_occ, g.coef, g.fast,
            )
        else:
            assert self._logodds is not None and self._tanh_coef is not None
            paint_logodds_ring(
                self._values, self._observed, self._logodds, ox, oy, self._res,
                p[0], p[1], p[2], ranges, bearings, float(ring_radius_m), self._max_range,
                model.beam_half_width_rad, model.half_thickness_m(self._res),
                model.l_hit, model.l_miss, model.l_min, model.l_max, self._tanh_coef,
            )

    def __repr__(self) -> str:
        return (
            f"OccupancyGrid({self._cols}x{self._rows} cells at {self._res} m, origin {self._origin}, "
            f"{type(self._model).__name__})"
        )
