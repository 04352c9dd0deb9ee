"""2-D ray casting and clearance against wall segments and cylinders (numba kernels).

Surfaces are packed once per world by :func:`pack_world` into plain arrays so every kernel call is
allocation-free: ``segs`` (N, 4) ``x0, y0, x1, y1``, ``seg_mat`` (N,) int8, ``cyls`` (M, 3)
``cx, cy, r``, ``cyl_mat`` (M,) int8. Materials are indices into :data:`drivers.sim.world.MATERIALS`
(0 smooth, 1 styrofoam). Surface ids: segments are ``0..N-1``, cylinder j is ``N + j``; -1 = no hit.

All lengths are metres, angles radians, world frame (x right, y up, CCW positive). Kernels are
``@njit(cache=True)`` so the first call in a fresh environment compiles (a few seconds) and later
processes load the cached machine code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numba import njit

from drivers.sim.world import MATERIALS, World

NO_HIT = -1


@dataclass(frozen=True, slots=True)
class PackedWorld:
    """A world's obstacles as contiguous arrays for the kernels (see module docstring)."""

    segs: npt.NDArray[np.float64]
    seg_mat: npt.NDArray[np.int8]
    cyls: npt.NDArray[np.float64]
    cyl_mat: npt.NDArray[np.int8]

    @property
    def n_surfaces(self) -> int:
        return int(self.segs.shape[0] + self.cyls.shape[0])


def pack_world(world: World) -> PackedWorld:
    """Pack ``world``'s walls and cylinders into kernel arrays (done once per simulated robot)."""
    segs, seg_mat = world.segment_array()
    cyls = np.asarray([(c.center[0], c.center[1], c.radius) for c in world.cylinders], dtype=np.float64)
    cyl_mat = np.asarray([MATERIALS.index(c.material) for c in world.cylinders], dtype=np.int8)
    return PackedWorld(
        segs=np.ascontiguousarray(segs, dtype=np.float64),
        seg_mat=np.ascontiguousarray(seg_mat, dtype=np.int8),
        cyls=np.ascontiguousarray(cyls.reshape(-1, 3)),
        cyl_mat=np.ascontiguousarray(cyl_mat.reshape(-1)),
    )


@njit(cache=True, inline="always")
def _ray_line(  # noqa: PLR0917 - numba kernel: flat positional arguments
    ox: float, oy: float, dx: float, dy: float, x0: float, y0: float, ex: float, ey: float
) -> tuple[float, float]:  # pragma: no cover - compiled
    """Where the ray ``o + t d`` crosses the line ``p0 + u e``: ``(t, u)``; ``(inf, -1)`` if they are parallel.

    The caller decides which ``t`` and ``u`` count (a segment is ``0 <= u <= 1``); ``t = inf`` with ``u = -1``
    fails every such test, so a parallel line is simply never hit.
    """
    den = dx * ey - dy * ex
    if den == 0.0:
        return math.inf, -1.0
    wx = x0 - ox
    wy = y0 - oy
    return (wx * ey - wy * ex) / den, (wx * dy - wy * dx) / den


@njit(cache=True)
def cast_ray(  # noqa: PLR0917 - numba kernel: flat positional arguments
    ox: float,
    oy: float,
    dx: float,
    dy: float,
    segs: npt.NDArray[np.float64],
    cyls: npt.NDArray[np.float64],
    t_min: float,
    t_max: float,
) -> tuple[float, float, float, int]:  # pragma: no cover - compiled
    """First surface hit by the ray ``o + t d`` (``d`` a unit vector) with ``t_min < t <= t_max``.

    Returns ``(t, nx, ny, surface_id)``: the hit distance, the unit surface normal at the hit oriented
    against the ray (``n . d <= 0``), and the surface id; ``(inf, 0, 0, -1)`` if nothing is hit.
    """
    best_t = math.inf
    bnx = 0.0
    bny = 0.0
    best_id = -1
    for i in range(segs.shape[0]):
        x0 = segs[i, 0]
        y0 = segs[i, 1]
        ex = segs[i, 2] - x0
        ey = segs[i, 3] - y0
        # parallel: a grazing ray sees no echo from this segment (t = inf is never taken)
        t, u = _ray_line(ox, oy, dx, dy, x0, y0, ex, ey)
        if t > t_min and t <= t_max and t < best_t and 0.0 <= u <= 1.0:
            best_t = t
            L = math.sqrt(ex * ex + ey * ey)
            nx = -ey / L
            ny = ex / L
            if nx * dx + ny * dy > 0.0:
                nx = -nx
                ny = -ny
            bnx = nx
            bny = ny
            best_id = i
    n_seg = segs.shape[0]
    for j in range(cyls.shape[0]):
        cx = cyls[j, 0] - ox
        cy = cyls[j, 1] - oy
        r = cyls[j, 2]
        b = cx * dx + cy * dy
        c = cx * cx + cy * cy - r * r
        disc = b * b - c
        if disc < 0.0:
            continue
        s = math.sqrt(disc)
        t = b - s
        if t <= t_min:
            t = b + s  # origin inside the cylinder: the far wall (only matters for t_min < 0)
        if t > t_min and t <= t_max and t < best_t:
            best_t = t
            hx = ox + t * dx - cyls[j, 0]
            hy = oy + t * dy - cyls[j, 1]
            nx = hx / r
            ny = hy / r
            if nx * dx + ny * dy > 0.0:
                nx = -nx
                ny = -ny
            bnx = nx
            bny = ny
            best_id = n_seg + j
    return best_t, bnx, bny, best_id


