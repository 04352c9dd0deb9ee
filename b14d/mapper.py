"""Live occupancy mapping in the daemon (paper 000 sections 4–5): raw sonar or ARTMAP virtual sensors.

Three layers, so that the live daemon and the offline replay (``b14d map``, :mod:`b14d.replay`) run *the
same* code:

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
* :class:`Mapper` — the daemon component (observer + event sink + tasks + RPC commands): decisions in the loop
  thread, painting, learning and file writing in ONE worker thread (a single-thread executor keeps them in
  order and off the event loop), publication in the loop thread.

Topics: ``grid`` (:func:`grid_payload`: ``resolution_m, origin_m [x, y, theta], width, height, encoding "int8",
data`` = ``round(100 · value)`` row-major bytes, plus ``source`` and ``integrations``) at ``grid_hz``
(latest wins; the first snapshot after a quiet spell goes out at once); ``range`` (``ranges_m`` 16 floats,
``bearings_rad``, ``source`` "artmap", ``ring_radius_m``, ``pose``) for each virtual-sensor integration (the
ranges the fused grid was painted from: sonar-validated with ``virtual_sonar_gate``).
Commands: ``grid`` (the same map fields, for late joiners), ``save_map`` (``path``: PGM + YAML + PNG).

Online learning: labelled runs (``RunCompleted`` events of ``behaviors.wander_collect``) are learnt by
:class:`b14d.fusion.OnlineFusion`; once it is ``ready`` (``min_samples``) mapping switches to the virtual
sensors and the fused grid is back-filled from the history of integrated scans, so it covers the whole run.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import dataclasses
import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from b14d.fusion import VIRTUAL_BEARINGS_RAD, WINDOWS, OnlineFusion, VirtualSensors, refine_with_sonar
from drivers.clock import Clock
from drivers.geometry import B14_RING_RADIUS_M, N_SONARS, ring_bearings_rad, ring_to_dataset_order, wrap_angle_rad
from drivers.types import Odometry, SonarScan
from mapping import DriftCorrector, GaussianSensorModel, OccupancyGrid, save_map, write_png

if TYPE_CHECKING:
    from b14d.rpc import Request

__all__ = [
    "VIRTUAL_MAX_SIGMA_M",
    "VIRTUAL_SONAR_GATE",
    "MapPainter",
    "Mapper",
    "MapperParams",
    "Scan",
    "ScanSelector",
    "grid_payload",
    "params_to_record",
    "sonar_record_payload",
    "stamps_from_record",
]

log = logging.getLogger(__name__)

RING_BEARINGS_RAD = ring_bearings_rad()
# The two sonars at the centre of virtual sensor m's window (S4, S5 of the rotated S1..S8).
_CENTRE_SONARS = WINDOWS[:, 3:5]

VIRTUAL_MAX_SIGMA_M = 0.2  # the confidence gate of the demo and the benchmark (module docstring)
VIRTUAL_SONAR_GATE = 1.0  # the demo's and the benchmark's sonar validation gate, in sigmas (b14d.fusion)

PNG_PATH_SCANS = 300  # the path drawn in save_map's PNG: the most recent integrations only

Publish = Callable[[str, Mapping[str, Any], float | None], None]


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
        paint = scan.fresh[_CENTRE_SONARS].any(axis=1)
        if self.params.virtual_max_sigma_m is not None:
            paint &= sigma <= self.params.virtual_max_sigma_m
        self.fused.integrate(scan.pose, ranges[paint], sensors.bearings_rad[paint], self.params.ring_radius_m)
        self.fused_integrations += 1
        return ranges


def _warm_up(params: MapperParams) -> None:
    grid = OccupancyGrid(1.0, 1.0, params.resolution_m, (-0.5, -0.5), max_range_m=params.max_range_m)
    grid.integrate((0.0, 0.0, 0.0), [0.3], [0.0], params.ring_radius_m)
    grid.to_int8()
    from b14d.artmap import VotingARTMAP

    model = VotingARTMAP(n_voters=1)
    model.partial_fit(np.array([[0.1] * 8, [0.9] * 8]), np.array([0, 1]))
    model.predict_range(np.array([[0.5] * 8]), np.array([0.5, 1.5]))


def grid_payload(grid: OccupancyGrid, *, source: str, integrations: int) -> dict[str, Any]:
    """The ``grid`` topic / command map (public contract, module docstring)."""
    ox, oy = grid.origin_m
    return {
        "resolution_m": float(grid.resolution_m),
        "origin_m": [float(ox), float(oy), 0.0],
        "width": int(grid.width),
        "height": int(grid.height),
        "encoding": "int8",
        "data": grid.to_int8().tobytes(),
        "source": source,
        "integrations": int(integrations),
    }


def sonar_record_payload(scan: SonarScan) -> dict[str, Any]:
    """The recorded ``sonar`` map: the wire payload plus ``stamps_s`` (nil = never read), for exact replay."""
    ranges = np.asarray(scan.ranges_m, dtype=np.float64)
    ranges = np.where(np.isfinite(ranges), ranges, scan.max_range_m)
    stamps = [float(s) if math.isfinite(s) else None for s in np.asarray(scan.stamps_s, dtype=np.float64)]
    return {"ranges_m": [float(r) for r in ranges], "max_range_m": float(scan.max_range_m), "stamps_s": stamps}


def stamps_from_record(msg: Mapping[str, Any]) -> npt.NDArray[np.float64] | None:
    """``stamps_s`` of a recorded sonar map as an array (nil -> -inf), ``None`` when the map has none."""
    stamps = msg.get("stamps_s")
    if stamps is None:
        return None
    return np.array([-math.inf if s is None else float(s) for s in stamps], dtype=np.float64)


@dataclass
class _Learn:
    frontal_m: list[list[float]]
    d_m: list[float]


@dataclass
class _Save:
    path: Path
    future: asyncio.Future[dict[str, Any]]


@dataclass
class _State:
    """What the loop thread publishes; replaced (never mutated) by the worker."""

    payload: dict[str, Any] | None = None
    params: dict[str, Any] | None = None  # recorded once, when the grid is created
    ranges: list[tuple[Scan, npt.NDArray[np.float64]]] = field(default_factory=list)


class Mapper:
    """The daemon's mapping component (module docstring).

    Build, :meth:`attach` to a ``b14d.runtime.Daemon`` before its ``run()``; or drive it by hand with
    :meth:`observe`, :meth:`on_event` and :meth:`run` (tests). ``sensors``: a trained model's virtual sensors
    (used from the start); ``fusion``: online learning (used once ``ready``). ``record``: called with
    ``(topic, payload, stamp_s)`` for what is recorded but not published: ``map_params`` (the grid geometry and
    integration rule, once, so a replay rebuilds exactly; the session recorder).
    """

    def __init__(
        self,
        clock: Clock,
        publish: Publish,
        params: MapperParams | None = None,
        *,
        sensors: VirtualSensors | None = None,
        fusion: OnlineFusion | None = None,
        record: Publish | None = None,
    ) -> None:
        self.clock = clock
        self.params = params or MapperParams()
        self._publish = publish
        self._record = record
        self.selector = ScanSelector(self.params)
        self.painter: MapPainter | None = None
        self.sensors = sensors
        self.fusion = fusion
        self.history: list[Scan] = []
        self._queue: asyncio.Queue[Scan | _Learn | _Save] = asyncio.Queue()
        self._snapshot = asyncio.Event()
        self._latest: dict[str, Any] | None = None
        self.samples_seen = 0
        self.switched_at: int | None = 0 if sensors is not None else None

    # ------------------------------------------------------------------ wiring

    def attach(self, daemon: Any) -> None:
        """Plug into a Daemon: observer, event sink, the ``mapper`` task, the ``grid``/``save_map`` commands."""
        daemon.add_observer(self.observe)
        daemon.add_event_sink(self.on_event)
        daemon.add_task("mapper", self.run)
        daemon.registry.register("grid", self._cmd_grid, help="the current occupancy grid (as on the grid topic)")
        daemon.registry.register("save_map", self._cmd_save_map, args=("path",),
                                 help="write the current grid to PATH.pgm + PATH.yaml (map_server) + PATH.png")

    @property
    def source(self) -> str:
        """``"artmap"`` once the virtual sensors drive the map, else ``"sonar"``."""
        return "artmap" if self._use_virtual() else "sonar"

    def _use_virtual(self) -> bool:
        return self.sensors is not None or (self.fusion is not None and self.switched_at is not None)

    def _virtual(self) -> VirtualSensors | None:
        if self.sensors is not None:
            return self.sensors
        if self.fusion is not None and self.switched_at is not None:
            return self.fusion.sensors
        return None

    @property
    def active_grid(self) -> OccupancyGrid | None:
        """The grid being streamed: the fused one once virtual sensors are in use, else the raw one."""
        if self.painter is None:
            return None
        if self._use_virtual() and self.painter.fused is not None:
            return self.painter.fused
        return self.painter.raw

    def latest_payload(self) -> dict[str, Any] | None:
        """The last grid snapshot (a ``grid`` map), ``None`` before the first integration."""
        return self._latest

    # ------------------------------------------------------------------ inputs (loop thread)

    def observe(self, value: object) -> None:
        """Daemon observer: odometry updates the pose, sonar scans may become integrations (queued)."""
        if isinstance(value, Odometry):
            self.selector.odom(value.x_m, value.y_m, value.theta_rad)
        elif isinstance(value, SonarScan):
            scan = self.selector.sonar(value.stamp_s, value.ranges_m, value.stamps_s)
            if scan is not None:
                self._queue.put_nowait(scan)

    def on_event(self, event: object) -> None:
        """Event sink: labelled runs are learnt (when online fusion is on)."""
        samples = getattr(event, "samples", None)
        if self.fusion is None or not samples:
            return
        rows: list[list[float]] = []
        d: list[float] = []
        for s in samples:
            ring = getattr(s, "sonar_ring_m", None)
            d_m = getattr(s, "d_m", None)
            if ring is None or d_m is None or len(ring) != N_SONARS:
                continue
            rows.append([float(v) for v in ring_to_dataset_order(np.asarray(ring, dtype=np.float64))[:8]])
            d.append(float(d_m))
        if rows:
            self.samples_seen += len(rows)
            self._queue.put_nowait(_Learn(rows, d))

    # ------------------------------------------------------------------ the work (worker thread)

    def _process(self, item: Scan | _Learn | _Save) -> _State:
        """One queued item, in order; returns what the loop thread must publish."""
        state = _State()
        if isinstance(item, _Learn):
            assert self.fusion is not None
            self.fusion.learn(item.frontal_m, item.d_m)
            if self.switched_at is None and self.fusion.ready and self.painter is not None:
                self.switched_at = len(self.history)
                log.info("online fusion ready after %d samples: mapping from the virtual sensors "
                         "(back-filling %d scans)", self.fusion.samples_learnt, len(self.history))
                for n, scan in enumerate(self.history):
                    self.painter.paint_fused(scan, self.fusion.sensors)
                    if n % 16 == 15:
                        time.sleep(0)  # numba holds the GIL per call: let the event loop in between

                state.payload = self._payload()
            elif self.switched_at is None and self.fusion.ready:
                self.switched_at = 0
            return state
        if isinstance(item, _Save):
            return state  # handled by _save
        if self.painter is None:
            self.painter = MapPainter(self.params, self.params.origin_for(item.pose))
            state.params = params_to_record(self.params, self.painter.origin_m)
        painter = self.painter
        painter.paint_raw(item)
        if len(self.history) < self.params.history_limit:
            self.history.append(item)
        sensors = self._virtual()
        if sensors is not None:
            ranges = painter.paint_fused(item, sensors)
            state.ranges.append((item, ranges))
        state.payload = self._payload()
        return state

    def _payload(self) -> dict[str, Any] | None:
        grid = self.active_grid
        if grid is None or self.painter is None:
            return None
        n = self.painter.fused_integrations if grid is self.painter.fused else self.painter.integrations
        return grid_payload(grid, source=self.source, integrations=n)

    def _save(self, path: Path) -> dict[str, Any]:
        grid = self.active_grid
        if grid is None:
            raise RuntimeError("no grid yet: nothing has been integrated")
        path = path.expanduser()
        snapshot = grid.copy()
        xy = [s.pose[:2] for s in self.history[-PNG_PATH_SCANS:]]
        last = self.history[-1].pose if self.history else None
        yaml_path, pgm_path = save_map(snapshot, path)
        png_path = write_png(yaml_path.with_suffix(".png"), snapshot, path_xy=np.asarray(xy).reshape(-1, 2),
                             robot_pose=last, scale=4)
        return {"yaml": str(yaml_path), "pgm": str(pgm_path), "png": str(png_path), "source": self.source}

    def drain(self) -> None:
        """Process whatever is still queued, synchronously (at shutdown, and for tests driving it by hand)."""
        while not self._queue.empty():
            item = self._queue.get_nowait()
            if isinstance(item, _Save):
                if not item.future.done():
                    item.future.cancel()
                continue
            self._deliver(self._process(item))

    # ------------------------------------------------------------------ tasks (loop thread)

    async def run(self) -> None:
        """The ``mapper`` task: queued work in one worker thread, publication here. Runs until cancelled."""
        loop = asyncio.get_running_loop()
        executor = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="b14d-mapper")
        grid_task = asyncio.create_task(self._grid_loop(), name="mapper.grid")
        try:
            # Load/compile the numba kernels now, before the robot moves, not in the middle of the first scan.
            await loop.run_in_executor(executor, _warm_up, self.params)
            while True:
                item = await self._queue.get()
                if isinstance(item, _Save):
                    try:
                        result = await loop.run_in_executor(executor, self._save, item.path)
                    except (OSError, RuntimeError, ValueError) as exc:
                        if not item.future.done():
                            item.future.set_exception(exc)
                    else:
                        if not item.future.done():
                            item.future.set_result(result)
                    continue
                state = await loop.run_in_executor(executor, self._process, item)
                self._deliver(state)
        finally:
            grid_task.cancel()
            # A job already handed to the worker finishes there; then the rest of the queue is painted here, so
            # the final grid holds every integration decided (what a replay of the recording rebuilds).
            executor.shutdown(wait=True, cancel_futures=False)
            self.drain()
            await asyncio.gather(grid_task, return_exceptions=True)

    def _deliver(self, state: _State) -> None:
        if state.params is not None and self._record is not None:
            self._record("map_params", state.params, self.clock.now_s())
        for scan, ranges in state.ranges:
            payload = {
                "ranges_m": [float(r) for r in ranges],
                "bearings_rad": [float(b) for b in VIRTUAL_BEARINGS_RAD],
                "source": "artmap",
                "ring_radius_m": float(self.params.ring_radius_m),
                "pose": [float(v) for v in scan.pose],
            }
            self._emit("range", payload, scan.stamp_s)
        if state.payload is not None:
            self._latest = state.payload
            self._snapshot.set()

    def _emit(self, topic: str, payload: Mapping[str, Any], stamp_s: float | None) -> None:
        self._publish(topic, payload, stamp_s)

    async def _grid_loop(self) -> None:
        """Publish the newest snapshot at most ``grid_hz`` times per clock second (latest wins)."""
        period_s = 1.0 / self.params.grid_hz if self.params.grid_hz > 0 else 0.0
        last_s = -math.inf
        while True:
            await self._snapshot.wait()
            if period_s > 0:
                await self.clock.sleep_until(last_s + period_s)
            self._snapshot.clear()
            payload = self._latest
            if payload is None:
                continue
            last_s = self.clock.now_s()
            self._emit("grid", payload, last_s)

    # ------------------------------------------------------------------ commands

    def _cmd_grid(self, req: Request) -> dict[str, Any]:
        from b14d.rpc import CommandError

        payload = self._latest
        if payload is None:
            raise CommandError("grid: no grid yet (no sonar scan has been integrated; is the base running?)")
        return dict(payload)

    async def _cmd_save_map(self, req: Request) -> dict[str, Any]:
        from b14d.rpc import CommandError

        text = req.string("path")
        if not text.strip():
            raise CommandError("save_map: 'path' must not be empty")
        path = Path(text)
        future: asyncio.Future[dict[str, Any]] = asyncio.get_running_loop().create_future()
        self._queue.put_nowait(_Save(path, future))
        try:
            return await future
        except OSError as exc:
            raise CommandError(f"save_map: cannot write {str(path)!r}: {exc.strerror or exc}") from exc
        except RuntimeError as exc:
            raise CommandError(f"save_map: {exc}") from exc


def params_to_record(params: MapperParams, origin_m: tuple[float, float]) -> dict[str, Any]:
    """The ``map_params`` map recorded once per session, so a replay rebuilds with the live geometry and rule."""
    out: dict[str, Any] = {k: v for k, v in dataclasses.asdict(params).items() if v is not None}
    out["origin_m"] = [float(origin_m[0]), float(origin_m[1])]
    return out


# ---------------------------------------------------------------------------------------------- daemon wiring


def params_from_config(cfg: Any) -> MapperParams:
    """:class:`MapperParams` from a ``b14d.config.Config`` (``[mapping]``, the sonar maximum from ``[base]``)."""
    m = cfg.mapping
    return MapperParams(
        width_m=m.width_m, height_m=m.height_m, resolution_m=m.resolution_m,
        origin_m=None if m.centred else (float(m.origin_m[0]), float(m.origin_m[1])),
        max_range_m=cfg.base.sonar_max_range_m, min_travel_m=m.min_travel_m, min_turn_rad=m.min_turn_rad,
        period_s=m.period_s, grid_hz=m.grid_hz, drift_radpm=m.drift_radpm,
        virtual_max_sigma_m=m.virtual_max_sigma_m if m.virtual_max_sigma_m > 0 else None,
        virtual_sonar_gate=m.virtual_sonar_gate,
    )


def install_mapper(daemon: Any, cfg: Any, *, record: Publish | None = None) -> Mapper | None:
    """Build the mapper the configuration asks for and attach it to ``daemon`` (``None``: mapping is off).

    Mapping runs when ``[mapping] enabled``, a ``[fusion] model`` is given or ``[fusion] online`` is set.
    Raises ``b14d.config.ConfigError`` naming ``fusion.model`` for a model file that cannot be loaded and
    ``mapping`` for inconsistent geometry.
    """
    from b14d.artmap.errors import ArtmapError
    from b14d.config import ConfigError
    from b14d.fusion import FusionParams

    f = cfg.fusion
    if not (cfg.mapping.enabled or f.model or f.online):
        return None
    try:
        params = params_from_config(cfg)
    except ValueError as exc:
        raise ConfigError([("mapping", str(exc))]) from exc
    sensors = None
    fusion = None
    if f.model:
        try:
            sensors = VirtualSensors.from_file(f.model, combine=f.combine, prune_min_count=f.prune_min_count)
        except (ArtmapError, OSError) as exc:
            raise ConfigError([("fusion.model", str(exc))]) from exc
    elif f.online:
        fusion = OnlineFusion(FusionParams(min_samples=f.min_samples, combine=f.combine,
                                           prune_min_count=f.prune_min_count))
    mapper = Mapper(daemon.clock, daemon.publish, params, sensors=sensors, fusion=fusion, record=record)
    mapper.attach(daemon)
    return mapper
