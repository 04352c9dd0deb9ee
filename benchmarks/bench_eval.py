"""Benchmark: the whole 15-combination Table-1 evaluation (issue 5) on 10,000 synthetic samples, ``--jobs 2``.

Target: the cross-validated evaluation (15 combinations × 5 folds × 5 orderings = 375 networks) in ≤ 60 s.
Also times reading the CSV and writing the report, pruning study and figures (what ``b14d eval`` adds).
"""

from __future__ import annotations

import os
import resource
import tempfile
import time
from pathlib import Path

N_SAMPLES = 10_000
JOBS = 2
TARGET_S = 60.0


def main() -> None:
    from b14d.artmap import DistanceBins
    from b14d.dataset import read_dataset
    from b14d.evaluation import EvalConfig, evaluate, pruning_curve
    from b14d.evaluation.figures import write_figures
    from b14d.evaluation.report import format_report, write_report
    from tests import synthdata

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "synth.csv"
        t = time.perf_counter()
        synthdata.write_csv(path, N_SAMPLES, seed=1)
        print(f"generated {N_SAMPLES} synthetic samples in {time.perf_counter() - t:.1f} s (not counted)")

        t0 = time.perf_counter()
        ds = read_dataset(path)
        t_read = time.perf_counter() - t0
        cfg = EvalConfig(seed=0)
        t = time.perf_counter()
        cpu0 = _cpu_s()
        result = evaluate(ds, cfg, jobs=JOBS)
        t_eval = time.perf_counter() - t
        cpu_eval = _cpu_s() - cpu0
        t = time.perf_counter()
        write_report(result, tmp)
        best = result.best_fusion()
        pruning = pruning_curve(ds, best, cfg)
        write_figures(result, tmp, DistanceBins().edges_m, pruning=pruning, pruning_combo=best.name)
        t_out = time.perf_counter() - t
        total = time.perf_counter() - t0

    cats = sum(int(r.n_categories.sum()) for r in result.results.values())
    print(format_report(result, with_paper=False))
    print()
    print(f"read CSV ({N_SAMPLES} rows):                       {t_read:6.2f} s")
    print(f"Table-1 evaluation, 375 networks, --jobs {JOBS}:     {t_eval:6.2f} s   (target <= {TARGET_S:.0f} s: "
          f"{'OK' if t_eval <= TARGET_S else 'MISSED'})")
    print(f"  CPU time of that evaluation (all processes):  {cpu_eval:6.2f} s  -> {cpu_eval / JOBS:.1f} s on "
          f"{JOBS} idle cores (load average at the end: {os.getloadavg()[0]:.1f}: other work shares the cores)")
    print(f"report + pruning study + figures:               {t_out:6.2f} s")
    print(f"whole b14d eval pipeline:                       {total:6.2f} s")
    print(f"categories trained in total: {cats} ({cats / 375:.0f} per network on average)")


def _cpu_s() -> float:
    """User + system CPU seconds of this process and its finished children (the pool's workers)."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


if __name__ == "__main__":
    main()
