"""Range-task helpers of paper 000: distance bins, input scaling, the IR tangent correction.

- Bins (section 2.2): ``n_bins`` classes whose widths grow like √distance, edges ``e_i = D_max·(i/n)²``,
  i = 0…n (default 20 bins up to D_max = 3.25 m: the first bin is 8 mm wide, the last 32 cm).
- Sonar scaling (section 1.3): ranges clipped at 6 m (no echo = 6 m) and divided by 6, so inputs are in
  [0, 1]; visual sonar heights are already in [0, 1].
- Tangent correction (section 5.1): the robot stops when the IR nearest the wall fires, ~10 cm from it;
  the distance still to go along the heading grows with the impact angle φ (the bearing of that IR):
  ``d = d_raw + c·tan|φ|``. Geometry of the B14 (body radius r = 0.178 m, stop at p ≈ 0.1 m from the wall)
  gives a remaining distance of ``(r + p)/cos φ − r`` ≈ 0.10 m at I4/I5 and 1.25 m at I1/I8 (the paper's
  "10 cm … 120 cm"); matching the tangent law at I1/I8 gives c ≈ 0.23 m for the paper's robot. The default
  is ``drivers.geometry.TANGENT_C_M`` (0.13 m), the value the collector labels with, fitted against the
  simulator's ground truth, so the dataset's ``d_m`` and these helpers agree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from drivers.geometry import SONAR_MAX_RANGE_M, TANGENT_C_M, frontal_ir_bearing_rad

# One coefficient for the collector's labels and these helpers (drivers.geometry.TANGENT_C_M).
DEFAULT_TANGENT_C_M = TANGENT_C_M

_TAN_BY_IR = np.array([abs(math.tan(frontal_ir_bearing_rad(n))) for n in range(1, 9)])


@dataclass(frozen=True)
class DistanceBins:
    """Square-law distance bins: ``edges_m[i] = d_max_m·(i/n_bins)²``; centres are the bin midpoints."""

    d_max_m: float = 3.25
    n_bins: int = 20
    edges_m: npt.NDArray[np.float64] = field(init=False, repr=False, compare=False)
    centres_m: npt.NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.d_max_m) and self.d_max_m > 0):
            raise ValueError(f"d_max_m must be a positive distance, got {self.d_max_m}")
        if int(self.n_bins) != self.n_bins or self.n_bins < 1:
            raise ValueError(f"n_bins must be a positive integer, got {self.n_bins}")
        edges = self.d_max_m * (np.arange(self.n_bins + 1) / self.n_bins) ** 2
        edges.flags.writeable = False
        centres = 0.5 * (edges[:-1] + edges[1:])
        centres.flags.writeable = False
        object.__setattr__(self, "edges_m", edges)
        object.__setattr__(self, "centres_m", centres)

    def bin_index(self, d_m: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """Bin of each distance: i with ``edges_m[i] <= d < edges_m[i+1]``.

        Distances beyond ``d_max_m`` go to the last bin; negative distances raise ``ValueError``, as do NaNs.
        """
        d = np.asarray(d_m, dtype=np.float64)
        if np.isnan(d).any():
            raise ValueError("distance contains NaN")
        if (d < 0).any():
            raise ValueError(f"distances must be >= 0 m, found {float(d.min())}")
        idx = np.searchsorted(self.edges_m, d, side="right") - 1
        return np.clip(idx, 0, self.n_bins - 1).astype(np.int64)


def scale_sonar(ranges_m: npt.ArrayLike, max_m: float = SONAR_MAX_RANGE_M) -> npt.NDArray[np.float64]:
    """Sonar ranges (m) to network inputs in [0, 1]: clip at ``max_m`` (+inf = no echo → 1) and divide.

    Raises ``ValueError`` on NaN or negative ranges.
    """
    if not (math.isfinite(max_m) and max_m > 0):
        raise ValueError(f"max_m must be a positive distance, got {max_m}")
    r = np.asarray(ranges_m, dtype=np.float64)
    if np.isnan(r).any():
        raise ValueError("sonar ranges contain NaN (missing readings must be filled before scaling)")
    if (r < 0).any():
        raise ValueError(f"sonar ranges must be >= 0 m, found {float(r.min())}")
    return np.asarray(np.minimum(r, max_m) / max_m, dtype=np.float64)


def tangent_correction(
    d_raw_m: npt.ArrayLike, ir_number: npt.ArrayLike, c_m: float = DEFAULT_TANGENT_C_M
) -> npt.NDArray[np.float64]:
    """``d_raw_m + c_m·tan|φ|`` with φ the bearing of frontal IR ``ir_number`` (1…8, I1 leftmost).

    Works element-wise on arrays (broadcast); raises ``ValueError`` on an IR number outside 1…8.
    """
    d = np.asarray(d_raw_m, dtype=np.float64)
    ir = np.asarray(ir_number)
    if ir.dtype.kind == "f":
        if not np.all(np.isfinite(ir) & (ir == np.round(ir))):
            raise ValueError("ir_number must hold whole numbers 1..8")
        ir = ir.astype(np.int64)
    if ir.dtype.kind not in "iu":
        raise ValueError(f"ir_number must be integers 1..8, got dtype {ir.dtype}")
    if ((ir < 1) | (ir > 8)).any():
        raise ValueError(f"frontal IR number must be 1..8, found {int(ir[(ir < 1) | (ir > 8)].flat[0])}")
    if not math.isfinite(c_m):
        raise ValueError(f"c_m must be finite, got {c_m}")
    return np.asarray(d + c_m * _TAN_BY_IR[ir - 1], dtype=np.float64)
