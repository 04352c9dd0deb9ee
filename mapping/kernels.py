"""Numba kernels that paint a whole ring of range readings into a grid in one call.

Each reading's work is bounded to its beam: for every grid row crossed by the beam's sector, the span of
columns whose centres lie inside the sector is computed in closed form (the sector is the intersection of a
disc and two half-planes, all convex, so each row meets it in one interval), and only those cells are
visited. The same closed form splits the span into the free part (inside the smaller disc ``d < free_end``)
and the obstacle band on either side, so the inner loops have no per-cell branching. A cell is updated at
most once per reading (the vector loops may rewrite a few cells just past a span, or between the beams of a
row, with their own unchanged contents). Only the rows of the sector's own bounding box are tried.
Geometry and formulas are documented in :mod:`mapping.sensor_models`.

Speed — the Gaussian model (:func:`paint_gaussian_ring`). The free region is the bulk of every beam (a 6 m
beam at ±15° is about 3,800 cells at 5 cm), so its inner loop is gather-free and branch-free float32
arithmetic that LLVM vectorises (8 lanes on AVX2):

* the radial Gaussian is separable, ``exp(−a d²) = exp(−a dx²) · exp(−a dy²)``: per reading one table of the
  column factors and one of the row factors (computed with :func:`_expneg64`), so it costs one contiguous load
  and a multiplication per cell;
* the angular Gaussian ``exp(−b φ²)`` is a function of ``z = sin²φ = (across / d)²`` alone. Where a degree-6
  polynomial in ``z`` reproduces it to :data:`FAST_ANGULAR_TOL` over the beam (``z ≤ sin² half_width``;
  checked when the coefficients are made, :func:`gaussian_coefficients` — the defaults pass with an error of
  about 1e-7), a cell costs one division and the polynomial: the *fast path*. Otherwise (wide beams with a
  narrow angular sigma) the *general path* takes ``φ² = q·R(q)`` with ``q = tan²(φ/2) = (across / (d + along))²``
  (a degree-9 polynomial, accurate to < 4e-8 rad² for any half-width below π/2, because ``q < 1``) and a
  vectorisable ``exp(−x)``: a polynomial for ``exp(−x/32)`` squared five times, ``x`` clamped to [0, 20]
  (``exp(−20) ≈ 2e-9``).

Each row's free span is computed into a small buffer and then applied, both loops run to a multiple of 8
(no scalar remainder; cells past the span get a zero delta, i.e. keep their value). The obstacle band (a few
cells per row) is float64: the exact radial term and the same ``φ²`` polynomial (float64, error < 4e-8 rad²)
with ``exp`` by the float64 polynomial. Per painted cell and reading the error against exact
``exp``/``atan2`` is about 1e-7 on the fast path and 2e-6 at most on the general path (tests; the lookup
tables this replaced were off by up to 2e-4, 2e-3 at a 1.2 rad half-width).

Measured on the development machine (2 shared, busy cores; ±15 % from run to run): the worst ring of the
benchmark, 16 no-echo 6 m readings (60,000 free cells on 1,500 rows), takes about 0.18 ms in the kernel, i.e.
3 ns per free cell all-in: about 1 ns per cell for the compute loop, 0.6 ns for the apply loop, and roughly
40 ns of fixed work per row (span arithmetic, loop set-up and exits), which is now as large as the per-cell
work. (The table version took about 7 ns per free cell.)

The log-odds model (:func:`paint_logodds_ring`) updates each cell at most once per *ring*, occupied winning:
pass 1 stores every beam row's spans; pass 2 walks each grid row once, builds that row's marks (free /
occupied) in a small buffer from the spans of the beams that cross it, and updates the row's cells in
branch-free vector loops padded to a multiple of 32 cells, with ``tanh(l / 2)`` computed in float32 (error
< 2e-7): a Padé approximant for the usual clamps (:func:`_half_tanh_pade`, ``|l| <= 5``), else ``exp`` by a
polynomial (:func:`_half_tanh`). The same 6 m ring takes about 0.16 ms (the two-pass int8-mark version,
which visited every beam's cells twice with a data-dependent branch per cell, about 0.8 ms).

Arguments are plain scalars and arrays (numba cannot take the dataclasses): ``values`` float32 (rows, cols),
``observed`` bool, same shape; ``ox, oy`` the world position of the lower-left corner of cell (0, 0),
``res`` the cell size, metres; the pose ``px, py, ptheta``; ``ranges``/``bearings`` float64 of equal length.
All positional (numba has no keyword-only arguments worth the trouble here), hence the PLR0917 waivers.
Kernels use ``error_model="numpy"`` (no ``ZeroDivisionError`` checks, which would stop vectorisation; every
division has a non-zero divisor by construction) and fast-math without ``nnan``/``ninf``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import NamedTuple

import numba
import numpy as np
import numpy.typing as npt
from numpy.polynomial import Chebyshev, Polynomial

# Cell centres this close (in cells) outside a beam's edge still count as inside: the boundary is inclusive,
# and this keeps e.g. the sensor's own cell in its beam whatever the rounding of the span arithmetic.
_EDGE = 1e-6
# Fast-math without "nnan"/"ninf": the NaN test on each reading must survive.
_FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}

FAST_ANGULAR_DEGREE = 6
"""Degree of the fast path's polynomial for the angular Gaussian in ``z = sin²φ``."""
FAST_ANGULAR_TOL = 5e-7
"""Largest error (absolute, the factor is in [0, 1]) of the fast path's polynomial, evaluated in float32,
for it to be used; above it the general path is taken."""
GENERAL_ANGULAR_TOL = 1e-5
"""Largest error of the general path's angular factor (float32 emulation) accepted; above it (never seen:
< 3e-6 over all half-widths and sigmas tried) :func:`gaussian_coefficients` raises."""
PHI2_DEGREE = 9
"""Degree of ``R`` in ``φ² = q·R(q)``, ``q = tan²(φ/2)``."""
PHI2_TOL = 1e-7
"""Largest error of ``φ²`` (rad², float64 fit) accepted; :func:`gaussian_coefficients` raises above it."""
EXP_CLAMP = 20.0
"""``exp(−x)`` approximations clamp ``x`` to ``[0, EXP_CLAMP]``."""

