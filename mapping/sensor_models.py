"""Range-sensor models that paint one reading into an occupancy grid.

Two models, both frozen dataclasses validated on construction (``ValueError`` naming the bad field):

* :class:`GaussianSensorModel` — paper 000 section 4.1 / figure 8. Three Gaussians per reading: a wide
  *negative* one centred on the sensor for the free space out to the reading, and two narrow *positive* ones
  (along the beam in metres, across it in radians; their product) for the obstacle at the reading. Additive,
  the cell value saturating at ±1.
* :class:`LogOddsSensorModel` — OctoMap's clamped log-odds update (conventions.md): ``l ← clamp(l + l_z)``
  with ``l_z = logit(p_hit)`` for the arc at the reading and ``logit(p_miss)`` for the free cone before it.
  The grid keeps ``l`` internally and exposes ``v = tanh(l / 2) = 2p − 1``, the same [-1, 1] convention.

Geometry shared by both (the *beam*): a sector with its apex at the sensor, centred on the sensor's bearing,
half-angle ``beam_half_width_rad``. A cell belongs to the beam when its **centre** lies in the sector. For a
reading ``r`` below the grid's maximum range:

* free region: ``d < r − t`` (``d`` = distance of the cell centre from the sensor, ``t`` the obstacle
  half-thickness of the model), so free space never overwrites the obstacle at the reading;
* obstacle region: ``|d − r| ≤ t``;
* beyond ``r + t``: untouched (stays unknown).

A reading at or beyond the maximum range (no echo) paints free space over the whole beam out to the maximum
range and no obstacle. A reading that is NaN or ``≤ 0`` is skipped. Within one reading each cell is updated at
most once; the log-odds model goes further and updates each cell at most once per *ring* (OctoMap's rule),
occupied winning over free.

:func:`paint_gaussian_numpy` is a straightforward numpy version of the Gaussian model, kept as the
reference the numba kernel is tested and benchmarked against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
import numpy.typing as npt


def _check_positive(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{type(obj).__name__}.{name} must be a finite number > 0, got {value!r}")


@dataclass(frozen=True, slots=True)
class GaussianSensorModel:
    """The paper's Gaussian sensor model (section 4.1, figure 8).

    Per cell of the beam, with ``d`` its distance from the sensor and ``phi`` its angle off the beam axis:

    * free region: ``Δ = −free_amplitude · exp(−½ (d / σ_f)² − ½ (phi / free_angular_sigma_rad)²)`` with
      ``σ_f = free_radial_sigma_frac · L`` where ``L`` is the length of the free stretch (the reading, or the
      maximum range for a no-echo reading) — "wide and centred on the robot", scaled with the reading so a far
      reading still clears its whole beam;
    * obstacle region: ``Δ = occupied_amplitude · exp(−½ ((d − r) / σ_r)² − ½ (phi / occupied_angular_sigma_rad)²)``.

    ``σ_r`` is ``max(occupied_radial_sigma_m, resolution / 2)`` so the obstacle stays visible on coarse grids;
    the obstacle half-thickness is ``t = cutoff_sigmas · σ_r``. Cell values become ``clip(v + Δ, −1, 1)``.
    """

    # 15°, a Polaroid transducer's main lobe. The 16 beams sit 22.5° apart on an 18 cm ring, so cones of
    # ±11.25° would leave a 7 cm sliver dead ahead (between the two front sensors) that is never painted
    # while the robot drives straight; at ±15° the neighbouring cones close it about 0.5 m out.
    beam_half_width_rad: float = 0.2618
    free_amplitude: float = 0.3
    free_radial_sigma_frac: float = 0.75
    free_angular_sigma_rad: float = 0.2
    occupied_amplitude: float = 0.6
    occupied_radial_sigma_m: float = 0.05
    occupied_angular_sigma_rad: float = 0.12
    cutoff_sigmas: float = 2.0

    def __post_init__(self) -> None:
        _check_positive(self, *(f.name for f in fields(self)))
        if self.beam_half_width_rad >= math.pi / 2:
            raise ValueError(
                f"GaussianSensorModel.beam_half_width_rad must be < pi/2, got {self.beam_half_width_rad!r}"
            )
        for name in ("free_amplitude", "occupied_amplitude"):
            if getattr(self, name) > 1.0:
                raise ValueError(f"GaussianSensorModel.{name} must be <= 1, got {getattr(self, name)!r}")

    def radial_sigma_m(self, resolution_m: float) -> float:
        """The obstacle's radial sigma actually used on a grid of this resolution."""
        return max(self.occupied_radial_sigma_m, 0.5 * resolution_m)

    def half_thickness_m(self, resolution_m: float) -> float:
        """Half the radial thickness of the obstacle region, metres."""
        return self.cutoff_sigmas * self.radial_sigma_m(resolution_m)


def _logit(p: float) -> float:
    return math.log(p / (1.0 - p))


