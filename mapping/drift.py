"""Constant-curvature odometry correction (paper 000 section 4.2).

The paper's robot, told to drive straight, veered slightly to the right on an uneven floor, bending the
maps; the fix was "a turn added to the robot's path, proportional to distance traveled". Here that turn is
``curvature_radpm`` radians per metre of travel (counter-clockwise positive, so a path that veers right is
straightened with a positive curvature). The path is rebuilt step by step: each step keeps its length and its
direction relative to the robot, but the heading gains ``curvature · step`` (half of it applied before the
step, half after, so a sampled constant-curvature path is straightened up to the chord/arc difference,
``O((κ · step)²)``). Distance travelled is the length of the steps, forward or backward; turning on the spot
adds nothing. The first pose is the anchor and is returned unchanged.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt


def _wrap(angle_rad: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    wrapped = np.remainder(angle_rad + math.pi, 2.0 * math.pi) - math.pi
    return np.where(wrapped == -math.pi, math.pi, wrapped)


def _wrap1(angle_rad: float) -> float:
    wrapped = math.remainder(angle_rad, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def correct_drift(poses: npt.ArrayLike, curvature_radpm: float) -> npt.NDArray[np.float64]:
    """The pose sequence ``(N, 3)`` of ``x_m, y_m, theta_rad`` with the turn added; headings in (-pi, pi].

    Raises:
        ValueError: poses not of shape ``(N, 3)`` or not finite, or a non-finite curvature.
    """
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"correct_drift: poses must have shape (N, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("correct_drift: poses must be finite")
    if not math.isfinite(curvature_radpm):
        raise ValueError(f"correct_drift: curvature_radpm must be finite, got {curvature_radpm!r}")
    if len(p) == 0:
        return p.copy()
    dxy = np.diff(p[:, :2], axis=0)
    step = np.hypot(dxy[:, 0], dxy[:, 1])
    travelled = np.concatenate([[0.0], np.cumsum(step)])
    # Step k is rotated by the turn accumulated before it plus half its own.
    rot = curvature_radpm * (travelled[:-1] + 0.5 * step)
    c, s = np.cos(rot), np.sin(rot)
    moved = np.stack([c * dxy[:, 0] - s * dxy[:, 1], s * dxy[:, 0] + c * dxy[:, 1]], axis=1)
    out = np.empty_like(p)
    out[0] = p[0]
    out[1:, :2] = p[0, :2] + np.cumsum(moved, axis=0)
    out[:, 2] = _wrap(p[:, 2] + curvature_radpm * travelled)
    return out


class DriftCorrector:
    """Incremental :func:`correct_drift`: feed raw poses one at a time, get corrected ones back."""

    def __init__(self, curvature_radpm: float) -> None:
        if not math.isfinite(curvature_radpm):
            raise ValueError(f"DriftCorrector: curvature_radpm must be finite, got {curvature_radpm!r}")
        self._k = float(curvature_radpm)
        self._raw: tuple[float, float, float] | None = None
        self._out = (0.0, 0.0, 0.0)
        self._travelled = 0.0

    @property
    def curvature_radpm(self) -> float:
        return self._k

    @property
    def distance_m(self) -> float:
        """Distance travelled since the anchor (the first pose after construction or :meth:`reset`)."""
        return self._travelled

    def reset(self) -> None:
        """Forget the path: the next pose becomes the new anchor."""
        self._raw = None
        self._travelled = 0.0

    def correct(self, pose: tuple[float, float, float] | npt.ArrayLike) -> tuple[float, float, float]:
        """The corrected ``(x_m, y_m, theta_rad)`` of the next raw odometry pose."""
        x, y, theta = (float(v) for v in np.asarray(pose, dtype=np.float64).reshape(3))
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(theta)):
            raise ValueError(f"DriftCorrector.correct: pose must be finite, got {pose!r}")
        if self._raw is None:
            self._raw = (x, y, theta)
            self._out = (x, y, _wrap1(theta))
            return self._out
        x0, y0, _ = self._raw
        dx, dy = x - x0, y - y0
        step = math.hypot(dx, dy)
        rot = self._k * (self._travelled + 0.5 * step)
        c, s = math.cos(rot), math.sin(rot)
        ax, ay, _ = self._out
        self._travelled += step
        self._raw = (x, y, theta)
        self._out = (ax + c * dx - s * dy, ay + s * dx + c * dy, _wrap1(theta + self._k * self._travelled))
        return self._out
