"""The simulated camera: real gray-scale images ray-cast from the world and the robot's true pose.

URL: ``sim://[WORLD]?width=320&height=240&height_m=0.75&tilt_deg=35&hfov_deg=60&noise=2.0&seed=0`` (also
``mount_x_m``, ``pan_deg``, ``wall_height_m``; defaults as in :class:`SimCameraParams`). ``WORLD`` is a built-in
world name or a world file, used only when the runtime does not pass the world itself; the robot's true pose
always comes from the simulator (``pose_fn``). Smaller images render proportionally faster (160x120: ~4x).

Model: a pinhole camera ``height_m`` above the floor, pitched down by ``tilt_deg``, ``hfov_deg`` wide, square
pixels, principal point at the image centre (the same geometry :mod:`drivers.vsonar` inverts), mounted
``mount_x_m`` ahead of the robot centre and panned by ``pan_deg``. Every pixel's ray is intersected with the
floor plane (z = 0), every wall segment (a vertical face ``wall_height_m`` tall) and every cylinder (as tall);
the nearest hit wins. The floor is mid-gray with a mild, deterministic texture fixed to world coordinates (value
noise from a fixed seed, so it does not crawl when the robot moves); floor marks are dark strips of their
width. Walls and cylinders have a shade per material, dimmed slightly at grazing incidence. Then a little
optical blur and Gaussian sensor noise.

Rendering happens only when a frame is asked for (:meth:`SimCamera.latest`, :meth:`SimCamera.capture`), never
in a thread, so a simulation running 30x faster than real time pays for exactly the frames it samples.
"""

from __future__ import annotations

import itertools
import math
import urllib.parse
from dataclasses import dataclass, field

import cv2
import numpy as np
import numpy.typing as npt
from numba import njit

from drivers.camera import Camera, PoseFn, parse_query
from drivers.clock import Clock
from drivers.errors import CameraError, WorldError
from drivers.sim.world import MATERIALS, World
from drivers.vsonar import CameraGeometry

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]

_TEXTURE_SIZE = 512  # a power of two; the texture tiles every _TEXTURE_SIZE * texture_cell_m (10.24 m at 2 cm)


@dataclass(frozen=True, slots=True)
class SimCameraParams:
    """Renderer settings. Gray levels are 0..255; ``wall_gray`` / ``cylinder_gray`` are per material in
    :data:`drivers.sim.world.MATERIALS` order (smooth, styrofoam)."""

    geometry: CameraGeometry = field(default_factory=CameraGeometry)
    width_px: int = 320
    height_px: int = 240
    mount_x_m: float = 0.0
    pan_deg: float = 0.0
    wall_height_m: float = 0.6
    floor_gray: float = 115.0
    floor_texture: float = 10.0  # amplitude (gray levels) of the floor texture
    vignetting: float = 0.15  # brightness lost in the image corners (lens falloff)
    texture_cell_m: float = 0.02
    mark_gray: float = 40.0
    wall_gray: tuple[float, float] = (185.0, 225.0)
    cylinder_gray: tuple[float, float] = (60.0, 210.0)
    sky_gray: float = 170.0
    noise: float = 2.0  # sensor noise standard deviation, gray levels
    optics_blur: bool = True
    seed: int = 0
    cull: bool = True  # skip primitives no ray can reach (a pure speed-up; False renders by brute force)

    def __post_init__(self) -> None:
        if self.width_px < 8 or self.height_px < 8:
            raise CameraError(f"sim camera image must be at least 8x8, got {self.width_px}x{self.height_px}")
        if not self.wall_height_m > 0:
            raise CameraError(f"sim camera wall_height_m must be > 0, got {self.wall_height_m}")
        if not 0 <= self.vignetting < 1:
            raise CameraError(f"sim camera vignetting must be in [0, 1), got {self.vignetting}")
        if self.noise < 0:
            raise CameraError(f"sim camera noise must be >= 0, got {self.noise}")
        if not self.texture_cell_m > 0:
            raise CameraError(f"sim camera texture_cell_m must be > 0, got {self.texture_cell_m}")


