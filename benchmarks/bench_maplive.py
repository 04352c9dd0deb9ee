"""Live mapping benchmarks: sonar-frame-to-grid latency, and raw-vs-fused map quality on the simulator.

Run: ``.venv/bin/python -m benchmarks maplive`` (about 10 minutes on two cores, 5 of them the warm-up dataset).

* **latency** (target p99 <= 20 ms at speed 1): the daemon on ``sim://bu-lab?speed=1`` with the live
  :class:`b14d.mapper.Mapper`, the robot turning on the spot. t0 = when the transport's ``read()`` returned the
  bytes holding a sonar frame (the last read before the driver stamped the scan), t1 = when the ``grid``
  message built from that scan was handed to the PUB socket. Measured with the grid published after every
  integration (``grid_hz`` 0), from raw sonar and through a trained model's virtual sensors; and the same
  with the default 2 Hz rate limit (there the wait for the rate's next slot dominates, by design).
* **quality over the paper's run** (the table that decides "fused better on both"): 20 lock-step recordings of
  the demo's 2.25 m straight run (one per simulator seed), each painted raw and fused with the demo's grid,
  confidence gate and sonar validation gate (and without the sonar gate, the paper's virtual sensors), scored
  with :func:`mapping.map_quality` against the world's walls, free cells right only inside the room; printed as
  means and as the number of runs where the fused map is better on both cell accuracy and wall coverage. The
  models: the one learnt online during the collection run (~1,000 samples), and five voters trained on a
  collected dataset — by default 10,000 samples collected lock-step first (as ``b14d demo`` does), or
  ``B14D_MAPLIVE_DATASET=FILE.csv`` (e.g. from ``b14d collect --samples 10000``) — as the paper's maps were
  (figures 10-11: the network trained on its whole 10,167-sample data set).
* **quality over the wander**: a collection run at 20x in ``bu-lab`` (random wander, online learning of the
  five voters), then raw and fused grids painted from the *same* scans, scored once with the drift-corrected
  odometry the daemon had and once with the simulator's true poses (which isolates the sensors from odometry
  error), plus the paper's run recorded at its end. Also each sensor's range error against the true distance
  along its axis, overall and by true-range band. The fused grid is painted with the virtual-sensor model and
  gates of :mod:`b14d.painting` (``virtual``) and, for comparison, with the raw sonar's Gaussian model and every
  reading (``paper``).
"""

from __future__ import annotations

import asyncio
import bisect
import dataclasses
import math
import os
import statistics
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from b14d.artmap import VotingARTMAP
from b14d.fusion import VIRTUAL_BEARINGS_RAD, FusionParams, OnlineFusion, VirtualSensors
from b14d.mapper import Mapper
from b14d.painting import VIRTUAL_MAX_SIGMA_M, VIRTUAL_SONAR_GATE, MapPainter, MapperParams, Scan
from b14d.replay import paint_scans
from drivers.geometry import B14_RING_RADIUS_M, ring_bearings_rad
from drivers.types import Odometry, SonarScan
from mapping import map_quality

QUALITY_SIM_S = 1800.0
QUALITY_SPEED = 20.0
LATENCY_WALL_S = 25.0


# ----------------------------------------------------------------------------------------------- helpers


def _daemon(tmp: Path, url: str, initial: str = "idle", **kwargs: Any) -> Any:
    from b14d.config import parse_config
    from b14d.runtime import Daemon

    cfg = parse_config({"base": {"url": url}, "zmq": {"pub": f"ipc://{tmp}/pub", "rpc": f"ipc://{tmp}/rpc"},
                        "behavior": {"initial": initial}})
    return Daemon(cfg, **kwargs)


class _TimedTransport:
    """The simulator's transport, noting the wall time each ``read()`` returns (everything else delegated)."""

    def __init__(self, inner: Any) -> None:
        self._inner = inner
        self.reads: list[float] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    async def read(self) -> bytes:
        data: bytes = await self._inner.read()
        self.reads.append(time.monotonic())
        return data


def _pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, round(q / 100 * (len(s) - 1)))]


