"""``b14d vsonar IMAGE... [--out DIR]``: run visual sonar on image files and show what it saw.

For every image, one JSON object on its own stdout line,
``{"image": PATH, "heights": [8 floats], "ranges_m": [8 floats]}`` (PATH as given on the command line), and an
annotated PNG ``DIR/<image stem>.vsonar.png`` (columns, each pixel column's lowest edge, the reported values).
An image that cannot be read is reported on stderr by name and skipped; the exit status is then 1.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2

from drivers.errors import ConfigError
from drivers.vsonar import CameraGeometry, VisualSonarParams, analyze, annotate

DEFAULT_OUT = "vsonar-out"


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    defaults = VisualSonarParams()
    geo = defaults.geometry
    parser = subparsers.add_parser(
        "vsonar", help="visual sonar on image files: JSON per image, annotated PNGs",
        description="Run visual sonar (eight columns, lowest edge from the bottom) on each IMAGE. Prints one JSON "
                    'line per image: {"image": PATH, "heights": [V1..V8 in 0..1, 1 = no edge], "ranges_m": '
                    "[8 ground distances, forward, clipped]} and writes DIR/<stem>.vsonar.png with the columns, "
                    "the detected edge points (red) and each column's value (green) drawn in.")
    parser.add_argument("images", nargs="+", metavar="IMAGE", help="image files (any format OpenCV reads)")
    parser.add_argument("--out", default=DEFAULT_OUT, metavar="DIR",
                        help=f"directory for the annotated PNGs (created if missing; default: ./{DEFAULT_OUT}/)")
    parser.add_argument("--height-m", type=float, default=geo.height_m,
                        help=f"camera height above the floor, m (default {geo.height_m})")
    parser.add_argument("--tilt-deg", type=float, default=geo.tilt_deg,
                        help=f"camera pitch below the horizontal, degrees (default {geo.tilt_deg})")
    parser.add_argument("--hfov-deg", type=float, default=geo.hfov_deg,
                        help=f"horizontal field of view, degrees (default {geo.hfov_deg})")
    parser.add_argument("--detector", choices=("canny", "sobel"), default=defaults.detector,
                        help=f"edge detector (default {defaults.detector})")
    parser.add_argument("--percentile", type=float, default=defaults.column_percentile,
                        help="low percentile of a column's lowest edges that is reported "
                             f"(default {defaults.column_percentile})")
    parser.add_argument("--max-range-m", type=float, default=defaults.max_range_m,
                        help=f"ranges are clipped to this, m (default {defaults.max_range_m})")
    parser.set_defaults(func=run)


def _unique_path(out_dir: Path, image: Path, used: set[Path]) -> Path:
    """``out_dir/<stem>.vsonar.png``, with ``-2``, ``-3``… if two inputs share a stem in one run."""
    candidate = out_dir / f"{image.stem}.vsonar.png"
    n = 2
    while candidate in used:
        candidate = out_dir / f"{image.stem}-{n}.vsonar.png"
        n += 1
    used.add(candidate)
    return candidate


def run(args: argparse.Namespace) -> int:
    try:
        params = VisualSonarParams(
            geometry=CameraGeometry(height_m=args.height_m, tilt_deg=args.tilt_deg, hfov_deg=args.hfov_deg),
            detector=args.detector, column_percentile=args.percentile, max_range_m=args.max_range_m)
    except ConfigError as exc:
        print(f"b14d vsonar: {exc}", file=sys.stderr)
        return 2
    out_dir = Path(args.out)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"b14d vsonar: cannot create output directory {out_dir}: {exc.strerror}", file=sys.stderr)
        return 1
    failures = 0
    used: set[Path] = set()
    for name in args.images:
        path = Path(name)
        image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE) if path.is_file() else None
        if image is None:
            reason = "no such file" if not path.exists() else "not a readable image"
            print(f"b14d vsonar: cannot read image {name}: {reason}", file=sys.stderr)
            failures += 1
            continue
        try:
            detail = analyze(image, params)
        except ValueError as exc:
            print(f"b14d vsonar: cannot analyse image {name}: {exc}", file=sys.stderr)
            failures += 1
            continue
        out_path = _unique_path(out_dir, path, used)
        if not cv2.imwrite(str(out_path), annotate(image, detail)):
            print(f"b14d vsonar: cannot write {out_path}", file=sys.stderr)
            failures += 1
        record = {"image": name, "heights": [round(float(h), 4) for h in detail.heights],
                  "ranges_m": [round(float(r), 4) for r in detail.ranges_m]}
        print(json.dumps(record), flush=True)
    return 1 if failures else 0