_N_FAST = FAST_ANGULAR_DEGREE + 1
_N_PHI = PHI2_DEGREE + 1
_N_EXP64 = 10
_N_EXP32 = 7
# Layout of the coefficient array handed to paint_gaussian_ring (lowest degree first in each block).
_OFF_PHI = _N_FAST
_OFF_EXP64 = _OFF_PHI + _N_PHI
_OFF_EXP32 = _OFF_EXP64 + _N_EXP64
N_COEFFICIENTS = _OFF_EXP32 + _N_EXP32


def chebyshev_fit(
    f: Callable[[npt.NDArray[np.float64]], npt.NDArray[np.float64]], lo: float, hi: float, degree: int
) -> npt.NDArray[np.float64]:
    """Power-series coefficients (lowest first) of ``f``'s Chebyshev interpolant of this degree on ``[lo, hi]``.

    Interpolation at the Chebyshev points (near-minimax, no least squares, hence no BLAS call).
    """
    n = degree + 1
    theta = np.pi * (np.arange(n) + 0.5) / n
    x = lo + (hi - lo) * (np.cos(theta) + 1.0) / 2.0
    y = f(x)
    c = (2.0 / n) * (y[None, :] * np.cos(np.arange(n)[:, None] * theta[None, :])).sum(axis=1)
    c[0] *= 0.5
    power = Chebyshev(c, domain=[lo, hi]).convert(kind=Polynomial).coef
    out = np.zeros(n)
    out[: power.shape[0]] = power
    return out


def horner32(coef: npt.NDArray[np.float64], x: npt.NDArray[np.float64]) -> npt.NDArray[np.float32]:
    """Evaluate a power series (lowest first) by Horner's rule in float32, as the kernels do."""
    c = coef.astype(np.float32)
    xs = x.astype(np.float32)
    acc = np.full_like(xs, c[-1])
    for k in range(c.shape[0] - 2, -1, -1):
        acc = acc * xs + c[k]
    return acc


@functools.lru_cache(maxsize=4)
def _exp_coefficients(degree: int) -> npt.NDArray[np.float64]:
    return chebyshev_fit(lambda u: np.exp(-u), 0.0, EXP_CLAMP / 32.0, degree)


class GaussianCoefficients(NamedTuple):
    """Everything :func:`paint_gaussian_ring` needs besides the grid and the readings (see the module doc)."""

    coef: npt.NDArray[np.float64]
    """Polynomial coefficients, ``N_COEFFICIENTS`` float64 (fast angular, ``R(q)``, two ``exp`` fits)."""
    fast: bool
    """Whether the fast angular polynomial is accurate enough to be used."""
    a_frac: float
    """``½ / free_radial_sigma_frac²``: the radial exponent is ``a_frac · (d / L)²``."""
    b_free: float
    """``½ / free_angular_sigma²``."""
    b_occ: float
    """``½ / occupied_angular_sigma²``."""
    angular_error: float
    """Largest error of the free region's angular factor as the kernel computes it (float32 emulation)."""


