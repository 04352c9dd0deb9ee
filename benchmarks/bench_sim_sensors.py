"""Calibration of the simulated sonar against paper 000 figures 4-5, and ray-cast throughput.

Drives the simulated B14 along many random straight approaches in ``bu-lab`` the way the paper collected
its data (section 2.1): from a random pose and heading, drive straight at 0.3 m/s, take a sample every
20 cm (S4 = ring 0, S5 = ring 15), stop when a frontal IR reads above the detection threshold, note
which frontal IR (I1..I8) it was (the impact angle), then choose a new random heading.

Two reference distances per sample:

* ``true``: ground truth, the body front to the wall along the heading at the sample (``true_distance_ahead``);
* ``paper``: what the paper recorded, the encoder distance from the sample to the stop point (always
  shorter than the truth: the robot stops ~10 cm short, more at a slant; section 2.2).

Errors are reading minus reference, a missing echo counted as 6 m (the paper clips it so).
Run: ``.venv/bin/python -m benchmarks sim_sensors``.
"""

from __future__ import annotations

import itertools
import math
import time

import numpy as np

from drivers.geometry import ir_ring_index_to_frontal
from drivers.sim.geometry2d import cast_rays
from drivers.sim.robot import SimParams, SimRobot
from drivers.sim.world import load_world

IR_STOP_THRESHOLD = 150  # ~12 cm from the body head-on with the default IR model
SAMPLE_EVERY_M = 0.20
SPEED_MPS = 0.3
DT_S = 0.01
MAX_RANGE_M = 6.0
DIST_EDGES_M = (0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 2.5, 3.5)


def collect(n_approaches: int, seed: int, params: SimParams | None = None) -> dict[str, np.ndarray]:
    """Samples of (S4, S5, true distance, paper distance, impact IR number) from random approaches."""
    world = load_world("bu-lab")
    robot = SimRobot(world, params, seed=seed)
    rng = np.random.default_rng(seed + 1)
    rows: list[tuple[float, float, float, float, int]] = []
    x0, y0, x1, y1 = world.bounds()
    done = 0
    while done < n_approaches:
        # a random pose with room ahead; the L's notch is outside the area, rejected by the clearance check
        x = rng.uniform(x0 + 0.2, x1 - 0.2)
        y = rng.uniform(y0 + 0.2, y1 - 0.2)
        th = rng.uniform(-math.pi, math.pi)
        if x > 2.2 - 0.2 and y > 1.2 - 0.2:
            continue  # inside (or too near) the notch of the L
        try:
            robot.set_pose(x, y, th)
        except ValueError:
            continue
        if robot.true_distance_ahead() < 0.5:
            continue
        pending: list[tuple[float, float, float, float]] = []  # s4, s5, true_d, encoder position
        next_sample = robot.encoder_translation_m
        robot.set_axis_target(1, 0.0, 3.0)
        robot.set_axis_target(0, SPEED_MPS, 1.0)
        fired: int | None = None
        for _ in range(20000):
            if robot.encoder_translation_m >= next_sample:
                s4 = robot.fire_sonar(0)
                s5 = robot.fire_sonar(15)
                pending.append((
                    MAX_RANGE_M if s4 is None else s4,
                    MAX_RANGE_M if s5 is None else s5,
                    robot.true_distance_ahead(),
                    robot.encoder_translation_m,
                ))
                next_sample += SAMPLE_EVERY_M
            ir = robot.ir_values()
            frontal = [(int(ir[k]), ir_ring_index_to_frontal(k)) for k in range(16)]
            best = max((v, n) for v, n in frontal if n is not None)
            if best[0] >= IR_STOP_THRESHOLD or robot.bumper_panels()[0]:
                fired = best[1]
                break
            robot.step(DT_S)
        robot.set_axis_target(0, 0.0, 1.0)
        for _ in range(100):
            robot.step(DT_S)
            if robot.measured_velocity[0] == 0.0:
                break
        if fired is None:
            continue
        stop_enc = robot.encoder_translation_m
        for s4, s5, true_d, enc in pending:
            rows.append((s4, s5, true_d, stop_enc - enc, fired))
        done += 1
    a = np.asarray(rows, dtype=np.float64)
    return {"s4": a[:, 0], "s5": a[:, 1], "true": a[:, 2], "paper": a[:, 3], "ir": a[:, 4].astype(int)}


def _table(name: str, err: np.ndarray, dist: np.ndarray, ir: np.ndarray) -> None:
    print(f"  {name}: n={err.size} MAE={np.mean(np.abs(err)) * 100:.1f} cm  mean={np.mean(err) * 100:+.1f} cm  "
          f"over={np.mean(err > 0.05) * 100:.0f}%  under={np.mean(err < -0.05) * 100:.0f}%  "
          f"no-echo-like(>=+1.5 m)={np.mean(err >= 1.5) * 100:.1f}%")
    cells = []
    for lo, hi in itertools.pairwise(DIST_EDGES_M):
        m = (dist >= lo) & (dist < hi)
        if m.any():
            cells.append(f"{lo:.2f}-{hi:.2f}m:{np.mean(np.abs(err[m])) * 100:5.1f}({m.sum()})")
    print("    MAE by distance (cm, n): " + "  ".join(cells))
    cells = []
    for k in range(1, 9):
        m = ir == k
        if m.any():
            cells.append(f"I{k}:{np.mean(np.abs(err[m])) * 100:5.1f}({m.sum()})")
    print("    MAE by impact IR  (cm, n): " + "  ".join(cells))


