"""Standalone collection speed (issue 6 item 5): ``b14d collect --samples 10000`` in bu-lab, target <= 5 min wall.

Runs :func:`b14d.commands.collect.collect_standalone` in this process exactly as the CLI does (lock-step
``speed=max``, the daemon with the base driver on ``sim://``, on-demand simulated camera + visual sonar,
durable per-run appends to a CSV in a temporary directory) and prints samples/min, wall and CPU time,
simulated time and the real-time factor. CPU time is what a machine shared with other jobs cannot spoil.

Environment: ``B14D_BENCH_COLLECT_SAMPLES`` (default 10000); ``B14D_BENCH_COLLECT_PROFILE=1`` adds a cProfile
of the run (top functions by internal time).
"""

from __future__ import annotations

import cProfile
import io
import os
import pstats
import tempfile
import time
from pathlib import Path

from b14d.commands.collect import StandaloneResult, collect_standalone
from b14d.dataset import validate
from drivers.sim import lockstep

TARGET_WALL_S = 300.0


def _collect(out: Path, samples: int) -> tuple[StandaloneResult, float]:
    sim_end = [0.0]

    def observe(daemon: object, value: object) -> None:
        sim_end[0] = getattr(value, "stamp_s", sim_end[0])

    result = lockstep.run(collect_standalone(out, samples, observer=observe, install_signals=False))
    return result, sim_end[0]


def main() -> None:
    samples = int(os.environ.get("B14D_BENCH_COLLECT_SAMPLES", "10000"))
    profile = os.environ.get("B14D_BENCH_COLLECT_PROFILE") == "1"
    with tempfile.TemporaryDirectory(prefix="bench-collect-") as tmp:
        out = Path(tmp) / "bench.csv"
        prof = cProfile.Profile() if profile else None
        wall0, cpu0 = time.perf_counter(), time.process_time()
        if prof is not None:
            prof.enable()
        result, sim_s = _collect(out, samples)
        if prof is not None:
            prof.disable()
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        problems = validate(out)
    sink = result.sink
    n = sink.rows_written
    print(f"collect bu-lab: {n} samples, {result.runs} runs, {result.renders} camera renders")
    print(f"  wall {wall:.1f} s ({n / wall * 60:.0f} samples/min), CPU {cpu:.1f} s ({n / max(cpu, 1e-9) * 60:.0f} "
          f"samples/CPU-min)")
    print(f"  simulated {sim_s:.0f} s: {sim_s / wall:.0f}x real time per wall s, {sim_s / max(cpu, 1e-9):.0f}x per "
          f"CPU s; {sim_s / max(n, 1):.2f} simulated s per sample")
    print(f"  discards: {dict(sorted(sink.discards.items()))}")
    verdict = "OK" if wall <= TARGET_WALL_S * samples / 10000 else "TOO SLOW"
    print(f"  target <= {TARGET_WALL_S * samples / 10000:.0f} s wall for {samples}: {verdict}; file valid: "
          f"{not problems}")
    if prof is not None:
        buf = io.StringIO()
        pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(25)
        print(buf.getvalue())


if __name__ == "__main__":
    main()
