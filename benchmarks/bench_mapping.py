"""Mapping benchmarks: ``integrate`` speed (numba kernels vs the numpy reference) and map quality.

Run: ``.venv/bin/python -m benchmarks mapping``.

* **integrate**: one 16-reading ring on a 400 x 400 grid at 5 cm (target <= 0.3 ms), for three kinds of
  ring: sonar-like readings in the paper's training room (``bu-lab``, some no-echo readings at 6 m), uniform
  random ranges 0.3-6.5 m, and the worst case of all 16 at the 6 m maximum. "before" is the straightforward
  numpy version (:func:`mapping.sensor_models.paint_gaussian_numpy`, bounded to each beam's square).
* **quality**: the paper's run (2.25 m straight across ``bu-lab``, 37 rings) with two synthetic sensors —
  a sonar-like cone echo (nearest return over the cone; smooth walls return only near normal incidence)
  and an ideal range along each beam's axis (a stand-in for good fused sensors) — scored against the
  world's walls with :func:`mapping.map_quality`. The real raw-vs-fused table needs the simulator's sonar
  and the trained ARTMAP voters and is made elsewhere.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from drivers.geometry import B14_RING_RADIUS_M, ring_bearings_rad
from drivers.sim.world import load_world
from mapping import GaussianSensorModel, LogOddsSensorModel, OccupancyGrid, map_quality
from mapping.sensor_models import paint_gaussian_numpy

SMOOTH_CRITICAL_RAD = math.radians(15.0)
MAX_RANGE_M = 6.0


def cast(segs: npt.NDArray[np.float64], sx: float, sy: float, ang: float) -> tuple[float, int, float]:
    """Distance along a ray to the nearest segment, its index and the incidence angle (inf, -1, 0 if none)."""
    dx, dy = math.cos(ang), math.sin(ang)
    ax, ay = segs[:, 0], segs[:, 1]
    ex, ey = segs[:, 2] - ax, segs[:, 3] - ay
    den = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((ax - sx) * ey - (ay - sy) * ex) / den
        u = ((ax - sx) * dy - (ay - sy) * dx) / den
    ok = (np.abs(den) > 1e-12) & (t > 1e-9) & (u >= 0) & (u <= 1)
    if not ok.any():
        return math.inf, -1, 0.0
    k = int(np.argmin(np.where(ok, t, np.inf)))
    seg_len = math.hypot(ex[k], ey[k])
    cos_inc = abs(dx * ey[k] - dy * ex[k]) / seg_len  # |sin| of ray-to-wall angle = cos of incidence
    return float(t[k]), k, math.acos(min(1.0, cos_inc))


def ring_readings(
    segs: npt.NDArray[np.float64], smooth: npt.NDArray[np.bool_], pose: tuple[float, float, float],
    bearings: npt.NDArray[np.float64], *, sonar: bool, half_width_rad: float = math.radians(12.5),
) -> npt.NDArray[np.float64]:
    """16 synthetic readings: sonar-like cone echoes or ideal axis ranges."""
    x, y, th = pose
    out = np.empty(len(bearings))
    for i, b in enumerate(bearings):
        ang = th + b
        sx, sy = x + B14_RING_RADIUS_M * math.cos(ang), y + B14_RING_RADIUS_M * math.sin(ang)
        if not sonar:
            out[i] = min(MAX_RANGE_M, cast(segs, sx, sy, ang)[0])
            continue
        best = MAX_RANGE_M
        for off in np.linspace(-half_width_rad, half_width_rad, 9):
            d, hit_k, inc = cast(segs, sx, sy, ang + off)
            if hit_k >= 0 and smooth[hit_k] and inc > SMOOTH_CRITICAL_RAD:
                continue  # specular: the echo misses the transducer
            best = min(best, d)
        out[i] = best
    return out


def time_calls(fn: Callable[[int], None], n: int) -> tuple[float, float, float]:
    """Median, 95th percentile and minimum of ``n`` calls, milliseconds."""
    fn(0)
    samples = []
    for i in range(n):
        t0 = time.perf_counter()
        fn(i)
        samples.append((time.perf_counter() - t0) * 1e3)
    samples.sort()
    return statistics.median(samples), samples[int(0.95 * (n - 1))], samples[0]


def bench_integrate() -> None:
    world = load_world("bu-lab")
    segs, mats = world.segment_array()
    smooth = mats == 0
    bearings = ring_bearings_rad()
    rng = np.random.default_rng(1)
    poses = [(rng.uniform(0.4, 1.8), rng.uniform(0.4, 1.6), rng.uniform(-math.pi, math.pi)) for _ in range(40)]
    rings = {
        "bu-lab sonar": [ring_readings(segs, smooth, p, bearings, sonar=True) for p in poses],
        "uniform 0.3-6.5 m": [rng.uniform(0.3, 6.5, 16) for _ in poses],
        "all 16 at max (6 m)": [np.full(16, MAX_RANGE_M) for _ in poses],
    }
    t0 = time.perf_counter()
    OccupancyGrid(1.0, 1.0, 0.05).integrate((0.5, 0.5, 0.0), [0.3], [0.0])
    print(f"first integrate in this process (numba cache load or compile): {(time.perf_counter() - t0) * 1e3:.0f} ms")
    print("integrate, one 16-reading ring, 400 x 400 grid at 5 cm (ms: median / p95 / min)")
    print(f"  {'ring':22s} {'numpy before':>24s} {'numba gaussian':>24s} {'numba log-odds':>24s}  speed-up")
    gauss = GaussianSensorModel()
    for name, ring_list in rings.items():
        ref_v = np.zeros((400, 400), np.float32)
        ref_o = np.zeros((400, 400), np.bool_)
        grid_g = OccupancyGrid(20.0, 20.0, 0.05, origin_m=(-8.0, -9.0), model=gauss)
        grid_l = OccupancyGrid(20.0, 20.0, 0.05, origin_m=(-8.0, -9.0), model=LogOddsSensorModel())

        def numpy_ring(i: int, ring_list: list[npt.NDArray[np.float64]] = ring_list,
                       ref_v: npt.NDArray[np.float32] = ref_v, ref_o: npt.NDArray[np.bool_] = ref_o) -> None:
            k = i % len(poses)
            paint_gaussian_numpy(ref_v, ref_o, (-8.0, -9.0), 0.05, pose=poses[k], ranges_m=ring_list[k],
                                 bearings_rad=bearings, ring_radius_m=B14_RING_RADIUS_M, max_range_m=MAX_RANGE_M,
                                 model=gauss)

        def numba_ring(grid: OccupancyGrid, ring_list: list[npt.NDArray[np.float64]]) -> Callable[[int], None]:
            def call(i: int) -> None:
                k = i % len(poses)
                grid.integrate(poses[k], ring_list[k], bearings, B14_RING_RADIUS_M)
            return call

        figures = [time_calls(numpy_ring, 40), time_calls(numba_ring(grid_g, ring_list), 400),
                   time_calls(numba_ring(grid_l, ring_list), 400)]
        cells = "  ".join(f"{m:7.3f} / {p:6.3f} / {lo:6.3f}" for m, p, lo in figures)
        print(f"  {name:22s} {cells}  x{figures[0][0] / figures[1][0]:.0f}")
    print("  target: <= 0.3 ms per ring")


def bench_quality() -> None:
    world = load_world("bu-lab")
    segs, mats = world.segment_array()
    smooth = mats == 0
    bearings = ring_bearings_rad()
    path = [(0.6 + 2.25 * k / 36, 0.6, 0.0) for k in range(37)]
    print("\nmap quality, the paper's run (2.25 m straight across bu-lab, 37 rings), 5 cm grid, tolerance 1 cell, "
          "free cells right only inside the room")
    for sensor in ("sonar-like cone echo", "ideal axis range"):
        readings = [ring_readings(segs, smooth, p, bearings, sonar=sensor.startswith("sonar")) for p in path]
        for model in (GaussianSensorModel(), LogOddsSensorModel()):
            grid = OccupancyGrid(4.5, 3.0, 0.05, origin_m=(-0.5, -0.5), model=model)
            for pose, ranges in zip(path, readings, strict=True):
                grid.integrate(pose, ranges, bearings, B14_RING_RADIUS_M)
            q = map_quality(grid, segs, free_space_seed_m=(0.6, 0.6))
            print(f"  {sensor:22s} {type(model).__name__:20s} {q.as_row()}")


def main() -> None:
    bench_integrate()
    bench_quality()


if __name__ == "__main__":
    main()
