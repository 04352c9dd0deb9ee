"""``b14d eval DATASET.csv``: the cross-validated Table-1 evaluation of paper 000, with figures.

Writes into ``--out DIR`` (default ``DATASET_eval/`` next to the dataset): ``table1.csv``, ``table1.md``,
``table1_range.csv``, ``baselines.csv``, ``results.csv`` (see :mod:`b14d.evaluation.report`) and the PNG
figures of :mod:`b14d.evaluation.figures`; prints the table. A progress bar (done/total, ETA) goes to
stderr. Exit status 0 on success, 2 for a bad or unusable dataset.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from pathlib import Path
from typing import TextIO

logger = logging.getLogger(__name__)


class ProgressBar:
    """A one-line text progress bar with an ETA. On a terminal it redraws in place; elsewhere (logs, CI)
    it prints a line at every 10 % so the output stays short."""

    def __init__(self, label: str, stream: TextIO | None = None, width: int = 30) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self._t0 = time.monotonic()
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last_decile = -1

    def __call__(self, done: int, total: int) -> None:
        frac = done / total if total else 1.0
        elapsed = time.monotonic() - self._t0
        eta = f"{elapsed / frac - elapsed:5.0f} s" if 0 < frac < 1 else ("  done" if frac >= 1 else "    ?")
        filled = round(frac * self.width)
        line = f"{self.label} [{'#' * filled}{'.' * (self.width - filled)}] {done}/{total}  " \
               f"elapsed {elapsed:4.0f} s  ETA {eta}"
        if self._tty:
            self.stream.write("\r" + line + ("\n" if done >= total else ""))
        else:
            decile = int(frac * 10)
            if decile == self._last_decile:
                return
            self._last_decile = decile
            self.stream.write(line + "\n")
        self.stream.flush()


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("eval", help="cross-validated Table-1 evaluation of a dataset (paper 000)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dataset", type=Path, help="dataset CSV (the b14d dataset format)")
    p.add_argument("--out", type=Path, default=None, help="output directory (default: DATASET_eval/)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes (default 1; 0 = one per CPU)")
    p.add_argument("--seed", type=int, default=0, help="seed of the folds and orderings (default 0)")
    p.add_argument("--combine", choices=("mean", "median"), default="mean",
                   help="how the five orderings' predictions are combined (default mean, as the paper)")
    p.add_argument("--target", choices=("d", "d_raw"), default="d",
                   help="label: d_m (tangent-corrected, default) or d_raw_m (as the paper's Table 1)")
    p.add_argument("--folds", type=int, default=5, help="cross-validation folds (default 5)")
    p.add_argument("--orderings", type=int, default=5, help="orderings (voters) per fold (default 5)")
    p.add_argument("--test", choices=("distributed", "wta"), default=None,
                   help="network test rule (default: the library's, distributed)")
    p.add_argument("--power", type=float, default=None,
                   help="gradient power p of the distributed test (default: the library's)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures and the pruning study")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from b14d.artmap import DistanceBins
    from b14d.dataset import DatasetError, read_dataset
    from b14d.evaluation.crossval import EvalConfig, evaluate, pruning_curve
    from b14d.evaluation.report import format_report, write_report

    if args.jobs < 0:
        print(f"b14d eval: --jobs must be >= 0, got {args.jobs}", file=sys.stderr)
        return 2
    jobs = args.jobs or os.cpu_count() or 1
    network_params: dict[str, object] = {}
    if args.test is not None:
        network_params["test"] = args.test
    if args.power is not None:
        network_params["power"] = args.power
    try:
        ds = read_dataset(args.dataset)
    except DatasetError as exc:
        print(f"b14d eval: {exc}", file=sys.stderr)
        return 2
    out: Path = args.out if args.out is not None else args.dataset.with_name(args.dataset.stem + "_eval")
    try:
        cfg = EvalConfig(n_folds=args.folds, n_orderings=args.orderings, seed=args.seed, combine=args.combine,
                         target=args.target, network_params=network_params)
        result = evaluate(ds, cfg, jobs=jobs, progress=ProgressBar("eval"))
    except ValueError as exc:
        print(f"b14d eval: {args.dataset}: {exc}", file=sys.stderr)
        return 2
    files = write_report(result, out)
    if not args.no_figures and result.results:
        from b14d.evaluation.figures import write_figures

        best = result.best_fusion()
        pruning = pruning_curve(ds, best, cfg)
        files += write_figures(result, out, DistanceBins(cfg.d_max_m, cfg.n_bins).edges_m, pruning=pruning,
                               pruning_combo=best.name)
    print(format_report(result))
    print(f"\n{result.n_samples} samples evaluated in {result.elapsed_s:.1f} s; wrote {len(files)} files to {out}")
    logger.info("eval files: %s", ", ".join(str(f) for f in files))
    return 0
