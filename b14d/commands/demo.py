"""``b14d demo``: the main job (what ``make run`` runs) — paper 000 end to end on the simulator.

Starts the daemon in-process on the simulated ``bu-lab`` at a fast simulated speed with the simulated camera,
lets the random-wander collector (section 2) label samples, trains the five ARTMAP voters online from them,
switches the live map from raw sonar to the 16 virtual sensors once enough samples are learnt (sections 4–5),
streams everything on the usual endpoints and records the session. After ``--sim-seconds`` of simulated time
it leaves under ``runs/<timestamp>/``:

* ``dataset.csv`` — the labelled samples (``b14d eval`` / ``b14d map`` read it);
* ``model.npz`` — the trained VotingARTMAP ensemble;
* ``session.mcap`` — the recording (odometry, sonar, IR, visual sonar, virtual ranges, grids, status);
  ``b14d map session.mcap --model model.npz`` rebuilds the fused map from it, Foxglove opens it;
* ``map_raw.{png,pgm,yaml}`` and ``map_fused.{png,pgm,yaml}`` — the raw-sonar and the virtual-sensor maps,
  built side by side from the same scans (the fused one through the final model), the true walls in green;
* ``summary.txt`` — the run's figures and the map-quality table against the simulator's ground truth.

Before the live run the demo collects ``--warmup-samples`` (default 10,000) lock-step into ``dataset.csv`` and
teaches them to the voters: the paper's maps (figures 10-11) came from the network trained on its whole
10,167-sample data set, while the live run of the default length adds only ~1,000 samples of its own; with
5,000 the fused map beat raw sonar on both measures in all 40 recordings for two collections, in 15 for a
third (README).
``--pretrain DATASET.csv`` teaches a dataset collected beforehand (``b14d collect --samples 10000``) instead.

If the default telemetry/command ports are taken, the demo says so and uses ``ipc://`` endpoints in the run
directory instead (``--pub``/``--rpc`` choose others).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import logging
import math
import socket
import sys
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

log = logging.getLogger(__name__)

DEFAULT_SPEED = 20.0
DEFAULT_SIM_SECONDS = 2400.0
DEFAULT_MIN_SAMPLES = 300
DEFAULT_WARMUP_SAMPLES = 10_000  # the paper trained its maps on 10,167 samples; 5,000 are not always enough
DEFAULT_DRIFT_RADPM = -0.03  # the simulated floor veers right 0.03 rad/m (paper section 4.2's correction)
WORLD = "bu-lab"
PATH_SHOWN_S = 60.0
VIS_TRAVEL_M = 2.25  # paper 000 section 4.2: "the robot moves forward 2.25 meters in the training area"
VIS_SPEED_MPS = 0.3


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("demo", help="the main job: collect, learn online, map raw vs fused (make run)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sim-seconds", type=float, default=DEFAULT_SIM_SECONDS,
                   help=f"simulated time to run (default {DEFAULT_SIM_SECONDS:.0f} s)")
    p.add_argument("--speed", type=float, default=DEFAULT_SPEED,
                   help=f"simulated seconds per wall second (default {DEFAULT_SPEED:.0f})")
    p.add_argument("--seed", type=int, default=1, help="simulator and behaviour seed (default 1)")
    p.add_argument("--min-samples", type=int, default=DEFAULT_MIN_SAMPLES,
                   help="samples learnt before mapping switches to the virtual sensors "
                        f"(default {DEFAULT_MIN_SAMPLES})")
    p.add_argument("--combine", choices=("mean", "median"), default="median",
                   help="how the five voters are combined (paper figure 11: median; default)")
    p.add_argument("--drift", type=float, default=DEFAULT_DRIFT_RADPM, metavar="RADPM",
                   help=f"odometry curvature correction, rad/m (default {DEFAULT_DRIFT_RADPM})")
    p.add_argument("--runs-dir", default="runs", metavar="DIR", help="parent of the run directory (default runs/)")
    p.add_argument("--pub", default="tcp://127.0.0.1:5555", metavar="ENDPOINT", help="telemetry PUB endpoint")
    p.add_argument("--rpc", default="tcp://127.0.0.1:5556", metavar="ENDPOINT", help="command endpoint")
    p.add_argument("--no-camera", action="store_true", help="without the simulated camera (sonar only)")
    p.add_argument("--warmup-samples", type=int, default=DEFAULT_WARMUP_SAMPLES, metavar="N",
                   help="first collect N samples lock-step (as fast as the machine allows) into the run's dataset "
                        f"and teach them to the voters, as the paper trained on its collected set (default "
                        f"{DEFAULT_WARMUP_SAMPLES}; 0 = learn only online during the live run)")
    p.add_argument("--pretrain", default=None, metavar="DATASET.csv",
                   help="learn this labelled dataset (e.g. from 'b14d collect --samples 10000') before the run, as "
                        "the paper's maps came from the network trained on its whole 10,167-sample data set; the "
                        "run's own samples are learnt on top")
    p.add_argument("--foxglove", nargs="?", type=int, const=8765, default=None, metavar="PORT",
                   help="also serve the live stream to the Foxglove app on ws://127.0.0.1:PORT (default 8765)")
    p.set_defaults(func=run)


# ------------------------------------------------------------------------------------------------ helpers


def _tcp_taken(endpoint: str) -> bool:
    """Whether a ``tcp://HOST:PORT`` endpoint is already bound by someone else (other schemes: False)."""
    if not endpoint.startswith("tcp://"):
        return False
    host, _, port = endpoint[len("tcp://"):].rpartition(":")
    if not port.isdigit() or int(port) == 0:
        return False
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host if host not in ("*", "") else "0.0.0.0", int(port)))
        except OSError:
            return True
    return False