def camera_rays(geometry: CameraGeometry, width_px: int, height_px: int, pan_rad: float = 0.0) -> F64:
    """Unnormalised ray direction of every pixel in the robot frame (x forward, y left, z up): ``(H, W, 3)``."""
    f = geometry.focal_px(width_px)
    cx, cy = geometry.principal_point(width_px, height_px)
    x = (np.arange(width_px, dtype=np.float64) - cx) / f  # image right
    y = (np.arange(height_px, dtype=np.float64) - cy) / f  # image down
    yy, xx = np.meshgrid(y, x, indexing="ij")
    t = math.radians(geometry.tilt_deg)
    # forward axis (cos t, 0, -sin t), right axis (0, -1, 0), down axis (-sin t, 0, -cos t)
    fx = math.cos(t) - yy * math.sin(t)
    fy = -xx
    fz = -math.sin(t) - yy * math.cos(t)
    c, s = math.cos(pan_rad), math.sin(pan_rad)
    return np.ascontiguousarray(np.stack([c * fx - s * fy, s * fx + c * fy, fz], axis=-1))


@njit(cache=True, fastmath=True)
def _texture_at(tex: F32, u: float, v: float) -> float:
    mask = tex.shape[0] - 1  # the table side is a power of two: wrap with a mask (also for negatives)
    fu = math.floor(u)
    fv = math.floor(v)
    au = u - fu
    av = v - fv
    i0 = int(fu) & mask
    j0 = int(fv) & mask
    i1 = (i0 + 1) & mask
    j1 = (j0 + 1) & mask
    top = tex[i0, j0] * (1.0 - av) + tex[i0, j1] * av
    bot = tex[i1, j0] * (1.0 - av) + tex[i1, j1] * av
    return float(top * (1.0 - au) + bot * au)


@njit(cache=True)
def _column_candidates(  # noqa: PLR0917 - numba helper
        segs: F64, cam_x: float, cam_y: float, yaw: float, col_lo: F64, col_hi: F64,
        width: int) -> npt.NDArray[np.int64]:
    """Per image column, the segments its rays can meet: ``out[j, 0]`` = count, ``out[j, 1:1 + count]`` = indices.

    ``col_lo[j] .. col_hi[j]`` is the azimuth band (robot frame, radians, within (-pi/2, pi/2)) swept by column
    j's rays; a segment is a candidate when the arc it subtends from the camera overlaps that band. An empty
    ``col_lo`` disables the test (every segment is a candidate for every one of the ``width`` columns).
    """
    n_seg = segs.shape[0]
    out = np.zeros((width, n_seg + 1), dtype=np.int64)
    two_pi = 2.0 * math.pi
    lo = np.empty(n_seg)
    span = np.empty(n_seg)
    for k in range(n_seg):
        ax = segs[k, 0] - cam_x
        ay = segs[k, 1] - cam_y
        bx = segs[k, 2] - cam_x
        by = segs[k, 3] - cam_y
        cross = ax * by - ay * bx
        dot = ax * bx + ay * by
        a0 = math.atan2(ay, ax) - yaw
        sweep = math.atan2(cross, dot)  # signed angle from a to b, in (-pi, pi]
        if abs(cross) <= 1e-12 * (math.hypot(ax, ay) * math.hypot(bx, by) + 1e-300) and dot <= 0.0:
            lo[k] = 0.0  # the camera is on the segment: it may be seen in any direction
            span[k] = two_pi
            continue
        start = a0 if sweep >= 0.0 else a0 + sweep
        lo[k] = start - two_pi * math.floor((start + math.pi) / two_pi)  # wrap to [-pi, pi)
        span[k] = abs(sweep)
    pad = 1e-6
    for j in range(width):
        count = 0
        for k in range(n_seg):
            keep = True
            if col_lo.shape[0] > 0 and span[k] < two_pi:
                # overlap of [lo, lo + span] with [c0, c1] on the circle
                c0 = col_lo[j] - pad
                c1 = col_hi[j] + pad
                d = (c0 - lo[k]) % two_pi  # where the band starts, measured from the arc's start
                keep = d <= span[k] or d >= two_pi - (c1 - c0)
            if keep:
                count += 1
                out[j, count] = k
        out[j, 0] = count
    return out


