"""What the live mapper paints and how (paper 000 sections 4–5), sans-IO: shared by the daemon component
(:class:`b14d.mapper.Mapper`) and the offline replay (``b14d map``, :mod:`b14d.replay`), so both run *the same*
code.

* :class:`ScanSelector` — the integration rule, sans-IO. It is fed the odometry and sonar values in the order
  they arrived and decides which scans are painted: a scan is integrated when it holds at least one reading
  newer than the last integration (``SonarScan.stamps_s``) and the robot has moved ``min_travel_m``, turned
  ``min_turn_rad`` or ``period_s`` has passed since the last integration. The pose is the latest odometry
  (optionally drift-corrected with :class:`mapping.DriftCorrector`). Each decision is a :class:`Scan`.
* :class:`MapPainter` — paints :class:`Scan` s into two grids side by side: ``raw`` (the fresh sonar readings at
  :func:`drivers.geometry.ring_bearings_rad` from the 0.18 m ring) and ``fused`` (the 16 virtual sensors of
  :class:`b14d.fusion.VirtualSensors`, painted when one of the two sonars at the centre of the sensor's
  window is fresh, so both grids see comparable numbers of readings). A virtual range at or beyond the last
  distance bin means "nothing within the network's reach": free space out to there, no obstacle. The fused
  grid has its own sensor model (:meth:`MapperParams.virtual_sensor_model`) because a virtual sensor is not a
  sonar: it is an estimate of the range *along its axis* (trained on walls straight ahead), so its beam is
  narrow (±5.7° instead of the transducer's ±15° lobe; the 11° gaps between neighbouring beams fill in as the
  robot moves and turns) and its obstacle thin (radial σ 3 cm instead of 5 cm, which paints ±10 cm, four
  cells: the confident readings err by a few centimetres and a thin mark lets the neighbours' free space
  correct them). With ``virtual_max_sigma_m`` set (``VIRTUAL_MAX_SIGMA_M``), readings whose predictive spread
  (:meth:`b14d.fusion.VirtualSensors.predict_with_sigma`) exceeds it are not painted: mostly the 1-3 m readings
  the small training room hardly covers (bench_maplive, whole wander, 10,000-sample model: median error 0.18 m
  at 1-2 m and 0.80 m at 2-3 m true range, against 0.08 m under 1 m). With ``virtual_sonar_gate`` set
  (``VIRTUAL_SONAR_GATE``), each virtual reading is first validated against the centre sonars of its window
  (:func:`b14d.fusion.refine_with_sonar`) — before the confidence gate, which a refined reading then passes.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from b14d.fusion import CENTRE_SONARS, VirtualSensors, refine_with_sonar
from drivers.geometry import B14_RING_RADIUS_M, N_SONARS, ring_bearings_rad, wrap_angle_rad
from mapping import DriftCorrector, GaussianSensorModel, OccupancyGrid

__all__ = ["VIRTUAL_MAX_SIGMA_M", "VIRTUAL_SONAR_GATE", "MapPainter", "MapperParams", "Scan", "ScanSelector"]

RING_BEARINGS_RAD = ring_bearings_rad()

VIRTUAL_MAX_SIGMA_M = 0.2  # the confidence gate of the demo and the benchmark (module docstring)
VIRTUAL_SONAR_GATE = 1.0  # the demo's and the benchmark's sonar validation gate, in sigmas (b14d.fusion)


@dataclass(frozen=True)
class MapperParams:
    """Geometry of the live grid and the integration rule (units in the names).

    ``origin_m`` ``None``: the grid is centred on the first odometry pose (so the start is inside).
    ``grid_hz`` 0: publish after every integration. ``virtual_max_range_m`` ``None``: the lower edge of the
    last distance bin of the virtual sensors' network.
    """

    width_m: float = 8.0
    height_m: float = 8.0
    resolution_m: float = 0.05
    origin_m: tuple[float, float] | None = None
    max_range_m: float = 6.0
    ring_radius_m: float = B14_RING_RADIUS_M
    min_travel_m: float = 0.05
    min_turn_rad: float = math.radians(5.0)
    period_s: float = 1.0
    grid_hz: float = 2.0
    drift_radpm: float = 0.0
    virtual_max_range_m: float | None = None
    # None (default, the paper's rule): paint every virtual reading. ``b14d demo`` and bench_maplive use
    # VIRTUAL_MAX_SIGMA_M: a model that learnt little (or inputs unlike its training set) then paints nothing.
    virtual_max_sigma_m: float | None = None
    # 0 (default, the paper's rule): the network's readings as they are. ``b14d demo`` and bench_maplive use
    # VIRTUAL_SONAR_GATE: validate each reading against its window's centre sonars (b14d.fusion.refine_with_sonar).
    virtual_sonar_gate: float = 0.0
    virtual_beam_half_width_rad: float = 0.10
    virtual_occupied_radial_sigma_m: float = 0.03
    virtual_occupied_angular_sigma_rad: float = 0.05
    history_limit: int = 200_000

    def __post_init__(self) -> None:
        for name in ("width_m", "height_m", "resolution_m", "max_range_m", "min_travel_m", "min_turn_rad",
                     "period_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"mapping.{name} must be a finite number > 0, got {value!r}")
        if not (math.isfinite(self.grid_hz) and self.grid_hz >= 0):
            raise ValueError(f"mapping.grid_hz must be >= 0, got {self.grid_hz!r}")
        if not math.isfinite(self.drift_radpm):
            raise ValueError(f"mapping.drift_radpm must be finite, got {self.drift_radpm!r}")
        if not (math.isfinite(self.ring_radius_m) and self.ring_radius_m >= 0):
            raise ValueError(f"mapping.ring_radius_m must be >= 0, got {self.ring_radius_m!r}")
        if not (math.isfinite(self.virtual_sonar_gate) and self.virtual_sonar_gate >= 0):
            raise ValueError(
                f"mapping.virtual_sonar_gate must be a finite number >= 0, got {self.virtual_sonar_gate!r}")
        if self.virtual_max_sigma_m is not None and not self.virtual_max_sigma_m > 0:
            raise ValueError(f"mapping.virtual_max_sigma_m must be > 0 or None, got {self.virtual_max_sigma_m!r}")
        self.virtual_sensor_model()  # validates the virtual model's fields (ValueError naming the field)

    def virtual_sensor_model(self) -> GaussianSensorModel:
        """The Gaussian model of the fused grid: the paper's, narrowed for along-axis virtual ranges."""
        return dataclasses.replace(
            GaussianSensorModel(), beam_half_width_rad=self.virtual_beam_half_width_rad,
            occupied_radial_sigma_m=self.virtual_occupied_radial_sigma_m,
            occupied_angular_sigma_rad=self.virtual_occupied_angular_sigma_rad,
        )

    def origin_for(self, pose: tuple[float, float, float]) -> tuple[float, float]:
        """The grid origin: the configured one, or the first pose centred (snapped to whole cells)."""
        if self.origin_m is not None:
            return (float(self.origin_m[0]), float(self.origin_m[1]))
        res = self.resolution_m
        ox = math.floor((pose[0] - self.width_m / 2) / res) * res
        oy = math.floor((pose[1] - self.height_m / 2) / res) * res
        return (ox, oy)


