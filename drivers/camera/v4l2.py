"""V4L2 cameras through OpenCV, read by one named grabber thread; the newest frame wins.

URL: ``v4l2:///dev/video0?width=320&height=240&fps=15`` (also ``v4l2://0`` for index 0). Options: ``width``,
``height``, ``fps`` (requests to the driver; the device may pick the nearest mode it supports),
``stale_after_s``, ``failed_after_s`` (status thresholds, clock seconds).

Facts relied on: ``cv2.VideoCapture(path, cv2.CAP_V4L2)`` opens the device (``isOpened()`` False if it cannot);
``CAP_PROP_BUFFERSIZE`` 1 keeps the driver from queueing old frames; ``read()`` blocks until the next frame and
returns ``(False, None)`` when the device stops delivering or disappears. Reads therefore live in one thread,
``camera.grab``, which only ever writes the latest-frame slot. After ``reopen_after`` consecutive failed reads
the thread releases the device and reopens it with a backoff (a re-plugged USB camera comes back); meanwhile the
status goes stale, then failed.
"""

from __future__ import annotations

import logging
import threading
import urllib.parse
from collections.abc import Callable
from typing import Any, Protocol

import cv2
import numpy as np
import numpy.typing as npt

from drivers.camera import Camera, parse_query
from drivers.clock import Clock
from drivers.errors import CameraError

log = logging.getLogger(__name__)


class CaptureLike(Protocol):
    """The part of ``cv2.VideoCapture`` the grabber uses (tests inject fakes with these methods)."""

    def isOpened(self) -> bool: ...  # noqa: N802 - OpenCV's name

    def read(self) -> tuple[bool, Any]: ...

    def set(self, prop: int, value: float) -> bool: ...

    def release(self) -> None: ...


def to_gray(image: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
    """BGR/BGRA/gray frame as a contiguous gray ``uint8`` array."""
    if image.ndim == 3 and image.shape[2] == 3:
        return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
    if image.ndim == 3 and image.shape[2] == 4:
        return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY), dtype=np.uint8)
    if image.ndim == 3 and image.shape[2] == 1:
        return np.ascontiguousarray(image[:, :, 0])
    return np.ascontiguousarray(image, dtype=np.uint8)


class GrabberCamera(Camera):
    """A camera read by a blocking ``capture.read()`` loop in a thread named ``camera.grab``.

    ``open_capture()`` returns an opened capture or raises :class:`CameraError`; it is called again to reopen
    after ``reopen_after`` consecutive failed reads (backoff ``reopen_backoff_s`` doubling up to 5 s, wall time).
    """

    def __init__(self, url: str, open_capture: Callable[[], CaptureLike], *, clock: Clock | None = None,
                 stale_after_s: float = 1.0, failed_after_s: float = 5.0, reopen_after: int = 10,
                 reopen_backoff_s: float = 0.5) -> None:
        super().__init__(url, clock=clock, stale_after_s=stale_after_s, failed_after_s=failed_after_s)
        self._open_capture = open_capture
        self._reopen_after = reopen_after
        self._reopen_backoff_s = reopen_backoff_s
        self._capture: CaptureLike | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _open(self) -> None:
        self._capture = self._open_capture()
        self._thread = threading.Thread(target=self._grab_loop, name="camera.grab", daemon=True)
        self._thread.start()

    def _shutdown(self) -> None:
        self._stop.set()
        thread = self._thread
        # A read blocked inside the driver returns within a frame period; don't wait forever on a wedged one.
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=2.0)
            if thread.is_alive():
                log.warning("%s: grabber thread did not stop within 2 s", self.url)
        if self._capture is not None and (thread is None or not thread.is_alive()):
            self._capture.release()
            self._capture = None

    def _grab_loop(self) -> None:
        failures = 0
        backoff_s = self._reopen_backoff_s
        while not self._stop.is_set():
            capture = self._capture
            if capture is None:
                try:
                    self._capture = self._open_capture()
                    backoff_s = self._reopen_backoff_s
                    failures = 0
                    log.info("%s: reopened", self.url)
                except CameraError as exc:
                    self._note_error(str(exc))
                    self._stop.wait(backoff_s)
                    backoff_s = min(5.0, backoff_s * 2)
                continue
            try:
                ok, image = capture.read()
            except cv2.error as exc:
                ok, image = False, None
                self._note_error(f"read failed: {exc}")
            if ok and image is not None and image.size:
                failures = 0
                self._deliver(to_gray(image))
                continue
            failures += 1
            self._note_error("camera stopped delivering frames")
            if failures >= self._reopen_after:
                capture.release()
                self._capture = None
            # read() fails at once on a dead device: pace the retries instead of spinning.
            self._stop.wait(0.05)
        if self._capture is not None:
            self._capture.release()
            self._capture = None


class V4l2Camera(GrabberCamera):
    """A V4L2 device opened with OpenCV's V4L2 backend (see the module docstring for the URL)."""

    def __init__(self, url: str, device: str | int, *, width: int | None = None, height: int | None = None,
                 fps: float | None = None, clock: Clock | None = None, stale_after_s: float = 1.0,
                 failed_after_s: float = 5.0) -> None:
        self.device = device
        self.width, self.height, self.fps = width, height, fps
        super().__init__(url, self._open_device, clock=clock, stale_after_s=stale_after_s,
                         failed_after_s=failed_after_s)

    @classmethod
    def from_url(cls, url: str, parsed: urllib.parse.SplitResult, *, clock: Clock | None) -> V4l2Camera:
        opts = parse_query(url, parsed, {"width": int, "height": int, "fps": float, "stale_after_s": float,
                                         "failed_after_s": float})
        path = parsed.netloc + parsed.path
        if not path:
            raise CameraError(f"{url}: no device in the URL (e.g. v4l2:///dev/video0)")
        device: str | int = int(path) if path.isdigit() else path
        return cls(url, device, clock=clock, **opts)  # type: ignore[arg-type]

    def _open_device(self) -> CaptureLike:
        try:
            cap = cv2.VideoCapture(self.device, cv2.CAP_V4L2)
        except cv2.error as exc:
            raise CameraError(f"{self.url}: cannot open camera device {self.device!r}: {exc}") from exc
        if not cap.isOpened():
            cap.release()
            raise CameraError(f"{self.url}: cannot open camera device {self.device!r} (missing, busy, or not a "
                              "V4L2 capture device; is the user in group 'video'?)")
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        if self.width:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.width)
        if self.height:
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height)
        if self.fps:
            cap.set(cv2.CAP_PROP_FPS, self.fps)
        return cap