@njit(cache=True, fastmath=True)
def _render_kernel(  # noqa: PLR0917 - numba kernels take plain positional arrays
        rays: F64, cam_x: float, cam_y: float, cam_h: float, yaw: float,
        segs: F64, seg_gray: F64, cyls: F64, cyl_gray: F64, marks: F64, mark_gray: float,
        floor_gray: float, tex: F32, tex_scale: float, tex_amp: float, wall_h: float,
        sky_gray: float, vignette: F32, col_lo: F64, col_hi: F64, out: F32) -> None:
    c = math.cos(yaw)
    s = math.sin(yaw)
    height, width = out.shape
    n_cyl = cyls.shape[0]
    n_mark = marks.shape[0]
    # per-frame segment terms relative to the camera
    swx = segs[:, 0] - cam_x
    swy = segs[:, 1] - cam_y
    sex = segs[:, 2] - segs[:, 0]
    sey = segs[:, 3] - segs[:, 1]
    cwe = swx * sey - swy * sex
    cand = _column_candidates(segs, cam_x, cam_y, yaw, col_lo, col_hi, width)
    n_cand = cand[:, 0]
    for i in range(height):
        for j in range(width):
            rx = rays[i, j, 0]
            ry = rays[i, j, 1]
            dz = rays[i, j, 2]
            dx = c * rx - s * ry
            dy = s * rx + c * ry
            best = np.inf
            kind = 0  # 0 sky, 1 floor, 2 wall, 3 cylinder
            hit = -1
            if dz < -1e-12:
                best = cam_h / -dz
                kind = 1
            # Hits must lie between the wall top and the floor: t in (t_lo, best). A ray that rises from above
            # the wall tops can hit nothing but the sky.
            if dz < 0.0:
                t_lo = max(1e-9, (cam_h - wall_h) / -dz)
            elif wall_h <= cam_h:
                t_lo = np.inf
            else:
                t_lo = 1e-9
            n_s = n_cand[j] if t_lo < best else 0
            for m in range(1, n_s + 1):
                k = cand[j, m]
                # ray P + t d meets segment A + u e where t = (w x e) / (d x e), u = (w x d) / (d x e), w = A - P;
                # compare numerators against den-scaled bounds, dividing only on a hit
                den = dx * sey[k] - dy * sex[k]
                num = cwe[k]
                unum = swx[k] * dy - swy[k] * dx
                if den < 0.0:
                    den = -den
                    num = -num
                    unum = -unum
                if den < 1e-15 or num <= t_lo * den or num >= best * den or unum < 0.0 or unum > den:
                    continue
                t = num / den
                z = cam_h + t * dz
                if z < 0.0 or z > wall_h:
                    continue
                best = t
                kind = 2
                hit = k
            a = dx * dx + dy * dy
            n_c = n_cyl if t_lo < best else 0
            for k in range(n_c):
                fx = cam_x - cyls[k, 0]
                fy = cam_y - cyls[k, 1]
                b = 2.0 * (fx * dx + fy * dy)
                cc = fx * fx + fy * fy - cyls[k, 2] * cyls[k, 2]
                if cc <= 0.0 or a < 1e-18:
                    continue  # camera inside the cylinder: ignore it
                disc = b * b - 4.0 * a * cc
                if disc < 0.0:
                    continue
                t = (-b - math.sqrt(disc)) / (2.0 * a)
                if t <= 1e-9 or t >= best:
                    continue
                z = cam_h + t * dz
                if z < 0.0 or z > wall_h:
                    continue
                best = t
                kind = 3
                hit = k
            hd = math.sqrt(a) + 1e-18
            if kind == 1:
                px = cam_x + best * dx
                py = cam_y + best * dy
                g = floor_gray + tex_amp * _texture_at(tex, px * tex_scale, py * tex_scale)
                for k in range(n_mark):
                    mx = marks[k, 2] - marks[k, 0]
                    my = marks[k, 3] - marks[k, 1]
                    ll = mx * mx + my * my
                    qx = px - marks[k, 0]
                    qy = py - marks[k, 1]
                    tt = 0.0 if ll < 1e-18 else min(1.0, max(0.0, (qx * mx + qy * my) / ll))
                    ox = qx - tt * mx
                    oy = qy - tt * my
                    if ox * ox + oy * oy <= marks[k, 4] * marks[k, 4]:
                        g = mark_gray + 0.5 * (g - floor_gray)
                        break
                out[i, j] = g * vignette[i, j]
            elif kind == 2:
                ex = segs[hit, 2] - segs[hit, 0]
                ey = segs[hit, 3] - segs[hit, 1]
                cos_inc = abs(-ey * dx + ex * dy) / (math.sqrt(ex * ex + ey * ey) * hd)
                out[i, j] = seg_gray[hit] * (0.8 + 0.2 * cos_inc) * vignette[i, j]
            elif kind == 3:
                nx = cam_x + best * dx - cyls[hit, 0]
                ny = cam_y + best * dy - cyls[hit, 1]
                cos_inc = abs(nx * dx + ny * dy) / (math.sqrt(nx * nx + ny * ny) * hd + 1e-18)
                out[i, j] = cyl_gray[hit] * (0.6 + 0.4 * cos_inc) * vignette[i, j]
            else:
                out[i, j] = sky_gray * vignette[i, j]


