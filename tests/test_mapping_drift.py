"""The paper's constant-curvature odometry correction (section 4.2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mapping import DriftCorrector, correct_drift


def arc_path(curvature_radpm: float, length_m: float, n: int, start: tuple[float, float, float]) -> np.ndarray:
    """Poses sampled along a constant-curvature path."""
    s = np.linspace(0.0, length_m, n)
    x0, y0, th0 = start
    th = th0 + curvature_radpm * s
    if curvature_radpm == 0.0:
        x = x0 + s * math.cos(th0)
        y = y0 + s * math.sin(th0)
    else:
        x = x0 + (np.sin(th) - math.sin(th0)) / curvature_radpm
        y = y0 - (np.cos(th) - math.cos(th0)) / curvature_radpm
    return np.stack([x, y, th], axis=1)


def test_correction_straightens_a_constant_curvature_path() -> None:
    # The paper's run: 2.25 m, 37 samples, veering right.
    veer = -0.12  # rad/m, clockwise
    path = arc_path(veer, 2.25, 37, (0.5, 1.0, 0.3))
    assert np.max(np.abs(np.diff(path[:, 2]))) > 0  # really curved
    fixed = correct_drift(path, -veer)
    assert fixed[0] == pytest.approx(path[0])
    heading = np.full(len(path), 0.3)
    assert np.allclose(fixed[:, 2], heading, atol=1e-9)
    # Positions lie on the straight line from the start along its heading, at the travelled arc length.
    along = (fixed[:, 0] - 0.5) * math.cos(0.3) + (fixed[:, 1] - 1.0) * math.sin(0.3)
    across = -(fixed[:, 0] - 0.5) * math.sin(0.3) + (fixed[:, 1] - 1.0) * math.cos(0.3)
    assert np.max(np.abs(across)) < 1e-5
    assert along[-1] == pytest.approx(2.25, abs=1e-3)
    # The uncorrected path was well off the line.
    raw_across = -(path[:, 0] - 0.5) * math.sin(0.3) + (path[:, 1] - 1.0) * math.cos(0.3)
    assert np.max(np.abs(raw_across)) > 0.25


def test_zero_curvature_is_identity_and_spin_adds_no_turn() -> None:
    rng = np.random.default_rng(2)
    poses = np.cumsum(rng.normal(0, 0.1, (20, 3)), axis=0)
    poses[:, 2] = np.remainder(poses[:, 2] + math.pi, 2 * math.pi) - math.pi
    assert np.allclose(correct_drift(poses, 0.0), poses)
    spin = np.array([[1.0, 2.0, a] for a in np.linspace(0, 3, 10)])
    assert np.allclose(correct_drift(spin, 0.5), spin)


def test_incremental_matches_batch_and_reset() -> None:
    rng = np.random.default_rng(5)
    steps = rng.normal(0, 0.05, (30, 3))
    poses = np.cumsum(steps, axis=0)
    batch = correct_drift(poses, 0.2)
    corr = DriftCorrector(0.2)
    inc = np.array([corr.correct(p) for p in poses])
    assert np.allclose(inc, batch, atol=1e-12)
    assert corr.distance_m == pytest.approx(np.hypot(*np.diff(poses[:, :2], axis=0).T).sum())
    corr.reset()
    assert corr.correct(poses[5]) == pytest.approx(tuple(poses[5]))


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="shape"):
        correct_drift(np.zeros((4, 2)), 0.1)
    with pytest.raises(ValueError, match="curvature"):
        DriftCorrector(math.nan)
