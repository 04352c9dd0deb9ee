"""Replay a video file or a folder of images as a camera (offline runs, tests, demos).

URL: ``file:///abs/clip.mp4``, ``file://relative/clip.avi``, ``file:///abs/frames/`` (every ``.png .jpg .jpeg
.bmp .pgm .ppm .tif .tiff`` in the folder, sorted by name). Options:

* ``fps=N`` — pace by the clock: the frame shown at clock time t is number ``floor((t - t_start) * N)``
  (frames in between are skipped, as a live camera would). Without ``fps``: the video's own rate, or 15 for a
  folder. ``fps=0`` — as fast as asked: every :meth:`~drivers.camera.Camera.latest` call delivers the next frame.
* ``loop=1`` — start again at the end; otherwise the camera gives up after the last frame (status ``failed``,
  ``last_error`` says the replay ended) and keeps returning the last frame.
* ``stale_after_s``, ``failed_after_s`` — status thresholds.

No thread: frames are decoded when asked for, so replay is deterministic and as fast as its consumer.
"""

from __future__ import annotations

import math
import urllib.parse
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from drivers.camera import Camera, parse_query
from drivers.camera.v4l2 import to_gray
from drivers.clock import Clock
from drivers.errors import CameraError

IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".pgm", ".ppm", ".tif", ".tiff"})
_FOLDER_FPS = 15.0


class ReplayCamera(Camera):
    """Frames from a video file or an image folder (see the module docstring)."""

    def __init__(self, url: str, path: Path, *, fps: float | None = None, loop: bool = False,
                 clock: Clock | None = None, stale_after_s: float = 1.0, failed_after_s: float = 5.0) -> None:
        super().__init__(url, clock=clock, stale_after_s=stale_after_s, failed_after_s=failed_after_s)
        if fps is not None and (fps < 0 or not math.isfinite(fps)):
            raise CameraError(f"{url}: fps must be >= 0, got {fps}")
        self.path = path
        self.loop = loop
        self._requested_fps = fps
        self.fps = 0.0
        self._files: list[Path] = []
        self._video: cv2.VideoCapture | None = None
        self._next_index = 0  # index of the next frame the source would produce (per pass)
        self._delivered = -1  # global index of the frame in the slot (counts across loops)
        self._ended = False

    @classmethod
    def from_url(cls, url: str, parsed: urllib.parse.SplitResult, *, clock: Clock | None) -> ReplayCamera:
        opts = parse_query(url, parsed, {"fps": float, "loop": bool, "stale_after_s": float,
                                         "failed_after_s": float})
        raw = urllib.parse.unquote(parsed.netloc + parsed.path)
        if not raw:
            raise CameraError(f"{url}: no file or folder in the URL (e.g. file:///data/clip.mp4)")
        return cls(url, Path(raw), clock=clock, **opts)  # type: ignore[arg-type]

    def _open(self) -> None:
        if self.path.is_dir():
            self._files = sorted(p for p in self.path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
            if not self._files:
                raise CameraError(f"{self.url}: folder {self.path} holds no images "
                                  f"({', '.join(sorted(IMAGE_SUFFIXES))})")
            native = _FOLDER_FPS
        elif self.path.is_file():
            self._video = self._open_video()
            native = float(self._video.get(cv2.CAP_PROP_FPS)) or _FOLDER_FPS
        else:
            raise CameraError(f"{self.url}: no such file or folder: {self.path}")
        self.fps = native if self._requested_fps is None else self._requested_fps

    def _open_video(self) -> cv2.VideoCapture:
        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            cap.release()
            raise CameraError(f"{self.url}: cannot open video {self.path} (not a video OpenCV can decode)")
        return cap

    def _shutdown(self) -> None:
        if self._video is not None:
            self._video.release()
            self._video = None

    def _read_next(self) -> npt.NDArray[np.uint8] | None:
        """Decode the source's next frame (wrapping if ``loop``); ``None`` at the end of the replay.

        An unreadable image in a folder is skipped (noted in ``last_error``), not taken for the end.
        """
        rewound = False
        while True:
            if self._files:
                while self._next_index < len(self._files):
                    file = self._files[self._next_index]
                    self._next_index += 1
                    image = cv2.imread(str(file), cv2.IMREAD_UNCHANGED)
                    if image is not None:
                        return to_gray(np.asarray(image, dtype=np.uint8))
                    self._note_error(f"cannot read image {file}; skipped")
            elif self._video is not None:
                ok, image = self._video.read()
                if ok and image is not None:
                    self._next_index += 1
                    return to_gray(np.asarray(image, dtype=np.uint8))
            if not self.loop or rewound:
                return None
            # End of a pass: rewind once (twice in a row would mean nothing is readable at all).
            rewound = True
            self._next_index = 0
            if self._video is not None:
                self._video.release()
                self._video = self._open_video()

    def _poll(self) -> None:
        if self._ended:
            return
        if self.fps > 0:
            due = math.floor((self.clock.now_s() - self._start_s) * self.fps)
            if due <= self._delivered:
                return
            skip = due - self._delivered - 1
        else:
            skip = 0
        image: npt.NDArray[np.uint8] | None = None
        for _ in range(skip + 1):
            image = self._read_next()
            if image is None:
                break
            self._delivered += 1
        if image is not None:
            self._deliver(image)
            return
        self._ended = True
        self._give_up(f"replay ended after {self._delivered + 1} frames")