@dataclass(frozen=True, slots=True)
class Scan:
    """One integration decided by :class:`ScanSelector`: 16 ring-ordered ranges, which are fresh, the pose."""

    index: int
    stamp_s: float
    pose: tuple[float, float, float]
    ranges_m: npt.NDArray[np.float64]
    fresh: npt.NDArray[np.bool_]


class ScanSelector:
    """The integration rule (module docstring), fed odometry and sonar in arrival order. Deterministic."""

    def __init__(self, params: MapperParams) -> None:
        self.params = params
        self._drift = DriftCorrector(params.drift_radpm) if params.drift_radpm != 0.0 else None
        self._pose: tuple[float, float, float] | None = None
        self._last_pose: tuple[float, float, float] | None = None
        self._last_stamp_s = -math.inf
        self.count = 0

    @property
    def pose(self) -> tuple[float, float, float] | None:
        """The latest (corrected) odometry pose, ``None`` before the first."""
        return self._pose

    def odom(self, x_m: float, y_m: float, theta_rad: float) -> None:
        pose = (float(x_m), float(y_m), float(theta_rad))
        if not all(math.isfinite(v) for v in pose):
            return
        self._pose = self._drift.correct(pose) if self._drift is not None else pose

    def sonar(self, stamp_s: float, ranges_m: npt.ArrayLike,
              stamps_s: npt.ArrayLike | None = None) -> Scan | None:
        """The scan to integrate now, or ``None``. ``stamps_s`` None: every reading is fresh (a dataset row)."""
        pose = self._pose
        if pose is None or not math.isfinite(stamp_s):
            return None
        ranges = np.asarray(ranges_m, dtype=np.float64).reshape(-1)
        if ranges.shape != (N_SONARS,):
            raise ValueError(f"expected {N_SONARS} ring-ordered sonar ranges, got {ranges.shape}")
        if stamps_s is None:
            fresh = np.ones(N_SONARS, dtype=np.bool_)
        else:
            st = np.asarray(stamps_s, dtype=np.float64).reshape(-1)
            fresh = np.isfinite(st) & (st > self._last_stamp_s)
        fresh &= np.isfinite(ranges) & (ranges > 0)
        if not fresh.any():
            return None
        last = self._last_pose
        if last is not None:
            p = self.params
            moved = math.hypot(pose[0] - last[0], pose[1] - last[1]) >= p.min_travel_m
            turned = abs(wrap_angle_rad(pose[2] - last[2])) >= p.min_turn_rad
            waited = stamp_s - self._last_stamp_s >= p.period_s
            if not (moved or turned or waited):
                return None
        self._last_pose = pose
        self._last_stamp_s = float(stamp_s)
        scan = Scan(self.count, float(stamp_s), pose, ranges.copy(), fresh)
        self.count += 1
        return scan


