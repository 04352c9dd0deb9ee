"""Numba kernels that paint a whole ring of range readings into a grid in one call.

Each reading's work is bounded to its beam: for every grid row crossed by the beam's sector, the span of
columns whose centres lie inside the sector is computed in closed form (the sector is the intersection of a
disc and two half-planes, all convex, so each row meets it in one interval), and only those cells are
visited. The same closed form splits the span into the free part (inside the smaller disc ``d < free_end``)
and the obstacle band on either side, so the inner loops have no per-cell branching. A cell is visited at
most once per reading. Geometry and formulas are documented in :mod:`mapping.sensor_models`.

Speed: the Gaussians are read from small lookup tables (:func:`gaussian_tables`) instead of calling
``exp``/``atan2`` per cell — the free region (the bulk of every beam) costs a few multiplications, one
division and two table reads per cell. Tables are indexed by squared quantities, so no square root is taken
in the free region; the angle off the beam axis is ``asin(across / d)``, exact up to the table step (at the
default parameters a ring differs from exact ``exp``/``atan2`` by < 2e-4 per cell, see the tests). The
obstacle band (a few cells per row) uses ``exp``. About 4 ns per cell on the development machine.

Arguments are plain scalars and arrays (numba cannot take the dataclasses): ``values`` float32 (rows, cols),
``observed`` bool, same shape; ``ox, oy`` the world position of the lower-left corner of cell (0, 0),
``res`` the cell size, metres; the pose ``px, py, ptheta``; ``ranges``/``bearings`` float64 of equal length.
All positional (numba has no keyword-only arguments worth the trouble here), hence the PLR0917 waivers.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

TABLE_SIZE = 4096
# Cell centres this close (in cells) outside a beam's edge still count as inside: the boundary is inclusive,
# and this keeps e.g. the sensor's own cell in its beam whatever the rounding of the span arithmetic.
_EDGE = 1e-6


def gaussian_tables(
    half_width_rad: float, free_radial_sigma_frac: float, free_angular_sigma_rad: float, occ_angular_sigma_rad: float
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.float32], float]:
    """Lookup tables for :func:`paint_gaussian_ring`: ``(free_radial, free_angular, occ_angular, s2_scale)``.

    ``free_radial[k]`` is ``exp(-½ u² / frac²)`` at ``u² = (k + ½) / K`` (``u = d / L``, the distance as a
    fraction of the free length); the angular tables hold ``exp(-½ (asin s / σ)²)`` at
    ``s² = (k + ½) / s2_scale``, covering ``s ∈ [0, sin(half_width)]``.
    """
    k = (np.arange(TABLE_SIZE, dtype=np.float64) + 0.5) / TABLE_SIZE
    free_radial = np.exp(-0.5 * k / (free_radial_sigma_frac * free_radial_sigma_frac))
    s2_max = math.sin(half_width_rad) ** 2 * 1.0001
    phi = np.arcsin(np.sqrt(np.minimum(k * s2_max, 1.0)))
    free_angular = np.exp(-0.5 * (phi / free_angular_sigma_rad) ** 2)
    occ_angular = np.exp(-0.5 * (phi / occ_angular_sigma_rad) ** 2)
    return (
        free_radial.astype(np.float32), free_angular.astype(np.float32), occ_angular.astype(np.float32),
        TABLE_SIZE / s2_max,
    )


@numba.njit(cache=True, inline="always")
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


@numba.njit(cache=True, inline="always")
def _row_bounds(sy: float, reach: float, oy: float, res: float, rows: int) -> tuple[int, int]:
    r0 = max(0, math.ceil((sy - reach - oy) / res - 0.5 - _EDGE))
    r1 = min(rows - 1, math.floor((sy + reach - oy) / res - 0.5 + _EDGE))
    return r0, r1


@numba.njit(cache=True, inline="always")
def _col_bounds(  # noqa: PLR0917
    sx: float, lo: float, hi: float, ox: float, res: float, cols: int
) -> tuple[int, int]:
    c0 = max(0, math.ceil((sx + lo - ox) / res - 0.5 - _EDGE))
    c1 = min(cols - 1, math.floor((sx + hi - ox) / res - 0.5 + _EDGE))
    return c0, c1


@numba.njit(cache=True, inline="always")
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


@numba.njit(cache=True, inline="always")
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


# Fast-math without "nnan"/"ninf": the NaN test on each reading must survive.
@numba.njit(cache=True, fastmath={"nsz", "arcp", "contract", "afn", "reassoc"})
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
    tab_free_radial: npt.NDArray[np.float32],
    tab_free_ang: npt.NDArray[np.float32],
    tab_occ_ang: npt.NDArray[np.float32],
    s2_scale: float,
) -> None:
    """Paper 000's Gaussian model for a ring of readings (in place); tables from :func:`gaussian_tables`."""
    rows, cols = values.shape
    kmax = np.int32(tab_free_ang.shape[0] - 1)
    n_rad = float(tab_free_radial.shape[0])
    inv_r2 = 0.5 / (sigma_r * sigma_r)
    free_amp32 = np.float32(free_amp)
    s2_scale32 = np.float32(s2_scale)
    k_rad = np.empty(cols, dtype=np.int32)
    k_ang = np.empty(cols, dtype=np.int32)
    for i in range(ranges.shape[0]):
        r = ranges[i]
        if not r > 0.0:  # NaN or non-positive: no reading
            continue
        sx, sy, e1x, e1y, e2x, e2y, reach, free_end, ux, uy, hit = _beam(
            r, bearings[i], px, py, ptheta, ring_r, max_range, half_width, thick
        )
        free_len = r if hit else max_range
        u2_scale = np.float32(n_rad / (free_len * free_len))
        r0, r1 = _row_bounds(sy, reach, oy, res, rows)
        for row in range(r0, r1 + 1):
            dy, c0, c1, f0, f1 = _spans(row, oy, res, sx, sy, ox, cols, reach, free_end, e1x, e1y, e2x, e2y)
            if c1 < c0:
                continue
            x0 = ox + 0.5 * res - sx
            vrow = values[row]
            orow = observed[row]
            # Free part: -A * radial(d) * angular(phi). Table indices first, in float32 and branch-free so the
            # loop vectorises; then the gathers.
            dy32 = np.float32(dy)
            dy2 = dy32 * dy32
            uxdy = np.float32(ux * dy)
            uy32 = np.float32(uy)
            for col in range(f0, f1 + 1):
                dx = np.float32(x0 + col * res)
                d2 = dx * dx + dy2
                across = uxdy - uy32 * dx
                s2 = across * across / max(d2, np.float32(1e-30))
                k_rad[col] = min(kmax, np.int32(d2 * u2_scale))
                k_ang[col] = min(kmax, np.int32(s2 * s2_scale32))
            for col in range(f0, f1 + 1):
                delta = free_amp32 * tab_free_radial[k_rad[col]] * tab_free_ang[k_ang[col]]
                vrow[col] = max(np.float32(-1.0), vrow[col] - delta)
                orow[col] = True
            if not hit:
                continue
            # Obstacle band: the cells of [c0, c1] outside [f0, f1].
            for part in range(2):
                if part == 0:
                    b0, b1 = c0, (f0 - 1 if f1 >= f0 else c1)
                else:
                    b0, b1 = (f1 + 1 if f1 >= f0 else c1 + 1), c1
                for col in range(b0, b1 + 1):
                    bdx = x0 + col * res
                    bd2 = bdx * bdx + dy * dy
                    dr = math.sqrt(bd2) - r
                    b_across = ux * dy - uy * bdx
                    bs2 = b_across * b_across / max(bd2, 1e-18)
                    ka = min(int(kmax), int(bs2 * s2_scale))
                    vrow[col] = min(1.0, vrow[col] + occ_amp * math.exp(-dr * dr * inv_r2) * tab_occ_ang[ka])
                    orow[col] = True


