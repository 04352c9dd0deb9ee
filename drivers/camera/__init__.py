"""Cameras chosen by URL, behind one facade: the latest gray frame, and an honest status.

URL grammar (one module per scheme)::

    v4l2:///dev/video0?width=320&height=240&fps=15     a V4L2 device (drivers.camera.v4l2)
    file:///path/clip.mp4?fps=15&loop=1                replay a video file (drivers.camera.replay)
    file://frames/?fps=0                               replay a folder of images, sorted by name
    sim://?width=320&height=240&tilt_deg=35            the simulated camera (drivers.sim.camera)

Facts the facade relies on: a camera delivers gray ``uint8`` frames of shape ``(H, W)``; the newest frame
wins (no queue: visual sonar wants the present, not a backlog); every stamp comes from the runtime's clock.

Status policy, written once here for every backend: ``ok`` while the newest frame is younger than
``stale_after_s``; ``stale`` until it is ``failed_after_s`` old (also before the first frame); ``failed``
after that, or at once when the backend gives up (device gone and closed, replay ended without loop).
``fps`` is measured over the last frames actually delivered. A camera that fails never raises from
:meth:`Camera.latest` — it returns its last frame (or ``None``) and the status tells the story, so the
daemon keeps running on sonar alone. Only opening can raise (:class:`drivers.errors.CameraError`).
"""

from __future__ import annotations

import collections
import logging
import threading
import urllib.parse
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
import numpy.typing as npt

from drivers.clock import Clock, RealClock
from drivers.errors import CameraError

if TYPE_CHECKING:
    from types import TracebackType

    from drivers.sim.world import World
    from drivers.vsonar import CameraGeometry

log = logging.getLogger(__name__)

CameraState = Literal["ok", "stale", "failed"]
KNOWN_SCHEMES: tuple[str, ...] = ("v4l2", "file", "sim")
PoseFn = Callable[[], tuple[float, float, float]]
_FPS_WINDOW = 30


@dataclass(frozen=True, slots=True)
class Frame:
    """One gray image (``uint8``, shape ``(H, W)``, read-only by convention), its clock stamp and number."""

    image: npt.NDArray[np.uint8]
    stamp_s: float
    seq: int


@dataclass(frozen=True, slots=True)
class CameraStatus:
    """What ``status`` reports: ``state``, measured ``fps``, frames delivered, age of the newest frame
    (``inf`` if none yet, in clock seconds) and the last error message (``None`` if none)."""

    url: str
    state: CameraState
    fps: float
    frames: int
    age_s: float
    last_error: str | None

    def as_dict(self) -> dict[str, object]:
        return {"url": self.url, "state": self.state, "fps": self.fps, "frames": self.frames,
                "age_s": self.age_s, "last_error": self.last_error}


class Camera:
    """The facade every backend extends. Thread-safe: a backend may deliver from its own thread.

    Backends override the narrow hooks ``_open`` (called by :meth:`start`; raise :class:`CameraError`),
    ``_poll`` (called by :meth:`latest` before reading the slot: on-demand backends deliver here) and
    ``_shutdown`` (called once by :meth:`close`), and call ``_deliver`` / ``_note_error`` / ``_give_up``.
    """

    geometry: CameraGeometry | None = None
    """The camera's calibration when the backend knows it (the simulator does), else ``None``."""

    def __init__(self, url: str, *, clock: Clock | None = None, stale_after_s: float = 1.0,
                 failed_after_s: float = 5.0) -> None:
        if not 0 < stale_after_s <= failed_after_s:
            raise CameraError(f"{url}: need 0 < stale_after_s <= failed_after_s, got {stale_after_s}, "
                              f"{failed_after_s}")
        self.url = url
        self.clock: Clock = clock if clock is not None else RealClock()
        self.stale_after_s = stale_after_s
        self.failed_after_s = failed_after_s
        self._lock = threading.Lock()
        self._poll_lock = threading.Lock()
        self._frame: Frame | None = None
        self._seq = 0
        self._stamps: collections.deque[float] = collections.deque(maxlen=_FPS_WINDOW)
        self._last_error: str | None = None
        self._gave_up = False
        self._started = False
        self._closed = False
        self._start_s = 0.0

    # -- public API ---------------------------------------------------------------------------------
    def start(self) -> None:
        """Open the device and begin delivering. Idempotent. Raises :class:`CameraError` naming the URL."""
        if self._closed:
            raise CameraError(f"{self.url}: camera is closed")
        if self._started:
            return
        self._open()
        self._started = True
        self._start_s = self.clock.now_s()

    def latest(self) -> Frame | None:
        """The newest frame (``None`` before the first). Never raises for a failing device: see ``status``.

        May do work for on-demand backends (simulator render, replay decode: a few ms); call it from an
        executor if the caller's loop must not block. Raises :class:`CameraError` if not started.
        """
        if not self._started or self._closed:
            raise CameraError(f"{self.url}: camera is {'closed' if self._closed else 'not started (call start())'}")
        with self._poll_lock:  # on-demand backends (renderer, decoder) serve one caller at a time
            self._poll()
        with self._lock:
            return self._frame

    @property
    def status(self) -> CameraStatus:
        now_s = self.clock.now_s()
        with self._lock:
            frame, error, gave_up = self._frame, self._last_error, self._gave_up
            stamps = list(self._stamps)
            frames = self._seq
        age_s = now_s - frame.stamp_s if frame is not None else float("inf")
        waited_s = age_s if frame is not None else (now_s - self._start_s if self._started else 0.0)
        state: CameraState
        if gave_up or self._closed or waited_s >= self.failed_after_s:
            state = "failed"
        elif frame is None or age_s >= self.stale_after_s:
            state = "stale"
        else:
            state = "ok"
        fps = 0.0
        if len(stamps) >= 2 and stamps[-1] > stamps[0] and state == "ok":
            fps = (len(stamps) - 1) / (stamps[-1] - stamps[0])
        return CameraStatus(url=self.url, state=state, fps=fps, frames=frames, age_s=age_s, last_error=error)

    def close(self) -> None:
        """Stop and release the device. Idempotent; the camera cannot be restarted."""
        if self._closed:
            return
        self._closed = True
        if self._started:
            self._shutdown()

    def __enter__(self) -> Camera:
        self.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # -- hooks for backends -------------------------------------------------------------------------
    def _open(self) -> None:
        """Acquire the device; raise :class:`CameraError` naming the URL if it does not open."""

    def _poll(self) -> None:
        """Deliver on demand (simulator, replay); threaded backends leave this empty."""

    def _shutdown(self) -> None:
        """Release the device (called once)."""

    def _deliver(self, image: npt.NDArray[np.uint8]) -> Frame:
        """Stamp ``image`` with the clock, number it and make it the latest frame."""
        stamp_s = self.clock.now_s()
        with self._lock:
            self._seq += 1
            frame = Frame(image=image, stamp_s=stamp_s, seq=self._seq)
            self._frame = frame
            self._stamps.append(stamp_s)
        return frame

    def _note_error(self, message: str) -> None:
        with self._lock:
            repeated = self._last_error == message
            self._last_error = message
        if not repeated:
            log.warning("%s: %s", self.url, message)

    def _give_up(self, message: str) -> None:
        """The backend will deliver no more frames: status is ``failed`` from now on."""
        self._note_error(message)
        with self._lock:
            self._gave_up = True