@njit(cache=True)
def surface_material(
    surface_id: int, seg_mat: npt.NDArray[np.int8], cyl_mat: npt.NDArray[np.int8]
) -> int:  # pragma: no cover - compiled
    """Material index of a surface id (-1 for no hit)."""
    if surface_id < 0:
        return -1
    if surface_id < seg_mat.shape[0]:
        return int(seg_mat[surface_id])
    return int(cyl_mat[surface_id - seg_mat.shape[0]])


@njit(cache=True)
def cast_rays(  # noqa: PLR0917 - numba kernel: flat positional arguments
    ox: npt.NDArray[np.float64],
    oy: npt.NDArray[np.float64],
    angle: npt.NDArray[np.float64],
    segs: npt.NDArray[np.float64],
    seg_mat: npt.NDArray[np.int8],
    cyls: npt.NDArray[np.float64],
    cyl_mat: npt.NDArray[np.int8],
    t_max: float,
) -> tuple[
    npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.int8], npt.NDArray[np.int64]
]:  # pragma: no cover - compiled
    """Vectorised :func:`cast_ray` for rays from ``(ox[i], oy[i])`` at world ``angle[i]``.

    Returns ``(dist, incidence, material, surface_id)`` arrays: hit distance (``inf`` if none within
    ``t_max``), incidence angle between the ray and the surface normal in [0, pi/2] (0 = head-on),
    material index (-1 if none) and surface id (-1 if none).
    """
    n = angle.shape[0]
    dist = np.empty(n)
    inc = np.empty(n)
    mat = np.empty(n, dtype=np.int8)
    sid = np.empty(n, dtype=np.int64)
    for i in range(n):
        dx = math.cos(angle[i])
        dy = math.sin(angle[i])
        t, nx, ny, s = cast_ray(ox[i], oy[i], dx, dy, segs, cyls, 0.0, t_max)
        dist[i] = t
        sid[i] = s
        if s >= 0:
            c = -(nx * dx + ny * dy)
            inc[i] = math.acos(min(1.0, max(-1.0, c)))
            mat[i] = surface_material(s, seg_mat, cyl_mat)
        else:
            inc[i] = math.nan
            mat[i] = -1
    return dist, inc, mat, sid