@njit(cache=True, fastmath=True)
def _finish_kernel(img: F32, noise: F32, offset: int, out: npt.NDArray[np.uint8]) -> None:
    """``out = clip(round(img + noise[offset:]), 0, 255)`` in one pass."""
    height, width = img.shape
    for i in range(height):
        base = offset + i * width
        for j in range(width):
            v = img[i, j] + noise[base + j] + 0.5
            out[i, j] = 0 if v < 0.0 else (255 if v >= 255.0 else np.uint8(v))


class SimRenderer:
    """Renders gray frames of one world with fixed parameters. Not thread-safe (one noise stream)."""

    def __init__(self, world: World, params: SimCameraParams | None = None) -> None:
        self.world = world
        self.params = p = params if params is not None else SimCameraParams()
        self._rays = camera_rays(p.geometry, p.width_px, p.height_px, math.radians(p.pan_deg))
        segs, mats = world.segment_array()
        self._segs = np.ascontiguousarray(segs, dtype=np.float64)
        self._seg_gray = np.asarray([p.wall_gray[int(m)] for m in mats], dtype=np.float64)
        self._cyls = np.asarray([(c.center[0], c.center[1], c.radius) for c in world.cylinders],
                                dtype=np.float64).reshape(-1, 3)
        self._cyl_gray = np.asarray([p.cylinder_gray[MATERIALS.index(c.material)] for c in world.cylinders],
                                    dtype=np.float64)
        marks: list[tuple[float, float, float, float, float]] = []
        for mark in world.floor_marks:
            pts = mark.points
            if len(pts) == 1:
                pts = (pts[0], pts[0])
            for (x0, y0), (x1, y1) in itertools.pairwise(pts):
                marks.append((x0, y0, x1, y1, mark.width_m / 2.0))
        self._marks = np.asarray(marks, dtype=np.float64).reshape(-1, 5)
        rng = np.random.default_rng(p.seed)
        # Value noise fixed to world coordinates, in [-1, 1]: fine grain (one cell) plus coarse blotches (~8
        # cells), baked into one table so the renderer does one bilinear lookup per floor pixel.
        n = _TEXTURE_SIZE

        def smooth_noise(sigma: float) -> F32:
            raw = rng.standard_normal((n, n)).astype(np.float32)
            # blur a 3x3 tiling and keep the centre, so the smoothed texture still wraps seamlessly
            field = np.asarray(cv2.GaussianBlur(np.tile(raw, (3, 3)), (0, 0), sigma)[n:2 * n, n:2 * n])
            return np.asarray(field / (np.abs(field).max() + 1e-9), dtype=np.float32)

        tex = 0.6 * smooth_noise(1.0) + 0.4 * smooth_noise(8.0)
        self._tex = np.ascontiguousarray(tex / (np.abs(tex).max() + 1e-9), dtype=np.float32)
        n_px = p.width_px * p.height_px
        self._noise_bank = np.ascontiguousarray(rng.standard_normal(4 * n_px) * p.noise, dtype=np.float32)
        self._rng = np.random.default_rng(p.seed + 1)
        self._buf = np.empty((p.height_px, p.width_px), dtype=np.float32)
        cx, cy = p.geometry.principal_point(p.width_px, p.height_px)
        yy, xx = np.mgrid[0:p.height_px, 0:p.width_px]
        r2 = ((xx - cx) ** 2 + (yy - cy) ** 2) / (cx * cx + cy * cy)
        self._vignette = np.ascontiguousarray(1.0 - p.vignetting * r2, dtype=np.float32)
        # Horizontal reach of any hit: a surface no taller than the camera is hit before the floor, so no
        # farther than the farthest floor point in view. Taller surfaces (or rays above the horizon) disable it.
        dz = self._rays[..., 2]
        horiz = np.hypot(self._rays[..., 0], self._rays[..., 1])
        if p.cull and p.wall_height_m < p.geometry.height_m and bool(np.all(dz < 0)):
            self._reach_m = float(np.max(p.geometry.height_m * horiz / -dz)) + 0.01
        else:
            self._reach_m = math.inf
        # Azimuth band of each image column's rays (robot frame), for per-column segment culling; only when every
        # ray points forward, so no band wraps around.
        if p.cull and float(self._rays[..., 0].min()) > 0:
            az = np.arctan2(self._rays[..., 1], self._rays[..., 0])
            self._col_lo = np.ascontiguousarray(az.min(axis=0), dtype=np.float64)
            self._col_hi = np.ascontiguousarray(az.max(axis=0), dtype=np.float64)
        else:
            self._col_lo = np.zeros(0, dtype=np.float64)
            self._col_hi = np.zeros(0, dtype=np.float64)
        # When every ray points forward (robot frame), a segment wholly behind the camera cannot be hit.
        self._fwd_min = -0.01 if p.cull and float(self._rays[..., 0].min()) > 0 else -math.inf

    def _cull(self, cam_x: float, cam_y: float, theta_rad: float) -> tuple[F64, F64, F64, F64, F64]:
        """Drop what no ray can hit: beyond the farthest visible floor point, or wholly behind the camera."""
        reach, fwd_min = self._reach_m, self._fwd_min
        c, s = math.cos(theta_rad), math.sin(theta_rad)
        segs = self._segs
        if segs.shape[0]:
            ax, ay = segs[:, 0] - cam_x, segs[:, 1] - cam_y
            bx, by = segs[:, 2] - cam_x, segs[:, 3] - cam_y
            ex, ey = bx - ax, by - ay
            ll = np.maximum(ex * ex + ey * ey, 1e-18)
            tt = np.clip(-(ax * ex + ay * ey) / ll, 0.0, 1.0)
            dist = np.hypot(ax + tt * ex, ay + tt * ey)
            behind = np.maximum(ax * c + ay * s, bx * c + by * s) < fwd_min
            keep = (dist <= reach) & ~behind
            segs, seg_gray = np.ascontiguousarray(segs[keep]), np.ascontiguousarray(self._seg_gray[keep])
        else:
            seg_gray = self._seg_gray
        cyls = self._cyls
        if cyls.shape[0]:
            keep = np.hypot(cyls[:, 0] - cam_x, cyls[:, 1] - cam_y) - cyls[:, 2] <= reach
            cyls, cyl_gray = np.ascontiguousarray(cyls[keep]), np.ascontiguousarray(self._cyl_gray[keep])
        else:
            cyl_gray = self._cyl_gray
        return segs, seg_gray, cyls, cyl_gray, self._marks

    def render(self, pose: tuple[float, float, float]) -> npt.NDArray[np.uint8]:
        """A fresh ``(H, W)`` uint8 frame seen from robot pose ``(x_m, y_m, theta_rad)`` (world frame)."""
        p = self.params
        x_m, y_m, theta_rad = (float(v) for v in pose)
        cam_x = x_m + p.mount_x_m * math.cos(theta_rad)
        cam_y = y_m + p.mount_x_m * math.sin(theta_rad)
        segs, seg_gray, cyls, cyl_gray, marks = self._cull(cam_x, cam_y, theta_rad)
        _render_kernel(self._rays, cam_x, cam_y, p.geometry.height_m, theta_rad, segs, seg_gray,
                       cyls, cyl_gray, marks, p.mark_gray, p.floor_gray, self._tex,
                       1.0 / p.texture_cell_m, p.floor_texture, p.wall_height_m, p.sky_gray, self._vignette,
                       self._col_lo, self._col_hi, self._buf)
        img = self._buf
        if p.optics_blur:
            img = np.asarray(cv2.GaussianBlur(img, (3, 3), 0.6), dtype=np.float32)
        out = np.empty((p.height_px, p.width_px), dtype=np.uint8)
        off = int(self._rng.integers(0, self._noise_bank.size - img.size)) if p.noise > 0 else 0
        _finish_kernel(img, self._noise_bank, off, out)
        return out