@dataclass(frozen=True, slots=True)
class LogOddsSensorModel:
    """OctoMap-style clamped log-odds update over the same beam geometry.

    The obstacle region is the arc ``|d − r| ≤ t`` with ``t = max(hit_half_thickness_m, 0.71 · resolution)``
    (so the arc is at least one cell thick on any grid). Defaults are OctoMap's: ``p_hit`` 0.7 (+0.847),
    ``p_miss`` 0.4 (−0.405), clamp ``p`` in [0.1192, 0.971] (``l`` in [−2.0, 3.5]).
    """

    p_hit: float = 0.7
    p_miss: float = 0.4
    p_min: float = 0.1192
    p_max: float = 0.971
    beam_half_width_rad: float = 0.2618  # as GaussianSensorModel's
    hit_half_thickness_m: float = 0.05

    def __post_init__(self) -> None:
        for name in ("p_hit", "p_miss", "p_min", "p_max"):
            value = getattr(self, name)
            if not (0.0 < value < 1.0):
                raise ValueError(f"LogOddsSensorModel.{name} must be in (0, 1), got {value!r}")
        if not self.p_hit > 0.5 > self.p_miss:
            raise ValueError(f"LogOddsSensorModel needs p_hit > 0.5 > p_miss, got {self.p_hit!r}, {self.p_miss!r}")
        if not self.p_min < 0.5 < self.p_max:
            raise ValueError(f"LogOddsSensorModel needs p_min < 0.5 < p_max, got {self.p_min!r}, {self.p_max!r}")
        _check_positive(self, "beam_half_width_rad")
        if self.beam_half_width_rad >= math.pi / 2:
            raise ValueError(f"LogOddsSensorModel.beam_half_width_rad must be < pi/2, got {self.beam_half_width_rad!r}")
        if not (math.isfinite(self.hit_half_thickness_m) and self.hit_half_thickness_m >= 0.0):
            raise ValueError(f"LogOddsSensorModel.hit_half_thickness_m must be >= 0, got {self.hit_half_thickness_m!r}")

    @property
    def l_hit(self) -> float:
        return _logit(self.p_hit)

    @property
    def l_miss(self) -> float:
        return _logit(self.p_miss)

    @property
    def l_min(self) -> float:
        return _logit(self.p_min)

    @property
    def l_max(self) -> float:
        return _logit(self.p_max)

    def half_thickness_m(self, resolution_m: float) -> float:
        """Half the radial thickness of the obstacle arc, metres."""
        return max(self.hit_half_thickness_m, 0.71 * resolution_m)


SensorModel = GaussianSensorModel | LogOddsSensorModel


def paint_gaussian_numpy(
    values: npt.NDArray[np.float32],
    observed: npt.NDArray[np.bool_],
    origin_m: tuple[float, float],
    resolution_m: float,
    *,
    pose: tuple[float, float, float],
    ranges_m: npt.NDArray[np.float64],
    bearings_rad: npt.NDArray[np.float64],
    ring_radius_m: float,
    max_range_m: float,
    model: GaussianSensorModel,
) -> None:
    """Reference: the Gaussian model in plain numpy, one reading at a time, each on its beam's bounding square.

    Same contract as the numba kernel behind :meth:`mapping.OccupancyGrid.integrate` (exact ``exp``/``atan2``
    where the kernel evaluates fitted polynomials), in place; the benchmark's "before" figure.
    """
    rows, cols = values.shape
    ox, oy = origin_m
    sigma_r = model.radial_sigma_m(resolution_m)
    thick = model.half_thickness_m(resolution_m)
    cos_hw = math.cos(model.beam_half_width_rad)
    x, y, theta = pose
    for r, b in zip(ranges_m, bearings_rad, strict=True):
        if not r > 0.0:
            continue
        ang = theta + b
        ux, uy = math.cos(ang), math.sin(ang)
        sx, sy = x + ring_radius_m * ux, y + ring_radius_m * uy
        hit = r < max_range_m
        outer = r + thick if hit else max_range_m
        free_end = r - thick if hit else max_range_m
        free_len = r if hit else max_range_m
        # Work on the square around the sensor that holds the beam.
        c0 = max(0, math.floor((sx - outer - ox) / resolution_m))
        c1 = min(cols, math.ceil((sx + outer - ox) / resolution_m) + 1)
        r0 = max(0, math.floor((sy - outer - oy) / resolution_m))
        r1 = min(rows, math.ceil((sy + outer - oy) / resolution_m) + 1)
        if c0 >= c1 or r0 >= r1:
            continue
        gx, gy = np.meshgrid(
            ox + (np.arange(c0, c1) + 0.5) * resolution_m - sx, oy + (np.arange(r0, r1) + 0.5) * resolution_m - sy
        )
        along = gx * ux + gy * uy
        across = ux * gy - uy * gx
        d = np.hypot(gx, gy)
        in_beam = (along >= d * cos_hw) & (d <= outer)
        phi = np.arctan2(across, along)
        sigma_f = model.free_radial_sigma_frac * free_len
        free = in_beam & (d < free_end)
        occ = in_beam & ~free & hit
        delta = np.zeros_like(d)
        delta[free] = -model.free_amplitude * np.exp(
            -0.5 * (d[free] / sigma_f) ** 2 - 0.5 * (phi[free] / model.free_angular_sigma_rad) ** 2
        )
        delta[occ] = model.occupied_amplitude * np.exp(
            -0.5 * ((d[occ] - r) / sigma_r) ** 2 - 0.5 * (phi[occ] / model.occupied_angular_sigma_rad) ** 2
        )
        touched = free | occ
        sub_v = values[r0:r1, c0:c1]
        sub_v[touched] = np.clip(sub_v[touched] + delta[touched], -1.0, 1.0)
        observed[r0:r1, c0:c1] |= touched
