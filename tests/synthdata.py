"""A small generator of realistic synthetic collection datasets (paper 000 section 2), for tests and benchmarks.

Each *run* ends at one flat wall, approached with a random slant; the frontal IR nearest to the wall
normal stops the robot ~10 cm from it, and snapshots were taken every 20 cm before that. The sensors
behave like the paper describes them:

- sonar: accurate along its axis when the beam meets the wall near normal incidence, but at oblique
  incidence and close to the wall it often misses the echo and overestimates (multiple reflections,
  cross-talk) — up to the 6 m clip; a slight underestimate at long range; sensors whose axis misses the
  wall see other, random obstacles;
- visual sonar: heights monotone in the distance along each image column, noisy, with floor-mark
  outliers (a column reports a much nearer "obstacle").

So fusion of sonar with visual sonar beats ``min(S4, S5)`` on this data, as in Table 1.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from b14d.artmap import tangent_correction
from b14d.dataset import Dataset, DatasetWriter, Sample

STEP_M = 0.20          # snapshot spacing along a run
STOP_PERP_M = 0.10     # perpendicular distance body -> wall when the IR fires
RING_RADIUS_M = 0.18   # sonar ring (and, roughly, body) radius
MAX_RANGE_M = 6.0
# Frontal sonar / IR bearings, S1..S8 and I1..I8 (78.75 deg left .. 78.75 deg right), radians.
FRONT_BEARINGS = np.radians(78.75 - 22.5 * np.arange(8))
# Visual sonar column bearings, V1..V8 left to right over a 48 deg field of view.
VISUAL_BEARINGS = np.radians(24.0 - 6.0 * (np.arange(8) + 0.5))
# How often the wall is met by I1..I8: most approaches are near head-on (figure 3b).
IR_WEIGHTS = np.array([0.04, 0.09, 0.15, 0.22, 0.22, 0.15, 0.09, 0.04])


def _visual_height(dist_m: np.ndarray) -> np.ndarray:
    """Monotone map of ground distance to image height in [0, 1] (far = high)."""
    return 1.0 - np.exp(-np.clip(dist_m, 0.0, None) / 1.4)


def make_samples(n: int, seed: int = 0) -> list[Sample]:
    """``n`` labelled samples from simulated runs (the last run is cut to fit), deterministic for ``seed``."""
    rng = np.random.default_rng(seed)
    samples: list[Sample] = []
    t_s = 0.0
    x, y, heading = 0.0, 0.0, 0.0
    while len(samples) < n:
        ir = int(rng.choice(8, p=IR_WEIGHTS)) + 1
        # Wall normal bearing (robot frame) near the bearing of the IR that fires.
        psi = FRONT_BEARINGS[ir - 1] + rng.uniform(-math.radians(11.25), math.radians(11.25))
        psi = float(np.clip(psi, -math.radians(80), math.radians(80)))
        cos_psi = math.cos(psi)
        stop_ahead = (STOP_PERP_M + RING_RADIUS_M) / cos_psi - RING_RADIUS_M  # body front to wall at the stop
        run_len = rng.uniform(0.3, 3.2)
        travel = np.arange(0.0, run_len, STEP_M)[::-1]  # distance still to travel at each snapshot
        heading = rng.uniform(-math.pi, math.pi)
        x, y = x + rng.uniform(-1, 1), y + rng.uniform(-1, 1)
        vis_bias = rng.normal(0.0, 0.04)  # per-run camera tilt / lighting: common to all columns
        # Sonars that miss this wall see the rest of the room: per-run distances that shrink smoothly
        # as the robot advances (not fresh noise at every snapshot).
        side_base = rng.uniform(0.6, MAX_RANGE_M, 16)
        side_rate = np.cos(np.concatenate([FRONT_BEARINGS, np.radians(-101.25 - 22.5 * np.arange(8))]))
        for trav in travel:
            if len(samples) >= n:
                break
            true_ahead = trav + stop_ahead
            perp = (true_ahead + RING_RADIUS_M) * cos_psi  # robot centre to wall, perpendicular
            odo_noise = rng.normal(0.0, 0.01 + 0.01 * trav)
            d_raw = max(trav + STOP_PERP_M + odo_noise, 0.0)
            d = float(tangent_correction(d_raw, ir))
            # --- sonar
            sonar = np.empty(16)
            incidence = np.abs(FRONT_BEARINGS - psi)
            hits = incidence < math.radians(80)
            r_true = np.where(hits, perp / np.maximum(np.cos(incidence), 1e-3) - RING_RADIUS_M, MAX_RANGE_M)
            r = r_true + rng.normal(0.0, 0.02, 8)
            r -= 0.06 * np.clip(r_true - 2.0, 0.0, None)  # slight underestimate at long range
            p_miss = 0.7 / (1.0 + np.exp(-(np.degrees(incidence) - 40.0) / 8.0))
            p_miss = np.clip(p_miss + 0.2 * (true_ahead < 0.6), 0.0, 0.9)
            miss = rng.random(8) < p_miss
            over = np.where(rng.random(8) < 0.1, MAX_RANGE_M, r + rng.uniform(0.2, 1.5, 8))
            r = np.where(miss & hits, over, r)
            advanced = run_len - trav
            others = side_base - advanced * side_rate + rng.normal(0.0, 0.03, 16)
            sonar[:8] = np.where(hits, r, others[:8])
            sonar[8:] = others[8:]
            sonar = np.clip(sonar, 0.05, MAX_RANGE_M)
            # --- visual sonar
            vis_inc = np.abs(VISUAL_BEARINGS - psi)
            vis_dist = np.where(vis_inc < math.radians(85), perp / np.maximum(np.cos(vis_inc), 1e-3), 10.0)
            v = _visual_height(vis_dist) + vis_bias + rng.normal(0.0, 0.03, 8)
            marks = rng.random(8) < 0.15
            v = np.where(marks, _visual_height(rng.uniform(0.1, 1.0, 8) * vis_dist), v)
            v = np.clip(v, 0.0, 1.0)
            samples.append(Sample(
                t_s=round(t_s, 3), x_m=round(x, 4), y_m=round(y, 4), theta_rad=round(heading, 5),
                sonar_m=tuple(round(float(s), 4) for s in sonar), vsonar=tuple(round(float(q), 4) for q in v),
                ir=ir, d_raw_m=round(d_raw, 4), d_m=round(d, 4),
            ))
            t_s += 0.5
            x += STEP_M * math.cos(heading)
            y += STEP_M * math.sin(heading)
        t_s += 5.0
    return samples


def make_dataset(n: int, seed: int = 0) -> Dataset:
    """``make_samples`` stacked into a :class:`Dataset`."""
    return Dataset.from_samples(make_samples(n, seed))


def write_csv(path: str | Path, n: int, seed: int = 0) -> Path:
    """Write ``n`` synthetic samples to a dataset CSV and return its path."""
    p = Path(path)
    with DatasetWriter(p) as writer:
        writer.append_run(make_samples(n, seed))
    return p