def parse_query(url: str, parsed: urllib.parse.SplitResult, allowed: dict[str, type]) -> dict[str, object]:
    """The URL's query as typed values; unknown keys or unparsable values raise :class:`CameraError`."""
    out: dict[str, object] = {}
    for key, values in urllib.parse.parse_qs(parsed.query, keep_blank_values=True).items():
        if key not in allowed:
            raise CameraError(f"{url}: unknown option {key!r} (known: {', '.join(sorted(allowed))})")
        kind, raw = allowed[key], values[-1]
        try:
            if kind is bool:
                if raw.lower() not in ("1", "0", "true", "false", "yes", "no"):
                    raise ValueError(raw)
                out[key] = raw.lower() in ("1", "true", "yes")
            else:
                out[key] = kind(raw)
        except ValueError as exc:
            raise CameraError(f"{url}: option {key}={raw!r} is not a valid {kind.__name__}") from exc
    return out


def open_camera(url: str, *, clock: Clock | None = None, world: World | None = None,
                pose_fn: PoseFn | None = None) -> Camera:
    """Build the camera named by ``url`` (not started: call :meth:`Camera.start`).

    ``world`` and ``pose_fn`` (true robot pose ``(x_m, y_m, theta_rad)``) are needed by ``sim://`` only; a
    ``sim://NAME`` URL may name a built-in world instead of passing ``world``. Raises :class:`CameraError` for an
    unknown scheme (listing the known ones), bad options, or missing simulator inputs.
    """
    parsed = urllib.parse.urlsplit(url)
    scheme = parsed.scheme.lower()
    if scheme == "v4l2":
        from drivers.camera.v4l2 import V4l2Camera

        return V4l2Camera.from_url(url, parsed, clock=clock)
    if scheme == "file":
        from drivers.camera.replay import ReplayCamera

        return ReplayCamera.from_url(url, parsed, clock=clock)
    if scheme == "sim":
        from drivers.sim.camera import SimCamera

        return SimCamera.from_url(url, parsed, clock=clock, world=world, pose_fn=pose_fn)
    raise CameraError(f"unknown camera URL scheme {parsed.scheme!r} in {url!r} (known: "
                      f"{', '.join(s + '://' for s in KNOWN_SCHEMES)})")


__all__ = ["KNOWN_SCHEMES", "Camera", "CameraState", "CameraStatus", "Frame", "PoseFn", "open_camera",
           "parse_query"]


def encode_jpeg(image: npt.NDArray[np.uint8], width_px: int, quality: int = 70) -> tuple[bytes, int, int]:
    """A downscaled JPEG of a gray frame for remote viewers: ``(data, width, height)``.

    The height keeps the aspect ratio; a frame narrower than ``width_px`` is not enlarged. Raises
    :class:`~drivers.errors.CameraError` if OpenCV cannot encode it.
    """
    import cv2

    h, w = image.shape[:2]
    small = image
    if w > width_px:
        height = max(1, round(h * width_px / w))
        small = np.asarray(cv2.resize(image, (width_px, height), interpolation=cv2.INTER_AREA), dtype=np.uint8)
    ok, buf = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise CameraError(f"could not JPEG-encode a {w}x{h} frame")
    return buf.tobytes(), int(small.shape[1]), int(small.shape[0])