def report(data: dict[str, np.ndarray]) -> None:
    s4, s5, ir = data["s4"], data["s5"], data["ir"]
    mn = np.minimum(s4, s5)
    for ref in ("true", "paper"):
        d = data[ref]
        print(f"reference distance: {ref}")
        for name, reading in (("S4", s4), ("S5", s5), ("min(S4,S5)", mn)):
            _table(name, reading - d, d, ir)
        frontal = (ir >= 3) & (ir <= 6)
        print(f"  min(S4,S5) frontal approaches (I3-I6): MAE={np.mean(np.abs(mn - d)[frontal]) * 100:.1f} cm "
              f"(n={frontal.sum()}); oblique (I1,I2,I7,I8): MAE={np.mean(np.abs(mn - d)[~frontal]) * 100:.1f} cm")


def throughput() -> None:
    world = load_world("bu-lab")
    robot = SimRobot(world, seed=0)
    robot.fire_sonar(0)
    robot.ir_values()
    n = 20000
    t0 = time.perf_counter()
    for i in range(n):
        robot.fire_sonar(i % 16)
    dt = time.perf_counter() - t0
    print(f"fire_sonar: {dt / n * 1e6:.1f} us per call ({robot.params.sonar.n_rays} rays, bu-lab)")
    for label, pose in (("far from walls", (1.0, 0.6, 0.0)), ("0.1 m from a wall", (0.3, 1.0, math.pi))):
        robot.set_pose(*pose)
        t0 = time.perf_counter()
        for _ in range(n // 4):
            robot.ir_values()
        dt = time.perf_counter() - t0
        print(f"ir_values (16 IR, {label}): {dt / (n // 4) * 1e6:.1f} us per call")
    robot.set_pose(*robot.world.start[:2], 0.0)
    pk = robot.packed
    m = 100000
    rng = np.random.default_rng(0)
    ox = rng.uniform(0.3, 2.0, m)
    oy = rng.uniform(0.3, 1.0, m)
    ang = rng.uniform(-math.pi, math.pi, m)
    cast_rays(ox[:10], oy[:10], ang[:10], pk.segs, pk.seg_mat, pk.cyls, pk.cyl_mat, math.inf)
    t0 = time.perf_counter()
    cast_rays(ox, oy, ang, pk.segs, pk.seg_mat, pk.cyls, pk.cyl_mat, math.inf)
    dt = time.perf_counter() - t0
    print(f"cast_rays: {m / dt / 1e6:.2f} M rays/s against {pk.n_surfaces} surfaces")
    robot.set_axis_target(0, 0.3, 1.0)
    t0 = time.perf_counter()
    steps = 0
    sim_s = 0.0
    # the sensor load of the firmware's defaults: a sonar set (2 transducers) every 30 ms, IR at 10 Hz
    next_sonar = 0.0
    next_ir = 0.0
    k = 0
    while sim_s < 60.0:
        robot.step(0.01)
        steps += 1
        sim_s += 0.01
        while next_sonar <= sim_s:
            robot.fire_sonar(k % 8)
            robot.fire_sonar(8 + k % 8)
            k += 1
            next_sonar += 0.03
        if next_ir <= sim_s:
            robot.ir_values()
            next_ir += 0.1
        if robot.collided:
            x, y, th = robot.true_pose()
            robot.set_pose(x, y, th + 2.0)
            robot.set_axis_target(0, 0.3, 1.0)
    dt = time.perf_counter() - t0
    print(f"SimRobot alone (10 ms steps, 2 sonars / 30 ms, IR 10 Hz): {sim_s / dt:.0f}x real time "
          f"({dt / steps * 1e6:.1f} us per step incl. sensors)")
    t0 = time.perf_counter()
    sim_s = 0.0
    next_sonar = 0.0
    while sim_s < 20.0:
        robot.step(0.01)
        sim_s += 0.01
        while next_sonar <= sim_s:
            for j in range(16):
                robot.fire_sonar(j)
            next_sonar += 0.03
        if robot.collided:
            x, y, th = robot.true_pose()
            robot.set_pose(x, y, th + 2.0)
            robot.set_axis_target(0, 0.3, 1.0)
    dt = time.perf_counter() - t0
    print(f"SimRobot alone, all 16 sonars every 30 ms: {sim_s / dt:.0f}x real time")


def main() -> None:
    t0 = time.perf_counter()
    data = collect(n_approaches=300, seed=1)
    print(f"collected {data['s4'].size} samples from 300 approaches in {time.perf_counter() - t0:.1f} s")
    report(data)
    throughput()


if __name__ == "__main__":
    main()
