"""``b14d map DATASET_OR_RECORDING --out DIR [--model MODEL]``: rebuild an occupancy grid offline.

Replays recorded scans through the live mapper's integration rule (``b14d.painting.ScanSelector``) and grid:

* a dataset CSV (``b14d collect``): each row is a pose and a 16-sonar ring (S1..S16), all readings fresh;
* an ``.mcap`` from ``b14d run --record``: its ``odom`` and ``sonar`` messages in the order the live mapper saw
  them; the live grid geometry and rule (recorded once as ``map_params``) are used unless overridden here, so
  the rebuilt raw grid is the live one, cell for cell.

From raw sonar, or with ``--model`` through the 16 ARTMAP virtual sensors of a trained ``.npz`` ensemble
(``--max-sigma-m`` and ``--sonar-gate``: the confidence and sonar validation gates of ``b14d.painting``, as
recorded by default; ``b14d demo`` paints with 0.2 and 1).
Writes ``DIR/map.pgm`` + ``DIR/map.yaml`` (ROS map_server, trinary) and ``DIR/map.png`` (the paper's gray
scale: mid-gray unknown, black occupied, white free; the robot's path in colour) and prints where.
Exit status 0, or 2 for a bad input file, model or option (the message names it).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from b14d.artmap.errors import ArtmapError
from b14d.painting import MapperParams
from b14d.replay import ReplayError, load_scans, paint_scans, recorded_params
from mapping import MapFileError, save_map, write_png


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    defaults = MapperParams()
    p = subparsers.add_parser("map", help="rebuild an occupancy grid from a dataset CSV or a recording",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("source", metavar="DATASET_OR_RECORDING", help="dataset .csv or b14d .mcap recording")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    p.add_argument("--model", metavar="MODEL", default=None, help="trained VotingARTMAP .npz: map the virtual sensors")
    p.add_argument("--combine", choices=("mean", "median", "scores"), default=None,
                   help="how the model's voters are combined (default: as saved)")
    p.add_argument("--prune", type=int, default=0, metavar="N",
                   help="drop categories with an instance count below N (paper section 5.3; default 0 = keep all)")
    p.add_argument("--resolution-m", type=float, default=None, help=f"cell size (default {defaults.resolution_m})")
    p.add_argument("--size-m", type=float, nargs=2, default=None, metavar=("W", "H"),
                   help=f"grid size (default {defaults.width_m} x {defaults.height_m}, centred on the first pose)")
    p.add_argument("--origin-m", type=float, nargs=2, default=None, metavar=("X", "Y"),
                   help="lower-left corner of the grid in the odometry frame (default: centred on the first pose)")
    p.add_argument("--drift", type=float, default=None, metavar="RADPM",
                   help="constant-curvature drift correction, rad per metre travelled (paper section 4.2)")
    p.add_argument("--max-sigma-m", type=float, default=None, metavar="M",
                   help="with --model: paint only virtual readings whose voters spread at most M (default: as "
                        "recorded, else all; b14d demo: 0.2)")
    p.add_argument("--sonar-gate", type=float, default=None, metavar="K",
                   help="with --model: validate virtual readings against their centre sonars within K spreads "
                        "(default: as recorded, else 0 = off; b14d demo: 1)")
    p.add_argument("--scale", type=int, default=4, help="PNG pixels per cell (default 4)")
    p.set_defaults(func=run)


def _params(args: argparse.Namespace, source: Path) -> MapperParams:
    params = MapperParams()
    if source.suffix.lower() == ".mcap":
        params = recorded_params(source) or params
    changes: dict[str, Any] = {}
    if args.resolution_m is not None:
        changes["resolution_m"] = args.resolution_m
        if args.origin_m is None and args.size_m is None:
            changes["origin_m"] = params.origin_m
    if args.size_m is not None:
        changes["width_m"], changes["height_m"] = args.size_m
        changes["origin_m"] = None
    if args.origin_m is not None:
        changes["origin_m"] = (args.origin_m[0], args.origin_m[1])
    if args.drift is not None:
        changes["drift_radpm"] = args.drift
    if args.max_sigma_m is not None:
        if not (math.isfinite(args.max_sigma_m) and args.max_sigma_m > 0):
            raise ReplayError(f"--max-sigma-m must be a number > 0, got {args.max_sigma_m!r}")
        changes["virtual_max_sigma_m"] = args.max_sigma_m
    if args.sonar_gate is not None:
        if not (math.isfinite(args.sonar_gate) and args.sonar_gate >= 0):
            raise ReplayError(f"--sonar-gate must be a number >= 0, got {args.sonar_gate!r}")
        changes["virtual_sonar_gate"] = args.sonar_gate
    try:
        return dataclasses.replace(params, **changes)
    except ValueError as exc:
        raise ReplayError(str(exc).replace("mapping.", "--")) from exc


def run(args: argparse.Namespace) -> int:
    source = Path(args.source)
    out = Path(args.out)
    if args.scale < 1:
        print("b14d map: --scale must be >= 1", file=sys.stderr)
        return 2
    try:
        params = _params(args, source)
        sensors = None
        if args.model is not None:
            from b14d.fusion import VirtualSensors

            sensors = VirtualSensors.from_file(args.model, combine=args.combine, prune_min_count=args.prune)
        scans = load_scans(source, params)
        painter = paint_scans(scans, params, sensors=sensors)
    except (ReplayError, ArtmapError) as exc:
        print(f"b14d map: {exc}", file=sys.stderr)
        return 2
    grid = painter.fused if sensors is not None and painter.fused is not None else painter.raw
    path_xy = np.array([s.pose[:2] for s in scans], dtype=np.float64).reshape(-1, 2)
    try:
        yaml_path, pgm_path = save_map(grid, out / "map")
        png_path = write_png(out / "map.png", grid, path_xy=path_xy, robot_pose=scans[-1].pose, scale=args.scale)
    except (OSError, MapFileError) as exc:
        print(f"b14d map: cannot write into {out}: {exc}", file=sys.stderr)
        return 2
    what = f"virtual sensors of {args.model}" if sensors is not None else "raw sonar"
    print(f"b14d map: {len(scans)} scans from {source} ({what}), {grid.width}x{grid.height} cells "
          f"at {grid.resolution_m} m")
    print(f"  {pgm_path}\n  {yaml_path}\n  {png_path}")
    return 0
