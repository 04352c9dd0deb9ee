"""Simulated ultrasonic range finders with the failure modes of paper 000 (sections 2, 3.4, 3.5, 4.3).

One firing of one sonar (:func:`fire`) samples the beam cone with ``n_rays`` rays and, for each ray,
forms up to three echo candidates; the sonar reports the *first* candidate that rises above the detection
threshold (a Polaroid-style receiver stops at the first echo), then range noise, the minimum range and
crosstalk are applied.

* **Direct echo** from the first surface hit at incidence ``a`` (0 = head-on), strength
  ``beam(d)^2 * ((1 - diffuse) exp(-(2a)^2 / 2 s_spec^2) + diffuse * cos a) * exp(-atten * 2 r)``.
  ``beam(d)`` is a gaussian lobe (``beam_sigma_rad``) over the ray's offset ``d`` from the axis, squared
  for emission and reception; ``2a`` is the angle between the mirror direction and the way back.
  Smooth walls have ``diffuse`` ~0: a ray meets them near-normal only while the wall normal lies inside
  the cone, so beyond a critical incidence (~15-20 deg: the +-12.5 deg cone plus the mirror lobe) the
  direct echo misses the transducer.
  Styrofoam is mostly diffuse (Lambertian ``cos a``), so it returns at most angles (section 3.4).
* **Two-bounce echoes**: the specularly reflected part of the ray travels on to a second surface.
  (a) What that surface sends straight back retraces the path, is mirrored again by the first surface
  and heard at range ``d1 + d2`` -- a large overestimate (``bounce_loss`` applies twice).
  (b) What it sends directly toward the transducer (specular lobe around its mirror direction, or
  diffuse), arriving inside the receiving lobe, is heard at ``(d1 + d2 + d3) / 2`` -- an overestimate,
  except in a concave corner, where the two bounces send the ray straight back (corner reflector: a
  strong, nearly true return). The way back must be clear of obstacles. Bounced paths are never
  shorter than the direct one, so a ray whose direct echo is heard skips them (exact, and the common
  case).
* **Detection** is stochastic near the threshold: probability ramps linearly from 0 at
  ``threshold_lo`` to 1 at ``threshold_hi``.
* **Minimum range**: an echo earlier than ``min_range_m`` arrives while the transducer still rings; the
  receiver hears the next multiple (robot-wall-robot-wall) echo instead: ``k * r``, the smallest multiple
  above ``min_range_m`` -- another overestimate, near walls.
* **Crosstalk**: with probability ``crosstalk_p`` the receiver hears another sonar's ping first, a reading
  uniformly shorter than its own (or below half the max range when it heard nothing).
* **Noise**: gaussian, ``sigma = noise_abs_m + noise_rel * r``. Beyond ``max_range_m``: no echo (None).

Calibration (``.venv/bin/python -m benchmarks sim_sensors``, seed 1): 300 straight approaches in
``bu-lab`` collected as in paper 000 section 2.1 -- random pose and heading, 0.3 m/s, S4 (ring 0) and S5
(ring 15) sampled every 20 cm, stop when a frontal IR reads >= 150 (~12 cm), the IR that fired gives the
impact angle I1..I8; 1577 samples. Error = reading - reference, no echo counted as 6 m (the paper clips
so). Two references: ``paper`` = the encoder distance from the sample to the stop point, what the paper
recorded (section 2.2: shorter than the truth, more so at a slant); ``true`` = ground truth from the
body front to the wall along the heading. Defaults as in :class:`SonarModel` (cone +-12.5 deg, 9 rays,
beam lobe sigma 15 deg, mirror lobe sigma 8 deg, diffuse 0.06 smooth / 0.75 styrofoam, bounce loss 0.6,
attenuation 0.08 /m, threshold 0.10..0.25, min range 0.15 m, noise 1 cm + 1 %, crosstalk 3 %)::

    reference "paper"      MAE     mean    over(>+5cm) under(<-5cm)  readings >= +1.5 m
    S4                     68.6 cm +63.7   77 %        8 %           9.6 %
    S5                     77.3 cm +69.9   71 %        13 %          11.4 %
    min(S4,S5)             18.3 cm  +6.8   52 %        20 %          0.4 %
      by distance (m)      0-.25: 24.1  .25-.5: 14.7  .5-1: 14.2  1-1.5: 16.0  1.5-2: 25.4  2-2.5: 53.9  2.5-3.5: 55.5
      by impact IR         I1 49.6  I2 24.1  I3 20.8  I4 11.2  I5 9.9  I6 28.5  I7 20.6  I8 35.8
      frontal I3-I6 15.9 cm, oblique I1/I2/I7/I8 25.5 cm
    S4 by distance (m)     0-.25: 88.7  .25-.5: 73.2  .5-1: 70.1  1-1.5: 48.4  1.5-2: 38.2  2-2.5: 66.8
    reference "true"
    S4 / S5                59.1 / 74.1 cm (mean +43.0 / +49.3)
    min(S4,S5)             23.9 cm, mean -13.9 cm, over 8 %, under 55 %; frontal 16.7, oblique 46.0 cm

So, as in paper 000 figures 4-5: single raw sonars are very noisy and mostly overestimate (misses and
multi-bounce paths), worst near walls and at slants; min(S4,S5) removes most overestimates, is best in
the middle range and worse near walls, at oblique impact angles and again beyond 2 m. Against ground
truth min(S4,S5) *under*estimates slightly: a wide cone answers from the nearest part of a slanted wall,
closer than the wall straight ahead -- the paper's recorded distances, short by the IR stop gap, hide this.
Single-sonar figures depend on the room's smooth/styrofoam mix (S5 on I6: 160 cm -- a smooth wall at
22.5 deg incidence -- against 9 cm on I5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numba import njit

from drivers.errors import ConfigError
from drivers.sim.geometry2d import cast_ray, surface_material

# layout of the parameter vector handed to the kernel
_P_HALF_CONE, _P_N_RAYS, _P_BEAM_SIGMA, _P_SPEC_SIGMA, _P_DIFF_SMOOTH, _P_DIFF_STYRO = 0, 1, 2, 3, 4, 5
_P_BOUNCE_LOSS, _P_ATTEN, _P_THR_LO, _P_THR_HI, _P_MIN_RANGE, _P_MAX_RANGE = 6, 7, 8, 9, 10, 11
_P_NOISE_ABS, _P_NOISE_REL, _P_XTALK = 12, 13, 14
_N_PARAMS = 15


@dataclass(frozen=True, slots=True)
class SonarModel:
    """Parameters of the simulated sonar (defaults calibrated against paper 000 figs 4-5)."""

    half_cone_rad: float = math.radians(12.5)
    n_rays: int = 9
    beam_sigma_rad: float = math.radians(15.0)  # gaussian lobe of emission and reception
    specular_sigma_rad: float = math.radians(8.0)  # width of the mirror lobe of a smooth surface
    diffuse_smooth: float = 0.06  # Lambertian fraction returned by a smooth (painted, glass) wall
    diffuse_styrofoam: float = 0.75  # ... by styrofoam panels
    bounce_loss: float = 0.6  # energy kept through a specular bounce on the way to a second surface
    attenuation_per_m: float = 0.08  # on the whole acoustic path
    threshold_lo: float = 0.10
    threshold_hi: float = 0.25
    min_range_m: float = 0.15
    max_range_m: float = 6.0
    noise_abs_m: float = 0.01
    noise_rel: float = 0.01
    crosstalk_p: float = 0.03

    def __post_init__(self) -> None:
        if self.n_rays < 1:
            raise ConfigError(f"n_rays must be >= 1, got {self.n_rays}")
        if not 0.0 <= self.crosstalk_p <= 1.0:
            raise ConfigError(f"crosstalk_p must be in [0, 1], got {self.crosstalk_p}")
        if not self.threshold_hi > self.threshold_lo >= 0.0:
            raise ConfigError("need threshold_hi > threshold_lo >= 0")

    def as_array(self) -> npt.NDArray[np.float64]:
        """The parameter vector the kernel reads (order fixed by the ``_P_*`` indices)."""
        p = np.empty(_N_PARAMS)
        p[_P_HALF_CONE] = self.half_cone_rad
        p[_P_N_RAYS] = self.n_rays
        p[_P_BEAM_SIGMA] = self.beam_sigma_rad
        p[_P_SPEC_SIGMA] = self.specular_sigma_rad
        p[_P_DIFF_SMOOTH] = self.diffuse_smooth
        p[_P_DIFF_STYRO] = self.diffuse_styrofoam
        p[_P_BOUNCE_LOSS] = self.bounce_loss
        p[_P_ATTEN] = self.attenuation_per_m
        p[_P_THR_LO] = self.threshold_lo
        p[_P_THR_HI] = self.threshold_hi
        p[_P_MIN_RANGE] = self.min_range_m
        p[_P_MAX_RANGE] = self.max_range_m
        p[_P_NOISE_ABS] = self.noise_abs_m
        p[_P_NOISE_REL] = self.noise_rel
        p[_P_XTALK] = self.crosstalk_p
        return p

    def n_uniforms(self) -> int:
        """How many U(0, 1) draws one firing consumes (``fire``'s ``uniforms`` length)."""
        return 2 * self.n_rays + 2


@njit(cache=True)
def _detect_p(strength: float, lo: float, hi: float) -> float:  # pragma: no cover - compiled
    if strength <= lo:
        return 0.0
    if strength >= hi:
        return 1.0
    return (strength - lo) / (hi - lo)


@njit(cache=True)
def _return_strength(
    mat: int, cos_mirror: float, cos_normal: float, p: npt.NDArray[np.float64]
) -> float:  # pragma: no cover - compiled
    """Fraction sent back toward the receiver by a surface: mirror lobe plus Lambertian part.

    ``cos_mirror``: cosine between the mirror direction and the direction to the receiver;
    ``cos_normal``: cosine between the surface normal and the direction to the receiver.
    """
    diffuse = float(p[_P_DIFF_STYRO] if mat == 1 else p[_P_DIFF_SMOOTH])
    a = math.acos(min(1.0, max(-1.0, cos_mirror)))
    spec = (1.0 - diffuse) * math.exp(-0.5 * (a / float(p[_P_SPEC_SIGMA])) ** 2)
    return spec + diffuse * max(0.0, cos_normal)


@njit(cache=True)
def fire(  # noqa: PLR0917 - numba kernel: flat positional arguments
    sx: float,
    sy: float,
    axis: float,
    segs: npt.NDArray[np.float64],
    seg_mat: npt.NDArray[np.int8],
    cyls: npt.NDArray[np.float64],
    cyl_mat: npt.NDArray[np.int8],
    p: npt.NDArray[np.float64],
    uniforms: npt.NDArray[np.float64],
    normal: float,
) -> tuple[float, float]:  # pragma: no cover - compiled
    """One firing of a transducer at ``(sx, sy)`` pointing along world angle ``axis``.

    ``p`` is :meth:`SonarModel.as_array`, ``uniforms`` ``2 * n_rays + 2`` U(0,1) draws and ``normal`` one
    N(0,1) draw (randomness comes from the caller's seeded generator). Returns ``(range_m, strength)``
    of the echo heard; ``range_m`` is -1.0 for no echo.
    """
    n = int(p[_P_N_RAYS])
    half = p[_P_HALF_CONE]
    max_r = p[_P_MAX_RANGE]
    best_r = math.inf
    best_s = 0.0
    for i in range(n):
        off = 0.0 if n == 1 else -half + 2.0 * half * i / (n - 1)
        beam = math.exp(-0.5 * (off / p[_P_BEAM_SIGMA]) ** 2)
        a = axis + off
        dx = math.cos(a)
        dy = math.sin(a)
        # t_min slightly negative: a transducer pressed against a wall still "sees" it
        t1, nx, ny, s1 = cast_ray(sx, sy, dx, dy, segs, cyls, -0.01, max_r)
        if s1 < 0:
            continue
        t1 = max(t1, 1e-3)
        if t1 >= best_r:
            continue  # every echo of this ray (direct or bounced) would come later than one already heard
        m1 = surface_material(s1, seg_mat, cyl_mat)
        c1 = -(nx * dx + ny * dy)  # cos incidence; also cos(mirror vs. back-to-sender) = cos(2 inc)
        cos_mirror_back = 2.0 * c1 * c1 - 1.0
        s_direct = beam * beam * _return_strength(m1, cos_mirror_back, c1, p) * math.exp(-p[_P_ATTEN] * 2.0 * t1)
        if uniforms[2 * i] < _detect_p(s_direct, p[_P_THR_LO], p[_P_THR_HI]):
            best_r = t1
            best_s = s_direct
            continue  # bounced echoes travel at least as far (triangle inequality): this one is first
        # the mirrored part continues to a second surface
        diffuse1 = p[_P_DIFF_STYRO] if m1 == 1 else p[_P_DIFF_SMOOTH]
        hx = sx + t1 * dx
        hy = sy + t1 * dy
        rdx = dx + 2.0 * c1 * nx
        rdy = dy + 2.0 * c1 * ny
        t2, n2x, n2y, s2 = cast_ray(hx, hy, rdx, rdy, segs, cyls, 1e-6, max_r)
        if s2 < 0:
            continue
        m2 = surface_material(s2, seg_mat, cyl_mat)
        c2 = -(n2x * rdx + n2y * rdy)
        # (a) retrace: what the second surface sends straight back goes the same way home, mirrored again
        # at the first surface, and arrives along the ray itself
        r_retrace = t1 + t2
        if r_retrace < best_r:
            s_retrace = (
                beam * beam * (1.0 - diffuse1) ** 2 * p[_P_BOUNCE_LOSS] ** 2
                * _return_strength(m2, 2.0 * c2 * c2 - 1.0, c2, p) * math.exp(-p[_P_ATTEN] * 2.0 * r_retrace)
            )
            if uniforms[2 * i + 1] < _detect_p(s_retrace, p[_P_THR_LO], p[_P_THR_HI]):
                best_r = r_retrace
                best_s = s_retrace
        # (b) the second surface sends the echo straight to the transducer (a corner reflector does)
        qx = hx + t2 * rdx
        qy = hy + t2 * rdy
        ux = sx - qx
        uy = sy - qy
        t3 = math.sqrt(ux * ux + uy * uy)
        if t3 <= 1e-9:
            continue
        ux /= t3
        uy /= t3
        r_bounce = 0.5 * (t1 + t2 + t3)
        if r_bounce >= best_r:
            continue
        # the way back must be clear, and arrive inside the receiving lobe
        _, _, _, sb = cast_ray(qx, qy, ux, uy, segs, cyls, 1e-6, t3 - 1e-6)
        if sb >= 0:
            continue
        cos_arrive = -(ux * math.cos(axis) + uy * math.sin(axis))
        arrive = math.acos(min(1.0, max(-1.0, cos_arrive)))
        receive = math.exp(-0.5 * (arrive / p[_P_BEAM_SIGMA]) ** 2)
        mx = rdx + 2.0 * c2 * n2x
        my = rdy + 2.0 * c2 * n2y
        s_bounce = (
            beam
            * receive
            * (1.0 - diffuse1)
            * p[_P_BOUNCE_LOSS]
            * _return_strength(m2, mx * ux + my * uy, n2x * ux + n2y * uy, p)
            * math.exp(-p[_P_ATTEN] * 2.0 * r_bounce)
        )
        if uniforms[2 * i + 1] < _detect_p(s_bounce, p[_P_THR_LO], p[_P_THR_HI]):
            best_r = r_bounce
            best_s = s_bounce
    heard = best_r < math.inf
    r = best_r
    if heard:
        r = r + normal * (p[_P_NOISE_ABS] + p[_P_NOISE_REL] * r)
        min_r = p[_P_MIN_RANGE]
        r = max(r, 1e-3)
        if r < min_r:
            r = r * math.ceil(min_r / r)  # the multiple echo heard after the ring-down
    if uniforms[2 * n] < p[_P_XTALK]:
        top = r if heard else 0.5 * max_r
        lo = p[_P_MIN_RANGE]
        if top > lo:
            r = lo + uniforms[2 * n + 1] * (top - lo)
            heard = True
            best_s = p[_P_THR_HI]
    if not heard or r > max_r:
        return -1.0, 0.0
    return r, best_s