class SimCamera(Camera):
    """The simulated camera as a :class:`drivers.camera.Camera`: renders at the current pose when asked.

    ``pose_fn()`` returns the robot's true pose ``(x_m, y_m, theta_rad)``. Every :meth:`latest` call renders a new
    frame (so the caller's sampling rate is the frame rate). Fault knob for tests of camera loss:
    :meth:`set_delivering` (``False``: no new frames, the status goes stale, then failed).
    """

    def __init__(self, world: World, pose_fn: PoseFn, params: SimCameraParams | None = None, *,
                 clock: Clock | None = None, url: str = "sim://", stale_after_s: float = 1.0,
                 failed_after_s: float = 5.0) -> None:
        super().__init__(url, clock=clock, stale_after_s=stale_after_s, failed_after_s=failed_after_s)
        self.renderer = SimRenderer(world, params)
        self.params = self.renderer.params
        self.geometry = self.params.geometry
        self._pose_fn = pose_fn
        self._delivering = True

    @classmethod
    def from_url(cls, url: str, parsed: urllib.parse.SplitResult, *, clock: Clock | None, world: World | None,
                 pose_fn: PoseFn | None) -> SimCamera:
        opts = parse_query(url, parsed, {"width": int, "height": int, "height_m": float, "tilt_deg": float,
                                         "hfov_deg": float, "noise": float, "seed": int, "mount_x_m": float,
                                         "pan_deg": float, "wall_height_m": float})
        if pose_fn is None:
            raise CameraError(f"{url}: the simulated camera needs the robot's pose (pose_fn) from the simulator")
        if world is None:
            name = parsed.netloc + parsed.path
            if not name:
                raise CameraError(f"{url}: the simulated camera needs a world (pass it, or name one: sim://bu-lab)")
            from drivers.sim.world import load_world

            try:
                world = load_world(name)
            except WorldError as exc:
                raise CameraError(f"{url}: cannot load world {name!r}: {exc}") from exc
        geo = CameraGeometry(height_m=float(opts.pop("height_m", 0.75)),  # type: ignore[arg-type]
                             tilt_deg=float(opts.pop("tilt_deg", 35.0)),  # type: ignore[arg-type]
                             hfov_deg=float(opts.pop("hfov_deg", 60.0)))  # type: ignore[arg-type]
        if "width" in opts:
            opts["width_px"] = opts.pop("width")
        if "height" in opts:
            opts["height_px"] = opts.pop("height")
        params = SimCameraParams(geometry=geo, **opts)  # type: ignore[arg-type]
        return cls(world, pose_fn, params, clock=clock, url=url)

    def set_delivering(self, delivering: bool) -> None:
        """Fault injection: stop (or resume) producing frames, like a camera that hangs or is unplugged."""
        self._delivering = delivering
        if not delivering:
            self._note_error("simulated camera stopped delivering frames")

    def capture(self, pose: tuple[float, float, float] | None = None) -> npt.NDArray[np.uint8]:
        """Render one image at ``pose`` (default: ``pose_fn()``) without touching the frame slot or status."""
        return self.renderer.render(pose if pose is not None else self._pose_fn())

    def _poll(self) -> None:
        if self._delivering:
            self._deliver(self.renderer.render(self._pose_fn()))