def half_tanh_table(l_min: float, l_max: float) -> npt.NDArray[np.float64]:
    """``tanh(l / 2)`` at ``TABLE_SIZE`` evenly spaced ``l`` from ``l_min`` to ``l_max`` (both included)."""
    return np.tanh(0.5 * np.linspace(l_min, l_max, TABLE_SIZE))


@numba.njit(cache=True)
def paint_logodds_ring(  # noqa: PLR0917
    values: npt.NDArray[np.float32],
    observed: npt.NDArray[np.bool_],
    logodds: npt.NDArray[np.float32],
    marks: npt.NDArray[np.int8],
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
    tanh_tab: npt.NDArray[np.float64],
) -> int:
    """OctoMap-style update for a ring (in place); each cell at most once per ring, occupied beating free.

    ``marks`` (int8, grid shape) must be all zero on entry and is left all zero. Pass 1 marks every cell of
    the ring's beams 1 (free) or 2 (occupied, which wins); pass 2 walks the same beams again and updates each
    marked cell once, clearing its mark so a later beam over the same cell skips it. Returns the number of
    cells updated. ``tanh_tab`` comes from :func:`half_tanh_table` for the same ``l_min``/``l_max``.
    """
    rows, cols = values.shape
    n = ranges.shape[0]
    kmax = tanh_tab.shape[0] - 2
    tab_scale = (tanh_tab.shape[0] - 1) / (l_max - l_min)
    for i in range(n):
        r = ranges[i]
        if not r > 0.0:
            continue
        sx, sy, e1x, e1y, e2x, e2y, reach, free_end, _, _, hit = _beam(
            r, bearings[i], px, py, ptheta, ring_r, max_range, half_width, thick
        )
        r0, r1 = _row_bounds(sy, reach, oy, res, rows)
        for row in range(r0, r1 + 1):
            _, c0, c1, f0, f1 = _spans(row, oy, res, sx, sy, ox, cols, reach, free_end, e1x, e1y, e2x, e2y)
            if c1 < c0:
                continue
            mrow = marks[row]
            for col in range(f0, f1 + 1):
                mrow[col] = max(mrow[col], np.int8(1))
            if not hit:
                continue
            for col in range(c0, f0 if f1 >= f0 else c1 + 1):
                mrow[col] = 2
            for col in range(f1 + 1 if f1 >= f0 else c1 + 1, c1 + 1):
                mrow[col] = 2
    n_updated = 0
    for i in range(n):
        r = ranges[i]
        if not r > 0.0:
            continue
        sx, sy, e1x, e1y, e2x, e2y, reach, free_end, _, _, hit = _beam(
            r, bearings[i], px, py, ptheta, ring_r, max_range, half_width, thick
        )
        r0, r1 = _row_bounds(sy, reach, oy, res, rows)
        for row in range(r0, r1 + 1):
            _, c0, c1, f0, f1 = _spans(row, oy, res, sx, sy, ox, cols, reach, free_end, e1x, e1y, e2x, e2y)
            if not hit:
                c0, c1 = f0, f1
            mrow = marks[row]
            lrow = logodds[row]
            vrow = values[row]
            orow = observed[row]
            for col in range(c0, c1 + 1):
                mark = mrow[col]
                if mark == 0:
                    continue
                lv = min(l_max, max(l_min, lrow[col] + (l_hit if mark == 2 else l_miss)))
                lrow[col] = lv
                # tanh(l / 2) by linear interpolation in a table (error < 1e-7, far cheaper than tanh).
                x = (lv - l_min) * tab_scale
                k = min(kmax, int(x))
                vrow[col] = tanh_tab[k] + (x - k) * (tanh_tab[k + 1] - tanh_tab[k])
                orow[col] = True
                mrow[col] = 0
                n_updated += 1
    return n_updated