class MapPainter:
    """The raw-sonar and virtual-sensor grids, painted from the same :class:`Scan` s (not thread-safe)."""

    def __init__(self, params: MapperParams, origin_m: tuple[float, float]) -> None:
        self.params = params
        self.origin_m = origin_m
        self.raw = self._new_grid(params.max_range_m)
        self.fused: OccupancyGrid | None = None
        self.integrations = 0
        self.fused_integrations = 0

    def _new_grid(self, max_range_m: float, model: GaussianSensorModel | None = None) -> OccupancyGrid:
        p = self.params
        return OccupancyGrid(p.width_m, p.height_m, p.resolution_m, self.origin_m, max_range_m=max_range_m,
                             model=model)

    def paint_raw(self, scan: Scan) -> None:
        f = scan.fresh
        self.raw.integrate(scan.pose, scan.ranges_m[f], RING_BEARINGS_RAD[f], self.params.ring_radius_m)
        self.integrations += 1

    def virtual_max_range_m(self, sensors: VirtualSensors) -> float:
        if self.params.virtual_max_range_m is not None:
            return self.params.virtual_max_range_m
        return float(sensors.bins.edges_m[-2])

    def paint_fused(self, scan: Scan, sensors: VirtualSensors) -> npt.NDArray[np.float64]:
        """Paint the virtual sensors of ``scan`` into :attr:`fused` (created on first use); their 16 ranges."""
        if self.fused is None:
            self.fused = self._new_grid(self.virtual_max_range_m(sensors), self.params.virtual_sensor_model())
        ranges, sigma = sensors.predict_with_sigma(scan.ranges_m)
        if self.params.virtual_sonar_gate > 0:
            ranges, sigma, _ = refine_with_sonar(scan.ranges_m, ranges, sigma, self.params.virtual_sonar_gate)
        paint = scan.fresh[CENTRE_SONARS].any(axis=1)
        if self.params.virtual_max_sigma_m is not None:
            paint &= sigma <= self.params.virtual_max_sigma_m
        self.fused.integrate(scan.pose, ranges[paint], sensors.bearings_rad[paint], self.params.ring_radius_m)
        self.fused_integrations += 1
        return ranges