def _endpoints(args: argparse.Namespace, run_dir: Path) -> tuple[str, str, list[str]]:
    notes: list[str] = []
    pub, rpc = args.pub, args.rpc
    if _tcp_taken(pub) or _tcp_taken(rpc):
        taken = ", ".join(e for e in (pub, rpc) if _tcp_taken(e))
        pub, rpc = f"ipc://{run_dir.resolve()}/pub", f"ipc://{run_dir.resolve()}/rpc"
        notes.append(f"NOTE: {taken} is taken (another b14d running?); streaming on {pub} and {rpc} instead "
                     "(choose with --pub/--rpc).")
    return pub, rpc, notes


def _collector_params(seed: int) -> Any:
    from behaviors.wander_collect import WanderCollectParams

    return WanderCollectParams(seed=seed)


def truth_in_odom_frame(world_name: str) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The world's wall segments ``(N, 4)`` and cylinders ``(M, 3)`` in the odometry frame (start pose = 0)."""
    from drivers.sim.world import load_world

    world = load_world(world_name)
    sx, sy, sdeg = world.start
    th = math.radians(sdeg)
    c, s = math.cos(-th), math.sin(-th)

    def tf(x: npt.NDArray[np.float64], y: npt.NDArray[np.float64]) -> tuple[Any, Any]:
        dx, dy = x - sx, y - sy
        return c * dx - s * dy, s * dx + c * dy

    segs, _ = world.segment_array()
    out = np.empty_like(segs)
    out[:, 0], out[:, 1] = tf(segs[:, 0], segs[:, 1])
    out[:, 2], out[:, 3] = tf(segs[:, 2], segs[:, 3])
    circles = np.array([[*tf(np.array(cy.center[0]), np.array(cy.center[1])), cy.radius] for cy in world.cylinders],
                       dtype=np.float64).reshape(-1, 3)
    return out, circles


def grid_geometry(segments: npt.NDArray[np.float64], resolution_m: float, margin_m: float = 0.4) -> dict[str, Any]:
    """``origin_m``, ``width_m``, ``height_m`` of a grid covering the walls with a margin (whole cells)."""
    xs = np.concatenate([segments[:, 0], segments[:, 2]])
    ys = np.concatenate([segments[:, 1], segments[:, 3]])
    ox = math.floor((xs.min() - margin_m) / resolution_m) * resolution_m
    oy = math.floor((ys.min() - margin_m) / resolution_m) * resolution_m
    w = math.ceil((xs.max() + margin_m - ox) / resolution_m) * resolution_m
    h = math.ceil((ys.max() + margin_m - oy) / resolution_m) * resolution_m
    return {"origin_m": (ox, oy), "width_m": w, "height_m": h}


def _world_truth(world_name: str) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    from drivers.sim.world import load_world

    world = load_world(world_name)
    segs, _ = world.segment_array()
    circles = np.array([[c.center[0], c.center[1], c.radius] for c in world.cylinders],
                       dtype=np.float64).reshape(-1, 3)
    return segs, circles


