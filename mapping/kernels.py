"""Numba kernels that paint a whole ring of range readings into a grid in one call.

The polynomial approximations they evaluate are fitted in :mod:`mapping.approx`.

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
  column factors and one of the row factors (computed with
  :func:`mapping.approx.expneg64`), so it costs one contiguous load and a multiplication per cell;
* the angular Gaussian ``exp(−b φ²)`` is a function of ``z = sin²φ = (across / d)²`` alone. Where a degree-6
  polynomial in ``z`` reproduces it to :data:`mapping.approx.FAST_ANGULAR_TOL` over the beam
  (``z ≤ sin² half_width``; checked when the coefficients are made,
  :func:`mapping.approx.gaussian_coefficients` — the defaults pass with an error of about 1e-7), a cell costs
  one division and the polynomial: the *fast path*. Otherwise (wide beams with a narrow angular sigma) the
  *general path* takes ``φ² = q·R(q)`` with ``q = tan²(φ/2) = (across / (d + along))²`` (a degree-9
  polynomial, accurate to < 4e-8 rad² for any half-width below π/2, because ``q < 1``) and a vectorisable
  ``exp(−x)``: a polynomial for ``exp(−x/32)`` squared five times, ``x`` clamped to [0, 20]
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
< 2e-7): a Padé approximant for the usual clamps (:func:`mapping.approx.half_tanh_pade`, ``|l| <= 5``), else
``exp`` by a polynomial (:func:`mapping.approx.half_tanh`). The same 6 m ring takes about 0.16 ms (the two-pass
int8-mark version, which visited every beam's cells twice with a data-dependent branch per cell, about 0.8 ms).

Arguments are plain scalars and arrays (numba cannot take the dataclasses): ``values`` float32 (rows, cols),
``observed`` bool, same shape; ``ox, oy`` the world position of the lower-left corner of cell (0, 0),
``res`` the cell size, metres; the pose ``px, py, ptheta``; ``ranges``/``bearings`` float64 of equal length.
All positional (numba has no keyword-only arguments worth the trouble here), hence the PLR0917 waivers.
Kernels use ``error_model="numpy"`` (no ``ZeroDivisionError`` checks, which would stop vectorisation; every
division has a non-zero divisor by construction) and fast-math without ``nnan``/``ninf``.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

from mapping.approx import (
    FASTMATH,
    OFF_EXP32,
    OFF_EXP64,
    OFF_PHI,
    PADE_MAX_L,
    expneg32,
    expneg64,
    half_tanh,
    half_tanh_pade,
    poly6,
    poly9,
)

# Cell centres this close (in cells) outside a beam's edge still count as inside: the boundary is inclusive,
# and this keeps e.g. the sensor's own cell in its beam whatever the rounding of the span arithmetic.
_EDGE = 1e-6

@numba.njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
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


@numba.njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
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


@numba.njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
def _col_bounds(  # noqa: PLR0917
    sx: float, lo: float, hi: float, ox: float, res: float, cols: int
) -> tuple[int, int]:
    c0 = max(0, math.ceil((sx + lo - ox) / res - 0.5 - _EDGE))
    c1 = min(cols - 1, math.floor((sx + hi - ox) / res - 0.5 + _EDGE))
    return c0, c1


@numba.njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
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


@numba.njit(cache=True, inline="always", fastmath=FASTMATH, error_model="numpy")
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


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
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
    p = OFF_PHI
    c_phi = (f32(coef[p]), f32(coef[p + 1]), f32(coef[p + 2]), f32(coef[p + 3]), f32(coef[p + 4]),
             f32(coef[p + 5]), f32(coef[p + 6]), f32(coef[p + 7]), f32(coef[p + 8]), f32(coef[p + 9]))
    p = OFF_EXP32
    c_exp = (f32(coef[p]), f32(coef[p + 1]), f32(coef[p + 2]), f32(coef[p + 3]), f32(coef[p + 4]),
             f32(coef[p + 5]), f32(coef[p + 6]))
    p = OFF_PHI
    c_phi64 = (coef[p], coef[p + 1], coef[p + 2], coef[p + 3], coef[p + 4], coef[p + 5], coef[p + 6], coef[p + 7],
               coef[p + 8], coef[p + 9])
    p = OFF_EXP64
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
            tab_x[j] = np.float32(expneg64(a * dxj * dxj, e64))
        for j in range(np.uint64(r1 - r0 + 1)):
            dyj = y0 + (r0 + np.int64(j)) * res
            tab_y[j] = expneg64(a * dyj * dyj, e64)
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
                        val = amp_row * tab_x[ut0 + k] * poly6(z, c_fast)
                        delta[k] = val if k < un else np.float32(0.0)
                else:
                    for k in range(npad):
                        dx = dx0 + np.float32(k) * res32
                        across = uxdy - uy32 * dx
                        along = ux32 * dx + uydy
                        d2 = dx * dx + dy2
                        w = math.sqrt(d2) + along
                        q = across * across / max(w * w, tiny)  # tan^2(phi / 2)
                        ang = expneg32(b_free32 * q * poly9(q, c_phi), c_exp)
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
                    gain = occ_amp * expneg64(dr * dr * inv_r2 + b_occ * bq * poly9(bq, c_phi64), e64)
                    values[row, bc] = min(1.0, values[row, bc] + gain)
                    observed[row, bc] = True


# --- the log-odds model ---------------------------------------------------------------------------------------


@numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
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
                t = half_tanh_pade(logodds[urow, col])
                values[urow, col] = t if mark[k] != 0 else values[urow, col]
        else:
            for k in range(width):
                col = ulo + k
                t = half_tanh(logodds[urow, col], p2)
                values[urow, col] = t if mark[k] != 0 else values[urow, col]
        cnt = 0
        for k in range(width):
            col = ulo + k
            marked = mark[k] != 0
            observed[urow, col] = observed[urow, col] | marked
            cnt += int(marked)
        n_updated += cnt
    return n_updated
