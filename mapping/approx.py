"""Fitted polynomial approximations the ring kernels (:mod:`mapping.kernels`) evaluate instead of ``exp``,
``atan2`` and ``tanh``: fitting and checking in Python, once per set of model parameters (cached), and the
numba evaluators, branch-free so the kernels' loops vectorise.

* :func:`gaussian_coefficients` — for the Gaussian model: the beam's angular Gaussian as a polynomial in
  ``z = sin²φ`` (the fast path, used where it is accurate enough), ``φ²`` as ``q·R(q)`` with
  ``q = tan²(φ/2)`` (any half-width below π/2) and ``exp(−x)`` as ``P(x/32)³²``; each fit's error is checked
  against its tolerance when it is made.
* :func:`half_tanh_coefficients`, :func:`half_tanh`, :func:`half_tanh_pade` — ``tanh(l/2)`` for the log-odds
  model's [-1, 1] values.

Coefficients reach the evaluators as tuples (registers): read from an array inside a loop they stop
vectorisation. The module docstring of :mod:`mapping.kernels` gives the errors and costs measured.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import numba
import numpy as np
import numpy.typing as npt
from numpy.polynomial import Chebyshev, Polynomial

# Fast-math without "nnan"/"ninf": the kernels' NaN test on each reading must survive.
FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}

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
# Layout of the coefficient array handed to mapping.kernels.paint_gaussian_ring (lowest degree first in each block).
OFF_PHI = _N_FAST
OFF_EXP64 = OFF_PHI + _N_PHI
OFF_EXP32 = OFF_EXP64 + _N_EXP64
N_COEFFICIENTS = OFF_EXP32 + _N_EXP32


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
    """Everything :func:`mapping.kernels.paint_gaussian_ring` needs besides the grid and the readings."""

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
    """Fit the polynomials of :func:`mapping.kernels.paint_gaussian_ring` for a beam half-width and the model's sigmas.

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
    # Slightly past the edge: cells on it count as inside (mapping.kernels._EDGE).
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


@numba.njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def expneg64(x: float, e: tuple[float, ...]) -> float:
    """``exp(−x)`` for ``x`` clamped to ``[0, EXP_CLAMP]``, float64: ``P(x/32)³²``.

    Coefficients come as a tuple (registers): read from an array inside a loop they stop vectorisation.
    """
    u = min(max(x, 0.0), EXP_CLAMP) * (1.0 / 32.0)
    p: float = poly9(u, e)
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    return p * p


@numba.njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def poly6(z: Any, c: tuple[Any, ...]) -> Any:
    """Degree-6 power series (lowest first) by Horner's rule, in the precision of its arguments (float or
    np.float32: numba compiles one version per type)."""
    return (((((c[6] * z + c[5]) * z + c[4]) * z + c[3]) * z + c[2]) * z + c[1]) * z + c[0]


@numba.njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def poly9(q: Any, c: tuple[Any, ...]) -> Any:
    """Degree-9 power series (lowest first) by Horner's rule, in the precision of its arguments (as :func:`poly6`)."""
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


@numba.njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def expneg32(x: np.float32, e: tuple[np.float32, ...]) -> np.float32:
    """``exp(−x)`` for ``x`` clamped to ``[0, EXP_CLAMP]``, float32, branch-free: ``P(x/32)³²``."""
    u = min(max(x, np.float32(0.0)), np.float32(EXP_CLAMP)) * np.float32(1.0 / 32.0)
    p: np.float32 = poly6(u, e)
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    return p * p


@functools.lru_cache(maxsize=1)
def half_tanh_coefficients() -> npt.NDArray[np.float64]:
    """Coefficients (7, lowest first) of the polynomial for ``2^−f`` on ``[0, 1]`` used by :func:`half_tanh`."""
    return chebyshev_fit(lambda f: np.exp2(-f), 0.0, 1.0, 6)


@numba.njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def half_tanh(lv: np.float32, p: tuple[np.float32, ...]) -> np.float32:
    """``tanh(l / 2)`` in float32, branch-free: ``±(1 − y) / (1 + y)`` with ``y = e^−|l| = 2^−n · 2^−f``.

    ``n = ⌊|l| log2 e⌋``, ``2^−f`` by the polynomial ``p``; with ``S = 2^n`` the value is ``(S − P) / (S + P)``.
    ``|l|`` is clamped to 20 (``tanh(10)`` rounds to 1 in float32).
    """
    x = min(abs(lv), np.float32(20.0)) * np.float32(1.4426950408889634)
    n = np.int32(x)
    f = x - np.float32(n)
    q: np.float32 = poly6(f, p)
    s = np.float32(np.int32(1) << n)
    t = (s - q) / (s + q)
    return t if lv >= np.float32(0.0) else -t


PADE_MAX_L = 5.0
"""Up to this ``|l|`` ``tanh(l / 2)`` is computed by :func:`half_tanh_pade`, beyond by :func:`half_tanh`."""


@numba.njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def half_tanh_pade(lv: np.float32) -> np.float32:
    """``tanh(l / 2)`` by the [7/6] Padé approximant of ``tanh y`` (Lambert's continued fraction), float32.

    Error < 1.4e-7 for ``|l| <= PADE_MAX_L`` (2.3e-9 for OctoMap's default clamp, ``|l| <= 3.5``).
    """
    y = lv * np.float32(0.5)
    y2 = y * y
    num = ((y2 + np.float32(378.0)) * y2 + np.float32(17325.0)) * y2 + np.float32(135135.0)
    den = ((np.float32(28.0) * y2 + np.float32(3150.0)) * y2 + np.float32(62370.0)) * y2 + np.float32(135135.0)
    return y * num / den