def cast_ranges(segs: npt.NDArray[np.float64], pose: tuple[float, float, float], bearings: npt.ArrayLike,
                ring_m: float = B14_RING_RADIUS_M, max_m: float = 6.0) -> npt.NDArray[np.float64]:
    """True range along each bearing from the ring to the nearest wall (``max_m`` if none)."""
    x, y, th = pose
    out = []
    ax, ay = segs[:, 0], segs[:, 1]
    ex, ey = segs[:, 2] - ax, segs[:, 3] - ay
    for b in np.asarray(bearings, dtype=np.float64):
        a = th + b
        dx, dy = math.cos(a), math.sin(a)
        ox, oy = x + ring_m * dx, y + ring_m * dy
        den = dx * ey - dy * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((ax - ox) * ey - (ay - oy) * ex) / den
            u = ((ax - ox) * dy - (ay - oy) * dx) / den
        ok = (np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
        out.append(min(max_m, float(t[ok].min())) if ok.any() else max_m)
    return np.array(out)


# ----------------------------------------------------------------------------------------------- latency


async def _latency_run(tmp: Path, sensors: VirtualSensors | None, grid_hz: float) -> list[float]:
    from drivers.transport import clock_for_url, open_transport

    url = "sim://bu-lab?speed=1&seed=4"
    clock = clock_for_url(url)
    transport = _TimedTransport(open_transport(url, clock=clock))
    reads = transport.reads  # wall time of every read() return
    daemon = _daemon(tmp, url, clock=clock, transport=transport)
    scan_t0: dict[float, float] = {}

    def observe(value: object) -> None:
        if isinstance(value, SonarScan):
            # The driver stamped the scan with the clock when it decoded the frame: the read before that.
            wall = time.monotonic() - (clock.now_s() - value.stamp_s) / clock.speed
            i = bisect.bisect_right(reads, wall + 1e-4) - 1
            scan_t0[value.stamp_s] = reads[i] if i >= 0 else wall

    daemon.add_observer(observe)
    latencies: list[float] = []
    mapper_box: list[Mapper] = []

    def publish(topic: str, payload: Any, stamp_s: float | None = None) -> None:
        daemon.publish(topic, payload, stamp_s)
        if topic == "grid" and mapper_box and mapper_box[0].history:
            n = int(payload["integrations"])
            scan = mapper_box[0].history[n - 1] if n - 1 < len(mapper_box[0].history) else None
            if scan is not None and scan.stamp_s in scan_t0:
                latencies.append(time.monotonic() - scan_t0[scan.stamp_s])

    mapper = Mapper(clock, publish, MapperParams(grid_hz=grid_hz, min_travel_m=0.02, min_turn_rad=0.05),
                    sensors=sensors)
    mapper_box.append(mapper)
    mapper.attach(daemon)

    async def drive() -> None:
        await daemon.ready.wait()
        daemon.switch_behavior("teleop")
        t_end = time.monotonic() + LATENCY_WALL_S
        while time.monotonic() < t_end:
            daemon.teleop.command(_cmd(0.0, 0.6), 1.0)
            await asyncio.sleep(0.2)
        daemon.request_stop()

    daemon.add_task("drive", drive)
    await daemon.run()
    return latencies[3:]  # the first ones include numba start-up


def _cmd(v: float, w: float) -> Any:
    from drivers.types import VelocityCommand

    return VelocityCommand(v, w)


def bench_latency(model: VotingARTMAP | None) -> None:
    print("latency: sonar frame read from the link -> updated grid published (sim://bu-lab?speed=1)")
    with tempfile.TemporaryDirectory() as tmp:
        cases: list[tuple[str, VirtualSensors | None, float]] = [("raw sonar, every integration", None, 0.0)]
        if model is not None:
            cases.append(("virtual sensors, every integration", VirtualSensors(model, OnlineFusion().bins), 0.0))
        cases.append(("raw sonar, grid at the default 2 Hz", None, 2.0))
        for name, sensors, hz in cases:
            lat = asyncio.run(_latency_run(Path(tmp), sensors, hz))
            if not lat:
                print(f"  {name:<40} no samples")
                continue
            ms = [v * 1e3 for v in lat]
            print(f"  {name:<40} n {len(ms):4d}  p50 {statistics.median(ms):6.2f} ms  p99 {_pct(ms, 99):6.2f} ms"
                  f"  max {max(ms):6.2f} ms")


# ----------------------------------------------------------------------------------------------- quality


@dataclass
class Collected:
    scans: list[Scan]
    true_poses: list[tuple[float, float, float]]
    params: MapperParams
    model: VotingARTMAP
    samples: int
    world_segments: npt.NDArray[np.float64]
    start: tuple[float, float, float]
    notes: list[str] = field(default_factory=list)
    vis_scans: list[Scan] = field(default_factory=list)  # the paper's recording, in the world frame


async def _collect(tmp: Path, sim_s: float) -> Collected:
    from b14d.collection import install
    from b14d.commands.demo import DEFAULT_DRIFT_RADPM, grid_geometry, truth_in_odom_frame
    from behaviors.wander_collect import WanderCollectParams
    from drivers.sim.world import load_world

    daemon = _daemon(tmp, f"sim://bu-lab?speed={QUALITY_SPEED:g}&seed=7", initial="wander_collect")
    sink, wander = install(daemon, None, WanderCollectParams(seed=7))
    segs_odom, _ = truth_in_odom_frame("bu-lab")
    params = MapperParams(drift_radpm=DEFAULT_DRIFT_RADPM, virtual_max_sigma_m=VIRTUAL_MAX_SIGMA_M,
                          virtual_sonar_gate=VIRTUAL_SONAR_GATE, **grid_geometry(segs_odom, 0.05))
    fusion = OnlineFusion(FusionParams(min_samples=10**9))  # learn, but keep the live map on raw sonar
    mapper = Mapper(daemon.clock, daemon.publish, params, fusion=fusion)
    truth_t: list[float] = []
    truth_p: list[tuple[float, float, float]] = []

    def observe(value: object) -> None:
        if isinstance(value, Odometry) and daemon.transport is not None:
            truth_t.append(value.stamp_s)
            truth_p.append(daemon.transport.robot.true_pose())

    daemon.add_observer(observe)  # before the mapper: the truth of a scan's pose is known when it is decided
    mapper.attach(daemon)

    vis_box: list[Any] = []

    async def stop_later() -> None:
        from b14d.commands.demo import _visualization_run

        await daemon.ready.wait()
        await daemon.clock.sleep(sim_s)
        vis_box.append(await _visualization_run(daemon, mapper))  # the paper's 2.25 m recording
        daemon.request_stop()

    daemon.add_task("stop", stop_later)
    await daemon.run()
    world = load_world("bu-lab")
    poses = []
    for s in mapper.history:
        i = max(0, bisect.bisect_right(truth_t, s.stamp_s) - 1)
        poses.append(truth_p[i])
    segs, _ = world.segment_array()
    start = (world.start[0], world.start[1], math.radians(world.start[2]))
    notes = [f"collector: {sink.samples} samples in {sink.runs} runs, discards {dict(wander.discards)}"]
    vis = vis_box[0] if vis_box else None
    history = [sc for sc in mapper.history if vis is None or sc.index < vis.first_index]  # the wander only
    vis_scans = [] if vis is None else vis.anchored(
        [sc for sc in mapper.history if vis.first_index <= sc.index <= vis.last_index])
    return Collected(history, poses[:len(history)], params, fusion.model, fusion.samples_learnt, segs, start, notes,
                     vis_scans)


def _grid_params_world(c: Collected) -> MapperParams:
    from b14d.commands.demo import grid_geometry

    return dataclasses.replace(c.params, drift_radpm=0.0, **grid_geometry(c.world_segments, c.params.resolution_m))


def _with_poses(scans: list[Scan], poses: list[tuple[float, float, float]]) -> list[Scan]:
    return [dataclasses.replace(s, pose=p) for s, p in zip(scans, poses, strict=True)]


def _quality_rows(painter: MapPainter, segs: npt.NDArray[np.float64], tol: int,
                  seed: tuple[float, float]) -> list[tuple[str, Any]]:
    rows = [("raw", map_quality(painter.raw, segs, tolerance_cells=tol, free_space_seed_m=seed))]
    if painter.fused is not None:
        rows.append(("fused", map_quality(painter.fused, segs, tolerance_cells=tol, free_space_seed_m=seed)))
    return rows


def bench_quality(c: Collected, dataset: str | None = None) -> None:
    from b14d.commands.demo import truth_in_odom_frame

    segs_odom, _ = truth_in_odom_frame("bu-lab")
    print(f"quality: {len(c.scans)} scans, model learnt from {c.samples} samples "
          f"({c.model.n_categories_} categories over 5 voters); {'; '.join(c.notes)}")
    # Per-sensor range errors against the truth along each axis (true poses), where the truth is within 3 m.
    sub = list(range(0, len(c.scans), max(1, len(c.scans) // 600)))
    truth_raw = np.array([cast_ranges(c.world_segments, c.true_poses[i], ring_bearings_rad()) for i in sub])
    truth_virt = np.array([cast_ranges(c.world_segments, c.true_poses[i], VIRTUAL_BEARINGS_RAD) for i in sub])
    raw = np.array([c.scans[i].ranges_m for i in sub])
    print("  range error vs truth (truth < 3 m):      mean |e|  median |e|  share > 0.3 m  median signed")
    for label, pred, truth in [("raw sonar", raw, truth_raw)] + [
        (f"virtual ({comb})", np.array([VirtualSensors(_combined(c.model, comb), OnlineFusion().bins)
                                        .predict(c.scans[i].ranges_m) for i in sub]), truth_virt)
        for comb in ("median", "mean")
    ]:
        m = truth < 3.0
        e = (pred - truth)[m]
        print(f"    {label:<34} {np.mean(np.abs(e)):8.3f}  {np.median(np.abs(e)):10.3f}  "
              f"{np.mean(np.abs(e) > 0.3):13.3f}  {np.median(e):+13.3f}")
        bands = []
        for lo, hi in ((0.0, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 3.0)):
            mb = (truth >= lo) & (truth < hi)
            if mb.any():
                eb = (pred - truth)[mb]
                bands.append(f"{lo:.1f}-{hi:.1f} m: {np.median(np.abs(eb)):.3f} ({np.median(eb):+.3f})")
        print(f"      by true range, median |e| (signed): {'; '.join(bands)}")
    world_params = _grid_params_world(c)
    true_scans = _with_poses(c.scans, c.true_poses)
    print("  map quality (cell accuracy over classified cells / wall coverage; tolerance in cells of 5 cm):")
    print("    scans: 'wander' = the whole collection run (odometry poses / the simulator's true poses); '2.25m run' ="
          " the paper's recording (a straight drive after training, odometry anchored at the true start)")
    print(f"    {'scans/poses':<12} {'comb':<6} {'paint':<7} {'pr':>2} {'tol':>3}   {'raw acc':>7} {'raw cov':>7}   "
          f"{'fused acc':>9} {'fused cov':>9}   fused better on both?")
    start_xy = (c.start[0], c.start[1])
    sets = [("wander/odom", c.scans, c.params, segs_odom, (0.0, 0.0)),
            ("wander/true", true_scans, world_params, c.world_segments, start_xy)]
    if c.vis_scans:
        sets.append(("2.25m run", c.vis_scans, world_params, c.world_segments, start_xy))
    models: list[tuple[str, VotingARTMAP]] = [(f"online {c.samples}", c.model)]
    if dataset:
        models.append(_dataset_model(dataset))
    for mname, base_model in models:
        print(f"    -- model: {mname} samples ('virtual' = the mapper's virtual-sensor model and confidence gate,"
              " 'paper' = the raw sonar's model, every reading)")
        for poses, scans, params, segs, seed in sets:
            for comb, prune, paint in (("median", 0, "virtual"), ("median", 0, "paper"), ("mean", 0, "virtual"),
                                       ("median", 2, "virtual")):
                model = _combined(base_model, comb)
                if prune:
                    model = _pruned(model, prune)
                pp = params if paint == "virtual" else dataclasses.replace(
                    params, virtual_max_sigma_m=None, virtual_beam_half_width_rad=0.2618,
                    virtual_occupied_radial_sigma_m=0.05, virtual_occupied_angular_sigma_rad=0.12)
                painter = paint_scans(scans, pp, sensors=VirtualSensors(model, OnlineFusion().bins))
                for tol in (1, 2):
                    (_, qr), (_, qf) = _quality_rows(painter, segs, tol, seed)
                    better = qf.cell_accuracy > qr.cell_accuracy and qf.wall_coverage > qr.wall_coverage
                    print(f"    {poses:<12} {comb:<6} {paint:<7} {prune:>2} {tol:>3}   {qr.cell_accuracy:7.3f} "
                          f"{qr.wall_coverage:7.3f}   {qf.cell_accuracy:9.3f} {qf.wall_coverage:9.3f}   "
                          f"{'yes' if better else 'NO'}")


def _dataset_model(path: str) -> tuple[str, VotingARTMAP]:
    """Five median voters trained on a dataset CSV's S1..S8 and tangent-corrected labels (as OnlineFusion)."""
    from b14d.artmap import scale_sonar
    from b14d.dataset import read_dataset

    ds = read_dataset(path)
    bins = OnlineFusion().bins
    s = np.where(np.isfinite(ds.S[:, :8]), ds.S[:, :8], 6.0)
    model = VotingARTMAP(n_voters=5, seed=0, combine="median")
    model.partial_fit(np.asarray(scale_sonar(s, 6.0), dtype=np.float64), bins.bin_index(ds.d_m),
                      classes=np.arange(len(bins.centres_m)))
    return f"dataset {Path(path).name} {len(ds)}", model


def _combined(model: VotingARTMAP, combine: str) -> VotingARTMAP:
    import copy

    other = copy.deepcopy(model)
    other.set_params(combine=combine)
    return other


def _pruned(model: VotingARTMAP, min_count: int) -> VotingARTMAP:
    import copy

    other = copy.deepcopy(model)
    other.prune(min_count)
    return other


WARMUP_SAMPLES = 10_000  # as b14d demo (DEFAULT_WARMUP_SAMPLES) and the paper's 10,167-sample set
PAPER_RUN_SEEDS = range(20)


def _paper_run(tmp: Path, seed: int) -> list[Scan]:
    """One lock-step recording of the paper's run (demo's 2.25 m straight drive) on ``sim://bu-lab?seed=S``.

    The scans come from the live :class:`Mapper`'s integration rule with the demo's drift correction, their
    poses anchored at the true start as in ``b14d demo``.
    """
    from b14d.commands.demo import DEFAULT_DRIFT_RADPM, _visualization_run, grid_geometry
    from drivers.sim import lockstep
    from drivers.sim.world import load_world
    from drivers.transport import clock_for_url

    url = f"sim://bu-lab?speed=max&seed={seed}"
    segs, _ = load_world("bu-lab").segment_array()

    async def main() -> list[Scan]:
        daemon = _daemon(tmp, url, clock=clock_for_url(url))
        mapper = Mapper(daemon.clock, daemon.publish,
                        MapperParams(drift_radpm=DEFAULT_DRIFT_RADPM, **grid_geometry(segs, 0.05)))
        mapper.attach(daemon)
        box: list[Any] = []

        async def drive() -> None:
            await daemon.ready.wait()
            box.append(await _visualization_run(daemon, mapper))
            daemon.request_stop()

        daemon.add_task("drive", drive)
        await daemon.run()
        vis = box[0]
        scans: list[Scan] = vis.anchored(
            [s for s in mapper.history if vis.first_index <= s.index <= vis.last_index])
        return scans

    return lockstep.run(main())


def bench_paper_runs(tmp: Path, models: list[tuple[str, VotingARTMAP]]) -> None:
    """Raw vs fused on many recordings of the paper's run (one per simulator seed): means and win counts."""
    from b14d.commands.demo import grid_geometry
    from drivers.sim.world import load_world

    world = load_world("bu-lab")
    segs, _ = world.segment_array()
    seed = (world.start[0], world.start[1])  # the room's free space: reachable from the start
    t0 = time.monotonic()
    runs = [_paper_run(tmp, sim_seed) for sim_seed in PAPER_RUN_SEEDS]
    print(f"quality over {len(runs)} recordings of the paper's 2.25 m run (sim seeds {PAPER_RUN_SEEDS.start}-"
          f"{PAPER_RUN_SEEDS.stop - 1}, {sum(map(len, runs)) / len(runs):.0f} scans each, lock-step, "
          f"{time.monotonic() - t0:.0f} s wall); demo's grid and confidence gate "
          f"(virtual_max_sigma_m {VIRTUAL_MAX_SIGMA_M}), tolerance 1 cell, free cells right only inside the room; "
          "sonar validation gate "
          f"{VIRTUAL_SONAR_GATE:g} sigma (the demo's) and off (the paper's virtual sensors):")
    print(f"    {'model':<28} {'gate':>4}  {'raw acc':>7} {'raw cov':>7}   {'fused acc':>9} {'fused cov':>9}   "
          "runs where fused is better on both")
    for name, model in models:
        sensors = VirtualSensors(model, OnlineFusion().bins)
        for gate in (VIRTUAL_SONAR_GATE, 0.0):
            params = MapperParams(virtual_max_sigma_m=VIRTUAL_MAX_SIGMA_M, virtual_sonar_gate=gate,
                                  **grid_geometry(segs, 0.05))
            rows = []
            for scans in runs:
                painter = paint_scans(scans, params, sensors=sensors)
                assert painter.fused is not None
                qr, qf = (map_quality(g, segs, free_space_seed_m=seed) for g in (painter.raw, painter.fused))
                qr_open, qf_open = map_quality(painter.raw, segs), map_quality(painter.fused, segs)
                rows.append((qr.cell_accuracy, qr.wall_coverage, qf.cell_accuracy, qf.wall_coverage,
                             qr_open.cell_accuracy, qf_open.cell_accuracy))
            a = np.array(rows)
            wins = int(np.sum((a[:, 2] > a[:, 0]) & (a[:, 3] > a[:, 1])))
            wins_open = int(np.sum((a[:, 5] > a[:, 4]) & (a[:, 3] > a[:, 1])))
            m = a.mean(axis=0)
            print(f"    {name:<28} {gate:4g}  {m[0]:7.3f} {m[1]:7.3f}   {m[2]:9.3f} {m[3]:9.3f}   {wins}/{len(runs)}"
                  f"  (mean better on both: {'yes' if m[2] > m[0] and m[3] > m[1] else 'NO'}; free behind walls "
                  f"counted right: acc {m[4]:.3f} vs {m[5]:.3f}, {wins_open}/{len(runs)})")


def _warmup_dataset(tmp: Path, samples: int = WARMUP_SAMPLES) -> str:
    """A bu-lab dataset collected lock-step by the standalone collector (what ``b14d demo`` trains on first)."""
    from b14d.commands.collect import collect_standalone
    from drivers.sim import lockstep

    path = tmp / "warmup.csv"
    t0 = time.monotonic()
    lockstep.run(collect_standalone(path, samples, seed=1000, install_signals=False))
    print(f"(warm-up dataset: {samples} samples collected lock-step in {time.monotonic() - t0:.0f} s wall)")
    return str(path)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.monotonic()
        collected = asyncio.run(_collect(Path(tmp), QUALITY_SIM_S))
        print(f"(collection run: {QUALITY_SIM_S:.0f} simulated s in {time.monotonic() - t0:.0f} s wall)")
        dataset = os.environ.get("B14D_MAPLIVE_DATASET") or _warmup_dataset(Path(tmp))
        bench_paper_runs(Path(tmp), [(f"online {collected.samples}", collected.model), _dataset_model(dataset)])
        bench_quality(collected, dataset)
    bench_latency(collected.model)