@njit(cache=True)
def clearance(
    px: float, py: float, segs: npt.NDArray[np.float64], cyls: npt.NDArray[np.float64]
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """Distance from the point ``(px, py)`` to the nearest surface, and that nearest surface point.

    Returns ``(distance_m, qx, qy)``; inside a cylinder the distance is negative. ``(inf, nan, nan)``
    for an empty world.
    """
    best = math.inf
    qx = math.nan
    qy = math.nan
    for i in range(segs.shape[0]):
        x0 = segs[i, 0]
        y0 = segs[i, 1]
        ex = segs[i, 2] - x0
        ey = segs[i, 3] - y0
        L2 = ex * ex + ey * ey
        t = 0.0
        if L2 > 0.0:
            t = ((px - x0) * ex + (py - y0) * ey) / L2
            t = min(1.0, max(0.0, t))
        cx = x0 + t * ex
        cy = y0 + t * ey
        d = math.sqrt((px - cx) ** 2 + (py - cy) ** 2)
        if d < best:
            best = d
            qx = cx
            qy = cy
    for j in range(cyls.shape[0]):
        vx = px - cyls[j, 0]
        vy = py - cyls[j, 1]
        dc = math.sqrt(vx * vx + vy * vy)
        d = dc - cyls[j, 2]
        if d < best:
            best = d
            if dc > 0.0:
                qx = cyls[j, 0] + vx / dc * cyls[j, 2]
                qy = cyls[j, 1] + vy / dc * cyls[j, 2]
            else:
                qx = cyls[j, 0] + cyls[j, 2]
                qy = cyls[j, 1]
    return best, qx, qy


@njit(cache=True)
def contact_angles(
    px: float,
    py: float,
    radius: float,
    segs: npt.NDArray[np.float64],
    cyls: npt.NDArray[np.float64],
) -> npt.NDArray[np.float64]:  # pragma: no cover - compiled
    """World angles (from the point) of every surface closer than ``radius`` to ``(px, py)``.

    One angle per touching segment or cylinder (a robot in a corner touches two walls).
    """
    out = np.empty(segs.shape[0] + cyls.shape[0])
    k = 0
    for i in range(segs.shape[0]):
        x0 = segs[i, 0]
        y0 = segs[i, 1]
        ex = segs[i, 2] - x0
        ey = segs[i, 3] - y0
        L2 = ex * ex + ey * ey
        t = 0.0
        if L2 > 0.0:
            t = min(1.0, max(0.0, ((px - x0) * ex + (py - y0) * ey) / L2))
        cx = x0 + t * ex - px
        cy = y0 + t * ey - py
        if cx * cx + cy * cy < radius * radius:
            out[k] = math.atan2(cy, cx)
            k += 1
    for j in range(cyls.shape[0]):
        vx = cyls[j, 0] - px
        vy = cyls[j, 1] - py
        if math.sqrt(vx * vx + vy * vy) - cyls[j, 2] < radius:
            out[k] = math.atan2(vy, vx)
            k += 1
    return out[:k]


@njit(cache=True)
def _ray_circle(  # noqa: PLR0917 - numba kernel: flat positional arguments
    px: float, py: float, dx: float, dy: float, cx: float, cy: float, r: float
) -> float:  # pragma: no cover - compiled
    """Distance along the unit ray to the circle (0 if starting inside, inf if missed)."""
    vx = cx - px
    vy = cy - py
    b = vx * dx + vy * dy
    c = vx * vx + vy * vy - r * r
    disc = b * b - c
    if disc < 0.0:
        return math.inf
    t = b - math.sqrt(disc)
    if t < 0.0:
        return 0.0 if c < 0.0 else math.inf  # inside: already touching; behind: never
    return t


@njit(cache=True)
def sweep_disk(  # noqa: PLR0917 - numba kernel: flat positional arguments
    px: float,
    py: float,
    dx: float,
    dy: float,
    radius: float,
    segs: npt.NDArray[np.float64],
    cyls: npt.NDArray[np.float64],
) -> float:  # pragma: no cover - compiled
    """How far a disk of ``radius`` centred at ``(px, py)`` can move along the unit vector ``(dx, dy)``
    before touching a segment or cylinder (exact: the centre's ray against each obstacle grown by the
    radius -- capsules around segments, larger circles for cylinders). ``inf`` if never; 0 if touching."""
    best = math.inf
    for i in range(segs.shape[0]):
        x0 = segs[i, 0]
        y0 = segs[i, 1]
        x1 = segs[i, 2]
        y1 = segs[i, 3]
        best = min(best, _ray_circle(px, py, dx, dy, x0, y0, radius))
        best = min(best, _ray_circle(px, py, dx, dy, x1, y1, radius))
        ex = x1 - x0
        ey = y1 - y0
        L = math.sqrt(ex * ex + ey * ey)
        if L == 0.0:
            continue
        nx = -ey / L * radius
        ny = ex / L * radius
        for s in (-1.0, 1.0):
            t, u = _ray_line(px, py, dx, dy, x0 + s * nx, y0 + s * ny, ex, ey)
            if t >= 0.0 and 0.0 <= u <= 1.0 and t < best:
                best = t
    for j in range(cyls.shape[0]):
        best = min(best, _ray_circle(px, py, dx, dy, cyls[j, 0], cyls[j, 1], cyls[j, 2] + radius))
    return best