@functools.lru_cache(maxsize=32)
def gaussian_coefficients(
    half_width_rad: float, free_radial_sigma_frac: float, free_angular_sigma_rad: float, occ_angular_sigma_rad: float
) -> GaussianCoefficients:
    """Fit the polynomials of :func:`paint_gaussian_ring` for a beam half-width and the model's sigmas.

    Cached (a few milliseconds of fitting and checking per new set of parameters); the returned arrays are
    shared, do not modify them.

    The fast path is chosen when its float32 error is at most :data:`FAST_ANGULAR_TOL`; the ``φ²`` fit is
    checked against :data:`PHI2_TOL` and the general path's float32 error against :data:`GENERAL_ANGULAR_TOL`.

    Raises:
        ValueError: a half-width outside ``(0, π/2)``, or a fit above its tolerance (which has not been seen
            for any half-width below π/2).
    """
    if not 0.0 < half_width_rad < math.pi / 2:
        raise ValueError(f"gaussian_coefficients: half_width_rad must be in (0, pi/2), got {half_width_rad!r}")
    b_free = 0.5 / (free_angular_sigma_rad * free_angular_sigma_rad)
    b_occ = 0.5 / (occ_angular_sigma_rad * occ_angular_sigma_rad)
    # Slightly past the edge: cells on it count as inside (see _EDGE).
    z_max = min(1.0, math.sin(half_width_rad) ** 2 * 1.0001)
    q_max = math.tan(half_width_rad / 2.0) ** 2 * 1.0001

    def exact_angular(z: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        phi = np.arcsin(np.sqrt(np.clip(z, 0.0, 1.0)))
        return np.asarray(np.exp(-b_free * phi * phi))

    def r_of_q(q: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        safe = np.maximum(q, 1e-300)
        return np.asarray(np.where(q > 0.0, 4.0 * np.arctan(np.sqrt(safe)) ** 2 / safe, 4.0))

    fast_c = chebyshev_fit(exact_angular, 0.0, z_max, FAST_ANGULAR_DEGREE)
    zs = np.linspace(0.0, z_max, 4097)
    fast_err = float(np.max(np.abs(horner32(fast_c, zs).astype(np.float64) - exact_angular(zs))))
    phi_c = chebyshev_fit(r_of_q, 0.0, q_max, PHI2_DEGREE)
    qs = np.linspace(0.0, q_max, 4097)
    exact_phi2 = 4.0 * np.arctan(np.sqrt(qs)) ** 2
    phi_err = float(np.max(np.abs(qs * np.polynomial.polynomial.polyval(qs, phi_c) - exact_phi2)))
    if phi_err > PHI2_TOL:
        raise ValueError(f"gaussian_coefficients: phi^2 fit error {phi_err:.2e} rad^2 above {PHI2_TOL:g}")
    exp32 = _exp_coefficients(_N_EXP32 - 1)
    fast = fast_err <= FAST_ANGULAR_TOL
    if fast:
        angular_error = fast_err
    else:
        # General path as the kernel computes it: float32 phi^2 polynomial, then float32 exp(-x).
        phi2 = qs.astype(np.float32) * horner32(phi_c, qs)
        x = np.clip(np.float32(b_free) * phi2, 0.0, EXP_CLAMP).astype(np.float32)
        e = horner32(exp32, x * np.float32(1.0 / 32.0))
        for _ in range(5):
            e = e * e
        angular_error = float(np.max(np.abs(e.astype(np.float64) - np.exp(-b_free * exact_phi2))))
        if angular_error > GENERAL_ANGULAR_TOL:
            raise ValueError(f"gaussian_coefficients: angular error {angular_error:.2e} above {GENERAL_ANGULAR_TOL:g}")
    coef = np.concatenate([fast_c, phi_c, _exp_coefficients(_N_EXP64 - 1), exp32])
    return GaussianCoefficients(
        coef=coef, fast=fast, a_frac=0.5 / (free_radial_sigma_frac * free_radial_sigma_frac), b_free=b_free,
        b_occ=b_occ, angular_error=angular_error,
    )


@numba.njit(cache=True, inline="always", fastmath=_FASTMATH, error_model="numpy")
def _row_span(  # noqa: PLR0917
    dy: float, reach: float, e1x: float, e1y: float, e2x: float, e2y: float
) -> tuple[bool, float, float]:
    """Interval of ``dx`` (relative to the sensor) where the row at ``dy`` meets the sector, or ``ok=False``.

    Sector: ``|p| <= reach``, ``cross(e2, p) >= 0`` and ``cross(p, e1) >= 0`` (``e1``/``e2`` the left/right edge).
    """
    rem = reach * reach - dy * dy
    if rem < 0.0:
        return False, 0.0, 0.0
    half = math.sqrt(rem)
    lo = -half
    hi = half
    # cross(e2, p) = e2x*dy - e2y*dx >= 0
    if e2y > 0.0:
        hi = min(hi, e2x * dy / e2y)
    elif e2y < 0.0:
        lo = max(lo, e2x * dy / e2y)
    elif e2x * dy < 0.0:
        return False, 0.0, 0.0
    # cross(p, e1) = e1y*dx - e1x*dy >= 0
    if e1y > 0.0:
        lo = max(lo, e1x * dy / e1y)
    elif e1y < 0.0:
        hi = min(hi, e1x * dy / e1y)
    elif e1x * dy > 0.0:
        return False, 0.0, 0.0
    return lo <= hi, lo, hi


@numba.njit(cache=True, inline="always", fastmath=_FASTMATH, error_model="numpy")
def _sector_rows(  # noqa: PLR0917
    sy: float, reach: float, e1x: float, e1y: float, e2x: float, e2y: float, oy: float, res: float, rows: int
) -> tuple[int, int]:
    """Rows whose centres can meet the sector, clipped to the grid.

    The sector's y-extent: the apex, both edge ends, and the arc's top (bottom) if the beam contains +y (−y);
    widened by a cell on each side so rounding never drops a row. The rows left out have no cell in the
    sector; those kept are decided by :func:`_spans` as before.
    """
    y1 = reach * e1y
    y2 = reach * e2y
    ylo = min(0.0, y1, y2)
    yhi = max(0.0, y1, y2)
    if e2x >= 0.0 and e1x <= 0.0:  # +y lies between the edges
        yhi = reach
    if e2x <= 0.0 and e1x >= 0.0:  # -y lies between the edges
        ylo = -reach
    r0 = max(0, math.ceil((sy + ylo - oy) / res - 1.5))
    r1 = min(rows - 1, math.floor((sy + yhi - oy) / res + 0.5))
    return r0, r1


@numba.njit(cache=True, inline="always", fastmath=_FASTMATH, error_model="numpy")
def _col_bounds(  # noqa: PLR0917
    sx: float, lo: float, hi: float, ox: float, res: float, cols: int
) -> tuple[int, int]:
    c0 = max(0, math.ceil((sx + lo - ox) / res - 0.5 - _EDGE))
    c1 = min(cols - 1, math.floor((sx + hi - ox) / res - 0.5 + _EDGE))
    return c0, c1


@numba.njit(cache=True, inline="always", fastmath=_FASTMATH, error_model="numpy")
def _spans(  # noqa: PLR0917
    row: int, oy: float, res: float, sx: float, sy: float, ox: float, cols: int, reach: float, free_end: float,
    e1x: float, e1y: float, e2x: float, e2y: float,
) -> tuple[float, int, int, int, int]:
    """For one row: ``dy`` and the column ranges ``[c0, c1]`` (whole beam) and ``[f0, f1]`` (free part).

    An empty range has its first index above its last. ``[f0, f1]`` lies inside ``[c0, c1]``; the rest of
    ``[c0, c1]`` is the obstacle band.
    """
    dy = oy + (row + 0.5) * res - sy
    ok, lo, hi = _row_span(dy, reach, e1x, e1y, e2x, e2y)
    if not ok:
        return dy, 0, -1, 0, -1
    c0, c1 = _col_bounds(sx, lo, hi, ox, res, cols)
    f0, f1 = c0, c0 - 1
    if free_end > 0.0:
        okf, lof, hif = _row_span(dy, free_end, e1x, e1y, e2x, e2y)
        if okf:
            f0, f1 = _col_bounds(sx, lof, hif, ox, res, cols)
            f0 = max(f0, c0)
            f1 = min(f1, c1)
            if f1 < f0:
                f0, f1 = c0, c0 - 1
    return dy, c0, c1, f0, f1


@numba.njit(cache=True, inline="always", fastmath=_FASTMATH, error_model="numpy")
def _beam(  # noqa: PLR0917
    r: float, bearing: float, px: float, py: float, ptheta: float, ring_r: float, max_range: float,
    half_width: float, thick: float,
) -> tuple[float, float, float, float, float, float, float, float, float, float, bool]:
    """Sensor position, beam edges, reach, free end, beam axis and hit flag of one reading (both ring kernels).

    ``reach``/``free_end`` are ``r ± thick`` for a hit (``r < max_range``), ``max_range`` for a miss.
    """
    ang = ptheta + bearing
    ux = math.cos(ang)
    uy = math.sin(ang)
    sx = px + ring_r * ux
    sy = py + ring_r * uy
    e1x = math.cos(ang + half_width)
    e1y = math.sin(ang + half_width)
    e2x = math.cos(ang - half_width)
    e2y = math.sin(ang - half_width)
    hit = r < max_range
    reach = r + thick if hit else max_range
    free_end = r - thick if hit else max_range
    return sx, sy, e1x, e1y, e2x, e2y, reach, free_end, ux, uy, hit


# --- the Gaussian model ---------------------------------------------------------------------------------------


@numba.njit(cache=True, inline="always", fastmath=_FASTMATH, error_model="numpy")
def _expneg64(x: float, e: tuple[float, ...]) -> float:
    """``exp(−x)`` for ``x`` clamped to ``[0, EXP_CLAMP]``, float64: ``P(x/32)³²``.

    Coefficients come as a tuple (registers): read from an array inside a loop they stop vectorisation.
    """
    u = min(max(x, 0.0), EXP_CLAMP) * (1.0 / 32.0)
    p = e[9]
    p = p * u + e[8]
    p = p * u + e[7]
    p = p * u + e[6]
    p = p * u + e[5]
    p = p * u + e[4]
    p = p * u + e[3]
    p = p * u + e[2]
    p = p * u + e[1]
    p = p * u + e[0]
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    return p * p


@numba.njit(cache=True, inline="always", fastmath=_FASTMATH, error_model="numpy")
def _poly6_32(z: np.float32, c: tuple[np.float32, ...]) -> np.float32:
    """Degree-6 power series (lowest first) by Horner's rule."""
    return (((((c[6] * z + c[5]) * z + c[4]) * z + c[3]) * z + c[2]) * z + c[1]) * z + c[0]


@numba.njit(cache=True, inline="always", fastmath=_FASTMATH, error_model="numpy")
def _poly9_32(q: np.float32, c: tuple[np.float32, ...]) -> np.float32:
    """Degree-9 power series (lowest first) by Horner's rule, float32."""
    r = c[9]
    r = r * q + c[8]
    r = r * q + c[7]
    r = r * q + c[6]
    r = r * q + c[5]
    r = r * q + c[4]
    r = r * q + c[3]
    r = r * q + c[2]
    r = r * q + c[1]
    return r * q + c[0]


@numba.njit(cache=True, inline="always", fastmath=_FASTMATH, error_model="numpy")
def _poly9_64(q: float, c: tuple[float, ...]) -> float:
    """Degree-9 power series (lowest first) by Horner's rule, float64."""
    r = c[9]
    r = r * q + c[8]
    r = r * q + c[7]
    r = r * q + c[6]
    r = r * q + c[5]
    r = r * q + c[4]
    r = r * q + c[3]
    r = r * q + c[2]
    r = r * q + c[1]
    return r * q + c[0]


@numba.njit(cache=True, inline="always", fastmath=_FASTMATH, error_model="numpy")
def _expneg32(x: np.float32, e: tuple[np.float32, ...]) -> np.float32:
    """``exp(−x)`` for ``x`` clamped to ``[0, EXP_CLAMP]``, float32, branch-free: ``P(x/32)³²``."""
    u = min(max(x, np.float32(0.0)), np.float32(EXP_CLAMP)) * np.float32(1.0 / 32.0)
    p = _poly6_32(u, e)
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    return p * p


@numba.njit(cache=True, fastmath=_FASTMATH, error_model="numpy")
def paint_gaussian_ring(  # noqa: PLR0917
    values: npt.NDArray[np.float32],
    observed: npt.NDArray[np.bool_],
    ox: float,
    oy: float,
    res: float,
    px: float,
    py: float,
    ptheta: float,
    ranges: npt.NDArray[np.float64],
    bearings: npt.NDArray[np.float64],
    ring_r: float,
    max_range: float,
    half_width: float,
    free_amp: float,
    occ_amp: float,
    sigma_r: float,
    thick: float,
    a_frac: float,
    b_free: float,
    b_occ: float,
    coef: npt.NDArray[np.float64],
    fast: bool,
) -> None:
    """Paper 000's Gaussian model for a ring of readings (in place); ``a_frac`` … ``fast`` from
    :func:`gaussian_coefficients` (same half-width and sigmas)."""
    rows, cols = values.shape
    inv_r2 = 0.5 / (sigma_r * sigma_r)
    res32 = np.float32(res)
    b_free32 = np.float32(b_free)
    f32 = np.float32
    c_fast = (f32(coef[0]), f32(coef[1]), f32(coef[2]), f32(coef[3]), f32(coef[4]), f32(coef[5]), f32(coef[6]))
    p = _OFF_PHI
    c_phi = (f32(coef[p]), f32(coef[p + 1]), f32(coef[p + 2]), f32(coef[p + 3]), f32(coef[p + 4]),
             f32(coef[p + 5]), f32(coef[p + 6]), f32(coef[p + 7]), f32(coef[p + 8]), f32(coef[p + 9]))
    p = _OFF_EXP32
    c_exp = (f32(coef[p]), f32(coef[p + 1]), f32(coef[p + 2]), f32(coef[p + 3]), f32(coef[p + 4]),
             f32(coef[p + 5]), f32(coef[p + 6]))
    p = _OFF_PHI
    c_phi64 = (coef[p], coef[p + 1], coef[p + 2], coef[p + 3], coef[p + 4], coef[p + 5], coef[p + 6], coef[p + 7],
               coef[p + 8], coef[p + 9])
    p = _OFF_EXP64
    e64 = (coef[p], coef[p + 1], coef[p + 2], coef[p + 3], coef[p + 4], coef[p + 5], coef[p + 6], coef[p + 7],
           coef[p + 8], coef[p + 9])
    tiny = np.float32(1e-30)
    # Scratch: the radial factors per column and per row of the current reading, one row's free deltas.
    # Padded, zero-filled: the vector loop reads up to 7 entries past a span (their results are not used).
    tab_x = np.zeros(cols + 16, np.float32)
    tab_y = np.zeros(rows, np.float64)
    delta = np.zeros(cols + 16, np.float32)
    for i in range(ranges.shape[0]):
        r = ranges[i]
        if not r > 0.0:  # NaN or non-positive: no reading
            continue
        sx, sy, e1x, e1y, e2x, e2y, reach, free_end, ux, uy, hit = _beam(
            r, bearings[i], px, py, ptheta, ring_r, max_range, half_width, thick
        )
        free_len = r if hit else max_range
        a = a_frac / (free_len * free_len)
        r0, r1 = _sector_rows(sy, reach, e1x, e1y, e2x, e2y, oy, res, rows)
        cb0, cb1 = _col_bounds(sx, -reach, reach, ox, res, cols)
        if r1 < r0 or cb1 < cb0:
            continue
        x0 = ox + 0.5 * res - sx
        y0 = oy + 0.5 * res - sy
        # Radial Gaussian exp(-a d^2) = tab_x[col - cb0] * tab_y[row - r0] (vectorised loops).
        for j in range(np.uint64(cb1 - cb0 + 1)):
            dxj = x0 + (cb0 + np.int64(j)) * res
            tab_x[j] = np.float32(_expneg64(a * dxj * dxj, e64))
        for j in range(np.uint64(r1 - r0 + 1)):
            dyj = y0 + (r0 + np.int64(j)) * res
            tab_y[j] = _expneg64(a * dyj * dyj, e64)
        ux32 = np.float32(ux)
        uy32 = np.float32(uy)
        for row in range(r0, r1 + 1):
            dy, c0, c1, f0, f1 = _spans(row, oy, res, sx, sy, ox, cols, reach, free_end, e1x, e1y, e2x, e2y)
            if c1 < c0:
                continue
            urow = np.uint64(row)
            n = f1 - f0 + 1
            if n > 0:
                # Free part: -A * radial(d) * angular(phi). Unsigned indices (no wrap-around test) and no
                # branches, so both loops vectorise. Both run to a multiple of 8 (no scalar remainder): the
                # cells past the span get delta 0 and keep value and flag (unless the row ends first).
                dy32 = np.float32(dy)
                dy2 = dy32 * dy32
                uxdy = np.float32(ux * dy)
                uydy = np.float32(uy * dy)
                dx0 = np.float32(x0 + f0 * res)
                amp_row = np.float32(free_amp * tab_y[row - r0])
                ut0 = np.uint64(f0 - cb0)
                npad = np.uint64((n + 7) & ~7)
                un = np.uint64(n)
                if fast:
                    for k in range(npad):
                        dx = dx0 + np.float32(k) * res32
                        across = uxdy - uy32 * dx
                        d2 = dx * dx + dy2
                        z = across * across / max(d2, tiny)  # sin^2(phi)
                        val = amp_row * tab_x[ut0 + k] * _poly6_32(z, c_fast)
                        delta[k] = val if k < un else np.float32(0.0)
                else:
                    for k in range(npad):
                        dx = dx0 + np.float32(k) * res32
                        across = uxdy - uy32 * dx
                        along = ux32 * dx + uydy
                        d2 = dx * dx + dy2
                        w = math.sqrt(d2) + along
                        q = across * across / max(w * w, tiny)  # tan^2(phi / 2)
                        ang = _expneg32(b_free32 * q * _poly9_32(q, c_phi), c_exp)
                        val = amp_row * tab_x[ut0 + k] * ang
                        delta[k] = val if k < un else np.float32(0.0)
                uf0 = np.uint64(f0)
                na = npad if f0 + np.int64(npad) <= cols else un
                for k in range(na):
                    col = uf0 + k
                    values[urow, col] = max(np.float32(-1.0), values[urow, col] - delta[k])
                    observed[urow, col] = observed[urow, col] | (k < un)
            if not hit:
                continue
            # Obstacle band: the cells of [c0, c1] outside [f0, f1], in float64 (exact radial term).
            for part in range(2):
                if part == 0:
                    b0, b1 = c0, (f0 - 1 if f1 >= f0 else c1)
                else:
                    b0, b1 = (f1 + 1 if f1 >= f0 else c1 + 1), c1
                for bc in range(b0, b1 + 1):
                    bdx = x0 + bc * res
                    bd = math.sqrt(bdx * bdx + dy * dy)
                    dr = bd - r
                    b_across = ux * dy - uy * bdx
                    bw = bd + ux * bdx + uy * dy
                    bq = b_across * b_across / max(bw * bw, 1e-300)
                    gain = occ_amp * _expneg64(dr * dr * inv_r2 + b_occ * bq * _poly9_64(bq, c_phi64), e64)
                    values[row, bc] = min(1.0, values[row, bc] + gain)
                    observed[row, bc] = True


# --- the log-odds model ---------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=1)
def half_tanh_coefficients() -> npt.NDArray[np.float64]:
    """Coefficients (7, lowest first) of the polynomial for ``2^−f`` on ``[0, 1]`` used by :func:`_half_tanh`."""
    return chebyshev_fit(lambda f: np.exp2(-f), 0.0, 1.0, 6)


@numba.njit(cache=True, inline="always", fastmath=_FASTMATH, error_model="numpy")
def _half_tanh(lv: np.float32, p: tuple[np.float32, ...]) -> np.float32:
    """``tanh(l / 2)`` in float32, branch-free: ``±(1 − y) / (1 + y)`` with ``y = e^−|l| = 2^−n · 2^−f``.

    ``n = ⌊|l| log2 e⌋``, ``2^−f`` by the polynomial ``p``; with ``S = 2^n`` the value is ``(S − P) / (S + P)``.
    ``|l|`` is clamped to 20 (``tanh(10)`` rounds to 1 in float32).
    """
    x = min(abs(lv), np.float32(20.0)) * np.float32(1.4426950408889634)
    n = np.int32(x)
    f = x - np.float32(n)
    q = _poly6_32(f, p)
    s = np.float32(np.int32(1) << n)
    t = (s - q) / (s + q)
    return t if lv >= np.float32(0.0) else -t


PADE_MAX_L = 5.0
"""Up to this ``|l|`` ``tanh(l / 2)`` is computed by :func:`_half_tanh_pade`, beyond by :func:`_half_tanh`."""


@numba.njit(cache=True, inline="always", fastmath=_FASTMATH, error_model="numpy")
def _half_tanh_pade(lv: np.float32) -> np.float32:
    """``tanh(l / 2)`` by the [7/6] Padé approximant of ``tanh y`` (Lambert's continued fraction), float32.

    Error < 1.4e-7 for ``|l| <= PADE_MAX_L`` (2.3e-9 for OctoMap's default clamp, ``|l| <= 3.5``).
    """
    y = lv * np.float32(0.5)
    y2 = y * y
    num = ((y2 + np.float32(378.0)) * y2 + np.float32(17325.0)) * y2 + np.float32(135135.0)
    den = ((np.float32(28.0) * y2 + np.float32(3150.0)) * y2 + np.float32(62370.0)) * y2 + np.float32(135135.0)
    return y * num / den


@numba.njit(cache=True, fastmath=_FASTMATH, error_model="numpy")
def paint_logodds_ring(  # noqa: PLR0917
    values: npt.NDArray[np.float32],
    observed: npt.NDArray[np.bool_],
    logodds: npt.NDArray[np.float32],
    ox: float,
    oy: float,
    res: float,
    px: float,
    py: float,
    ptheta: float,
    ranges: npt.NDArray[np.float64],
    bearings: npt.NDArray[np.float64],
    ring_r: float,
    max_range: float,
    half_width: float,
    thick: float,
    l_hit: float,
    l_miss: float,
    l_min: float,
    l_max: float,
    tanh_coef: npt.NDArray[np.float64],
) -> int:
    """OctoMap-style update for a ring (in place); each cell at most once per ring, occupied beating free.

    Pass 1 stores the spans of every beam's rows; pass 2 walks each grid row once: it marks the row's cells
    1 (free) or 2 (occupied, which wins) in a row buffer from the spans of the beams crossing the row, then
    updates the marked cells. Returns the number of cells updated. ``tanh_coef`` comes from
    :func:`half_tanh_coefficients`.
    """
    rows, cols = values.shape
    n = ranges.shape[0]
    f32 = np.float32
    p2 = (f32(tanh_coef[0]), f32(tanh_coef[1]), f32(tanh_coef[2]), f32(tanh_coef[3]), f32(tanh_coef[4]),
          f32(tanh_coef[5]), f32(tanh_coef[6]))
    # Pass 0: each beam's rows; its spans will be stored at span[beam_off[i] + row - beam_r0[i]].
    beam = np.empty((n, 10), np.float64)
    beam_hit = np.zeros(n, np.bool_)
    beam_r0 = np.zeros(n, np.int64)
    beam_r1 = np.full(n, -1, np.int64)
    beam_off = np.zeros(n, np.int64)
    total = 0
    r_lo = rows
    r_hi = -1
    for i in range(n):
        r = ranges[i]
        if not r > 0.0:  # NaN or non-positive: no reading
            continue
        sx, sy, e1x, e1y, e2x, e2y, reach, free_end, _, _, hit = _beam(
            r, bearings[i], px, py, ptheta, ring_r, max_range, half_width, thick
        )
        r0, r1 = _sector_rows(sy, reach, e1x, e1y, e2x, e2y, oy, res, rows)
        if r1 < r0:
            continue
        beam[i, 0] = sx
        beam[i, 1] = sy
        beam[i, 2] = e1x
        beam[i, 3] = e1y
        beam[i, 4] = e2x
        beam[i, 5] = e2y
        beam[i, 6] = reach
        beam[i, 7] = free_end
        beam_hit[i] = hit
        beam_r0[i] = r0
        beam_r1[i] = r1
        beam_off[i] = total
        total += r1 - r0 + 1
        r_lo = min(r_lo, r0)
        r_hi = max(r_hi, r1)
    # Pass 1: the spans (c0, c1, f0, f1); a miss is all free, so its [c0, c1] is its [f0, f1].
    span = np.empty((max(total, 1), 4), np.int64)
    for i in range(n):
        if beam_r1[i] < beam_r0[i]:
            continue
        sx, sy, e1x, e1y, e2x, e2y, reach, free_end = beam[i, 0], beam[i, 1], beam[i, 2], beam[i, 3], \
            beam[i, 4], beam[i, 5], beam[i, 6], beam[i, 7]
        base = beam_off[i] - beam_r0[i]
        for row in range(beam_r0[i], beam_r1[i] + 1):
            _, c0, c1, f0, f1 = _spans(row, oy, res, sx, sy, ox, cols, reach, free_end, e1x, e1y, e2x, e2y)
            if not beam_hit[i]:
                c0, c1 = f0, f1
            k = base + row
            span[k, 0] = c0
            span[k, 1] = c1
            span[k, 2] = f0
            span[k, 3] = f1
    # Pass 2, row by row.
    lh = np.float32(l_hit)
    lm = np.float32(l_miss)
    lmin = np.float32(l_min)
    lmax = np.float32(l_max)
    pade = max(-l_min, l_max) <= PADE_MAX_L
    mark = np.zeros(cols + 32, np.int32)  # row buffer; entries past the row's width may be stale, never read
    n_updated = 0
    for row in range(r_lo, r_hi + 1):
        lo = cols
        hi = -1
        for i in range(n):
            if beam_r0[i] <= row <= beam_r1[i]:
                k = beam_off[i] + row - beam_r0[i]
                if span[k, 1] >= span[k, 0]:
                    lo = min(lo, span[k, 0])
                    hi = max(hi, span[k, 1])
        if hi < lo:
            continue
        # Widen [lo, hi] to a multiple of 32 cells inside the row, so the vector loops below (8 lanes, 4 at a
        # time) never fall back to a scalar remainder; the extra cells are unmarked and keep their values.
        wpad = min((hi - lo + 32) & ~31, cols)
        lo = min(lo, cols - wpad)
        width = np.uint64(wpad)
        for k in range(width):
            mark[k] = 0
        for i in range(n):
            if beam_r0[i] <= row <= beam_r1[i]:
                k = beam_off[i] + row - beam_r0[i]
                b0 = span[k, 0] - lo
                m0 = np.uint64(b0)
                f0 = span[k, 2] - lo
                f1 = span[k, 3] - lo
                # 1 inside [f0, f1], 2 (occupied) elsewhere in [c0, c1]; max(): occupied wins. The loop runs to
                # a multiple of 32 (no scalar remainder); past c1 it takes max with 0, a no-op.
                b1 = span[k, 1] - lo
                for j in range(np.uint64((max(0, b1 - b0 + 1) + 31) & ~31)):
                    kk = b0 + np.int64(j)
                    val = np.int32(1) if f0 <= kk <= f1 else np.int32(2)
                    mark[m0 + j] = max(mark[m0 + j], val if kk <= b1 else np.int32(0))
        urow = np.uint64(row)
        ulo = np.uint64(lo)
        # Three branch-free loops over the row's span (few arrays each, so they vectorise); unmarked cells
        # keep their values.
        for k in range(width):
            col = ulo + k
            mk = mark[k]
            l0 = logodds[urow, col]
            lv = min(lmax, max(lmin, l0 + (lh if mk == 2 else lm)))
            logodds[urow, col] = lv if mk != 0 else l0
        if pade:
            for k in range(width):
                col = ulo + k
                t = _half_tanh_pade(logodds[urow, col])
                values[urow, col] = t if mark[k] != 0 else values[urow, col]
        else:
            for k in range(width):
                col = ulo + k
                t = _half_tanh(logodds[urow, col], p2)
                values[urow, col] = t if mark[k] != 0 else values[urow, col]
        cnt = 0
        for k in range(width):
            col = ulo + k
            marked = mark[k] != 0
            observed[urow, col] = observed[urow, col] | marked
            cnt += int(marked)
        n_updated += cnt
    return n_updated