@dataclass
class _VisRun:
    """The paper's recording (section 4.2): a straight drive after training, its scans ``first..last_index``.

    Its odometry poses are re-anchored at the simulator's true pose at the start (as the paper's recording
    started at a known spot in the room), so the maps can be drawn over the true walls.
    """

    first_index: int
    odom_anchor: tuple[float, float, float]
    true_anchor: tuple[float, float, float]
    last_index: int = -1
    travel_m: float = 0.0

    def anchored(self, scans: list[Any]) -> list[Any]:
        ox, oy, oth = self.odom_anchor
        tx, ty, tth = self.true_anchor
        rot = tth - oth
        c, s = math.cos(rot), math.sin(rot)
        out = []
        for sc in scans:
            dx, dy = sc.pose[0] - ox, sc.pose[1] - oy
            pose = (tx + c * dx - s * dy, ty + s * dx + c * dy, math.remainder(sc.pose[2] + rot, 2 * math.pi))
            out.append(dataclasses.replace(sc, pose=pose))
        return out


@dataclass
class _Outcome:
    run_dir: Path
    lines: list[str] = field(default_factory=list)


# ------------------------------------------------------------------------------------------------ the run


def run(args: argparse.Namespace) -> int:
    if not (args.sim_seconds > 0 and args.speed > 0 and args.min_samples >= 1):
        print("b14d demo: --sim-seconds and --speed must be > 0, --min-samples >= 1", file=sys.stderr)
        return 2
    stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
    run_dir = Path(args.runs_dir) / stamp
    n = 1
    while run_dir.exists():
        n += 1
        run_dir = Path(args.runs_dir) / f"{stamp}-{n}"
    try:
        run_dir.mkdir(parents=True)
    except OSError as exc:
        print(f"b14d demo: cannot create {run_dir}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    if args.warmup_samples > 0 and not args.pretrain:
        status = _warmup(args, run_dir)
        if status != 0:
            return status
    try:
        return asyncio.run(_demo(args, run_dir))
    except KeyboardInterrupt:
        print(f"\nb14d demo: interrupted; partial results in {run_dir}/", file=sys.stderr)
        return 130


def _warmup(args: argparse.Namespace, run_dir: Path) -> int:
    """Collect ``--warmup-samples`` into the run's dataset with the standalone collector (lock-step), and make
    that file the voters' pre-training set. The live run then appends its own runs to the same file."""
    from b14d.commands.collect import Progress, collect_standalone
    from drivers.sim import lockstep

    dataset = run_dir / "dataset.csv"
    print(f"b14d demo: collecting {args.warmup_samples} samples by random wander in {WORLD} (lock-step) ...",
          flush=True)
    wall0 = time.monotonic()
    try:
        lockstep.run(collect_standalone(dataset, args.warmup_samples, world=WORLD, seed=args.seed + 1000,
                                        progress=Progress(args.warmup_samples), install_signals=False))
    except KeyboardInterrupt:
        print(f"\nb14d demo: interrupted; partial results in {run_dir}/", file=sys.stderr)
        return 130
    print(f"b14d demo: {args.warmup_samples} samples in {time.monotonic() - wall0:.0f} s -> {dataset}")
    args.pretrain = str(dataset)
    return 0


async def _demo(args: argparse.Namespace, run_dir: Path) -> int:
    from b14d.collection import install
    from b14d.config import ConfigError, parse_config
    from b14d.dataset import DatasetWriter
    from b14d.fusion import FusionParams, OnlineFusion
    from b14d.mapper import Mapper
    from b14d.painting import VIRTUAL_MAX_SIGMA_M, VIRTUAL_SONAR_GATE, MapperParams
    from b14d.runtime import Daemon
    from b14d.session import SessionRecorder

    pub, rpc, notes = _endpoints(args, run_dir)
    for note in notes:
        print(note)
    segments, circles = truth_in_odom_frame(WORLD)
    # The fused map paints only confident virtual readings, validated against their centre sonars (b14d.painting
    # module docstring).
    params = MapperParams(resolution_m=0.05, drift_radpm=args.drift, virtual_max_sigma_m=VIRTUAL_MAX_SIGMA_M,
                          virtual_sonar_gate=VIRTUAL_SONAR_GATE, **grid_geometry(segments, 0.05))
    cfg_table: dict[str, Any] = {
        "base": {"url": f"sim://{WORLD}?speed={args.speed:g}&seed={args.seed}"},
        "zmq": {"pub": pub, "rpc": rpc},
        "behavior": {"initial": "wander_collect"},
    }
    if not args.no_camera:
        cfg_table["camera"] = {"url": "sim://"}
    try:
        cfg = parse_config(cfg_table)
    except ConfigError as exc:
        print(f"b14d demo: bad option: {exc}", file=sys.stderr)
        return 2
    pretrain = None
    if args.pretrain:
        from b14d.dataset import DatasetError, read_dataset

        try:
            pretrain = read_dataset(args.pretrain)
        except (DatasetError, OSError) as exc:
            print(f"b14d demo: --pretrain {args.pretrain}: {exc}", file=sys.stderr)
            return 2
    daemon = Daemon(cfg)
    try:
        session = SessionRecorder(run_dir / "session.mcap", foxglove_port=args.foxglove)
    except (OSError, RuntimeError) as exc:
        print(f"b14d demo: cannot record/serve: {exc}", file=sys.stderr)
        return 2
    session.attach(daemon)
    fusion = OnlineFusion(FusionParams(min_samples=args.min_samples, combine=args.combine, seed=args.seed))
    if pretrain is not None:
        fusion.learn(np.where(np.isfinite(pretrain.S[:, :8]), pretrain.S[:, :8], 6.0), pretrain.d_m)
        print(f"b14d demo: pre-trained the voters on {fusion.samples_learnt} samples of {args.pretrain}")
    mapper = Mapper(daemon.clock, daemon.publish, params, fusion=fusion, record=session.record)
    mapper.attach(daemon)
    sink, wander = install(daemon, DatasetWriter(run_dir / "dataset.csv"), _collector_params(args.seed))

    wall0 = time.monotonic()
    print(f"b14d demo: simulated {WORLD} at {args.speed:g}x for {args.sim_seconds:.0f} simulated s "
          f"(~{args.sim_seconds / args.speed:.0f} s of wall time); results in {run_dir}/")
    print(f"  live: b14d tap grid range sample status   (telemetry {pub}, commands {rpc})")
    if session.foxglove_port is not None:
        print(f"  live in Foxglove: open a connection to ws://127.0.0.1:{session.foxglove_port}")

    nudges = [0]
    vis_box: list[_VisRun] = []

    async def supervise() -> None:
        await asyncio.wait_for(daemon.ready.wait(), 30)
        next_print = time.monotonic()
        announced = False
        unstick = _Unstick(daemon, wander)
        while daemon.clock.now_s() < args.sim_seconds:
            await unstick.check()
            nudges[0] = unstick.nudges
            if mapper.source == "artmap" and not announced:
                announced = True
                print(f"  [{daemon.clock.now_s():6.0f} s] {fusion.samples_learnt} samples learnt: mapping switched "
                      "to the 16 ARTMAP virtual sensors")
            if time.monotonic() >= next_print:
                next_print += 10.0
                print(f"  [{daemon.clock.now_s():6.0f} s sim, {time.monotonic() - wall0:4.0f} s wall] "
                      f"samples {sink.samples:5d}  categories {_categories(fusion):5d}  "
                      f"scans {mapper.selector.count:5d}"
                      f"  mapping from {mapper.source}", flush=True)
            await daemon.clock.sleep(1.0)
        print(f"  [{daemon.clock.now_s():6.0f} s] collection over: the paper's recording, "
              f"{VIS_TRAVEL_M} m straight across the room")
        vis_box.append(await _visualization_run(daemon, mapper))
        daemon.request_stop()

    daemon.add_task("demo", supervise)
    try:
        await daemon.run()
    except ConfigError as exc:
        print(f"b14d demo: {exc}", file=sys.stderr)
        return 2
    finally:
        if sink.writer is not None:
            sink.writer.close()
        session.close()
    print(f"b14d demo: stopped after {daemon.clock.now_s():.0f} simulated s ({time.monotonic() - wall0:.0f} s wall); "
          "writing results")
    outcome = _write_results(run_dir, wander=wander, nudges=nudges[0], mapper=mapper, fusion=fusion, params=params,
                             segments=segments, circles=circles, rows=sink.rows_written,
                             vis=vis_box[0] if vis_box else None)
    print("\n".join(outcome.lines))
    return 0


async def _visualization_run(daemon: Any, mapper: Any) -> _VisRun:
    """Carry the robot to the world's start (the simulator's teleport), let the sonar ring refresh, then drive
    straight ``VIS_TRAVEL_M`` under teleop; the scans of that drive make the paper-style figures."""
    from drivers.sim.world import load_world
    from drivers.types import VelocityCommand

    d = daemon
    d.switch_behavior("teleop")
    d.teleop.command(VelocityCommand(0.0, 0.0), 1.0)
    await d.clock.sleep(1.0)
    robot = d.transport.robot
    sx, sy, sdeg = load_world(WORLD).start
    robot.set_pose(sx, sy, math.radians(sdeg))
    await d.clock.sleep(1.5)  # a full ring (240 ms) and a period-rule integration at the new place
    start_pose = mapper.selector.pose
    vis = _VisRun(first_index=mapper.selector.count, odom_anchor=start_pose, true_anchor=robot.true_pose())
    duration_s = VIS_TRAVEL_M / VIS_SPEED_MPS
    t_end = d.clock.now_s() + duration_s
    while d.clock.now_s() < t_end:
        d.teleop.command(VelocityCommand(VIS_SPEED_MPS, 0.0), 0.5)
        await d.clock.sleep(0.2)
    d.teleop.command(VelocityCommand(0.0, 0.0), 1.0)
    await d.clock.sleep(1.0)
    end = mapper.selector.pose
    vis.last_index = mapper.selector.count - 1
    vis.travel_m = math.hypot(end[0] - start_pose[0], end[1] - start_pose[1])
    await d.clock.sleep(0.5)  # let the mapper's worker catch up before the stop
    return vis


class _Unstick:
    """Frees the collector when it is caught in a loop against a wall (no labelled run for a long while).

    Why: ``wander_collect`` used to discard a run the moment *any* bumper sector was pressed, so a robot resting
    against a convex corner could turn, "start" a run and discard it forever without moving. The behaviour now
    ends a run only on a contact in the direction of travel and backs off a front contact before turning, so
    this is a safety net for any other loop: the robot is backed (or driven) 15 cm away from the contact under
    teleop, then the collector resumes.
    """

    STUCK_AFTER_S = 45.0

    def __init__(self, daemon: Any, wander: Any) -> None:
        self.daemon = daemon
        self.wander = wander
        self._runs = -1
        self._since_s = 0.0
        self.nudges = 0

    async def check(self) -> None:
        from drivers.types import VelocityCommand

        d = self.daemon
        now = d.clock.now_s()
        if self.wander.runs_completed != self._runs:
            self._runs = self.wander.runs_completed
            self._since_s = now
            return
        if now - self._since_s < self.STUCK_AFTER_S:
            return
        obs = d.observation()
        bump = obs.bump if obs is not None else None
        front = bool(bump is not None and bump.panels and bump.panels[0])
        v = -0.15 if front else 0.15
        log.info("collector stuck for %.0f s (discards %s): nudging %s", now - self._since_s,
                 dict(self.wander.discards), "back" if front else "forward")
        self.nudges += 1
        d.switch_behavior("teleop")
        d.teleop.command(VelocityCommand(v, 0.0), 1.0)
        await d.clock.sleep(1.5)
        d.teleop.command(VelocityCommand(0.0, 0.8), 2.0)
        await d.clock.sleep(2.5)
        d.switch_behavior("wander_collect")
        self._since_s = d.clock.now_s()


def _dataset_rows(path: Path) -> int:
    """Data rows of a dataset CSV (0 when it is missing or unreadable: the summary must still be written)."""
    try:
        with path.open("rb") as f:
            return max(0, sum(1 for _ in f) - 1)
    except OSError:
        return 0


def _categories(fusion: Any) -> int:
    try:
        return int(fusion.model.n_categories_)
    except (AttributeError, ValueError):
        return 0


def _write_results(run_dir: Path, *, wander: Any, nudges: int, mapper: Any, fusion: Any, params: Any,
                   segments: npt.NDArray[np.float64], circles: npt.NDArray[np.float64], rows: int,
                   vis: _VisRun | None) -> _Outcome:
    from b14d.fusion import VirtualSensors
    from b14d.replay import paint_scans
    from mapping import map_quality, save_map, write_png

    out = _Outcome(run_dir)
    scans = list(mapper.history)
    model_path = run_dir / "model.npz"
    sensors = None
    if fusion.samples_learnt > 0:
        fusion.model.save(model_path)
        sensors = VirtualSensors(fusion.model, fusion.bins)
    if not scans:
        out.lines.append("b14d demo: no scan was integrated (did the simulated base start?)")
        return out
    world_segs, world_circles = _world_truth(WORLD)
    # (file suffix, title, scans, grid parameters, walls, cylinders, a point of the room's free space)
    sets: list[tuple[str, str, list[Any], Any, npt.NDArray[np.float64], npt.NDArray[np.float64],
                     tuple[float, float]]] = []
    if vis is not None:
        vis_scans = vis.anchored([sc for sc in scans if vis.first_index <= sc.index <= vis.last_index])
        if vis_scans:
            vis_params = dataclasses.replace(params, drift_radpm=0.0, **grid_geometry(world_segs, params.resolution_m))
            sets.append(("", f"the paper's recording: {vis.travel_m:.2f} m straight across the room after training",
                         vis_scans, vis_params, world_segs, world_circles, vis.true_anchor[:2]))
    # The session map is the wander before the paper's recording: the simulator carried the robot to the start for
    # that recording, a jump the odometry never saw.
    wander_scans = [sc for sc in scans if vis is None or sc.index < vis.first_index] or scans
    sets.append(("_session", "the whole wander before it (odometry frame, drift-corrected)", wander_scans, params,
                 segments, circles, (0.0, 0.0)))  # the odometry frame's origin is the start pose
    head = (f"{'map':<14} {'cell accuracy':>14} {'wall coverage':>14} {'occ precision':>14} {'free accuracy':>14} "
            f"{'free behind walls':>18}")
    tables: list[str] = []
    written: list[str] = []
    for suffix, title, set_scans, set_params, segs, circs, seed in sets:
        painter = paint_scans(set_scans, set_params, sensors=sensors)
        # The session's path: its last minute only (forty minutes of wander would scribble over the map).
        recent = [sc for sc in set_scans if sc.stamp_s >= set_scans[-1].stamp_s - PATH_SHOWN_S] if suffix else set_scans
        path_xy = np.array([sc.pose[:2] for sc in recent]).reshape(-1, 2)
        grids = [("raw", "raw sonar", painter.raw)]
        if painter.fused is not None:
            grids.append(("fused", f"ARTMAP virtual sensors, {fusion.params.combine} of 5 voters", painter.fused))
        tables += ["", f"{title}: {len(set_scans)} scans", head]
        for key, what, grid in grids:
            name = f"map_{key}{suffix}"
            save_map(grid, run_dir / name)
            write_png(run_dir / f"{name}.png", grid, path_xy=path_xy, robot_pose=set_scans[-1].pose,
                      truth_segments=segs, truth_circles=circs if len(circs) else None, scale=4)
            q = map_quality(grid, segs, circs if len(circs) else None, free_space_seed_m=seed)
            tables.append(f"{name:<14} {q.cell_accuracy:14.3f} {q.wall_coverage:14.3f} {q.occupied_precision:14.3f} "
                          f"{q.free_accuracy:14.3f} {q.leaked_free_cells:18d}")
            written.append(f"  {run_dir / name}.png  ({what}; {title.split(':')[0]}; also .pgm + .yaml)")
    summary = [
        "b14d demo summary (paper 000 on the simulated bu-lab)",
        f"samples collected: {rows}   learnt: {fusion.samples_learnt}   categories (5 voters): {_categories(fusion)}",
        f"scans integrated: {len(scans)}   mapping switched to virtual sensors at scan: {mapper.switched_at}",
        f"collector discards: {dict(wander.discards)}   nudges out of a stuck loop: {nudges}",
        f"grid: {params.resolution_m} m cells, drift correction {params.drift_radpm} rad/m",
        "",
        "map quality against the simulator's walls (occupied cells within 1 cell of a wall count as right, free",
        "cells only inside the room: free space behind a wall is the raw sonar's 'horns', mapping.quality):",
        *tables,
    ]
    (run_dir / "summary.txt").write_text("\n".join(summary) + "\n", encoding="utf-8")
    d = run_dir
    out.lines += [
        "", *summary, "",
        f"results in {d}/:",
        f"  {d / 'dataset.csv'}  ({_dataset_rows(d / 'dataset.csv')} labelled samples: the warm-up's and the live "
        f"run's {rows})",
        f"  {model_path}" if model_path.exists() else "  (no model: nothing was learnt)",
        f"  {d / 'session.mcap'}",
        *written,
        f"  {d / 'summary.txt'}",
        "how to view:",
        "  the maps: open the PNGs (gray unknown, black occupied, white free; red: the robot's path;",
        "            green: the true walls)",
        f"  the recording: open {d / 'session.mcap'} in the Foxglove app (/grid, /sonar, /range, /tf)",
        f"  rebuild a map: b14d map {d / 'session.mcap'} --model {model_path} --out {d / 'rebuilt'}",
        "  live, while a demo or daemon runs: b14d tap grid range sample status",
    ]
    with contextlib.suppress(OSError):
        logging.getLogger(__name__).debug("results written to %s", d)
    return out
