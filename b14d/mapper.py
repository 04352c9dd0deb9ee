"""Live occupancy mapping in the daemon (paper 000 sections 4–5): raw sonar or ARTMAP virtual sensors.

Two layers, so that the live daemon and the offline replay (``b14d map``, :mod:`b14d.replay`) run *the
same* code:

* :mod:`b14d.painting` — :class:`MapperParams`, the integration rule (:class:`ScanSelector`) and the two grids
  painted from each :class:`Scan` (:class:`MapPainter`), sans-IO;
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

from b14d.fusion import VIRTUAL_BEARINGS_RAD, OnlineFusion, VirtualSensors
from b14d.painting import VIRTUAL_MAX_SIGMA_M, VIRTUAL_SONAR_GATE, MapPainter, MapperParams, Scan, ScanSelector
from drivers.clock import Clock
from drivers.geometry import N_SONARS, ring_to_dataset_order
from drivers.types import Odometry, SonarScan
from mapping import OccupancyGrid, save_map, write_png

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

PNG_PATH_SCANS = 300  # the path drawn in save_map's PNG: the most recent integrations only

Publish = Callable[[str, Mapping[str, Any], float | None], None]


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
