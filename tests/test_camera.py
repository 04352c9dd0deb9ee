"""Camera URLs, replay sources (folder, video), the grabber thread and its status, and the simulated camera."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from drivers.camera import Camera, Frame, open_camera
from drivers.camera.replay import ReplayCamera
from drivers.camera.v4l2 import GrabberCamera
from drivers.errors import CameraError
from drivers.sim.camera import SimCamera, SimCameraParams
from drivers.sim.world import Wall, World


class ManualClock:
    """A clock that moves only when told (status thresholds without waiting)."""

    def __init__(self) -> None:
        self.t = 0.0

    @property
    def speed(self) -> float:
        return 1.0

    def now_s(self) -> float:
        return self.t

    async def sleep(self, duration_s: float) -> None:
        self.t += max(0.0, duration_s)

    async def sleep_until(self, deadline_s: float) -> None:
        self.t = max(self.t, deadline_s)

    def to_wall_s(self, duration_s: float) -> float:
        return duration_s


def wait_for(predicate: Any, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError("condition not reached in time")
        time.sleep(0.005)


def write_folder(folder: Path, n: int = 5) -> list[int]:
    folder.mkdir()
    levels = [20 + 40 * i for i in range(n)]
    for i, level in enumerate(levels):
        img = np.full((24, 32, 3), level, np.uint8)
        cv2.imwrite(str(folder / f"frame_{i:03d}.png"), img)
    (folder / "notes.txt").write_text("not an image")
    return levels


def write_video(path: Path, n: int = 6) -> list[int]:
    levels = [30 + 35 * i for i in range(n)]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 10.0, (64, 48))
    assert writer.isOpened(), "MJPG/avi writer unavailable"
    for level in levels:
        writer.write(np.full((48, 64, 3), level, np.uint8))
    writer.release()
    return levels


def next_frame(cam: Camera) -> Frame:
    frame = cam.latest()
    assert frame is not None
    return frame


def test_folder_replay_as_fast_as_asked(tmp_path: Path) -> None:
    levels = write_folder(tmp_path / "frames")
    clock = ManualClock()
    cam = open_camera(f"file://{tmp_path / 'frames'}?fps=0", clock=clock)
    assert isinstance(cam, ReplayCamera)
    with cam:
        for i, level in enumerate(levels):
            frame = next_frame(cam)
            assert frame.seq == i + 1 and frame.image.shape == (24, 32) and frame.image.dtype == np.uint8
            assert int(frame.image[0, 0]) == level
        assert cam.status.state == "ok"
        last = next_frame(cam)  # the replay has ended: the last frame stays, the status tells
        assert last.seq == len(levels)
        status = cam.status
        assert status.state == "failed" and status.last_error is not None and "ended" in status.last_error


def test_folder_replay_loops(tmp_path: Path) -> None:
    levels = write_folder(tmp_path / "frames", n=3)
    with open_camera(f"file://{tmp_path / 'frames'}?fps=0&loop=1", clock=ManualClock()) as cam:
        seen = [int(next_frame(cam).image[0, 0]) for _ in range(7)]
    assert seen == (levels * 3)[:7]


def test_paced_replay_follows_the_clock(tmp_path: Path) -> None:
    levels = write_folder(tmp_path / "frames", n=5)
    clock = ManualClock()
    with open_camera(f"file://{tmp_path / 'frames'}?fps=10", clock=clock) as cam:
        first = next_frame(cam)
        assert int(first.image[0, 0]) == levels[0]
        assert next_frame(cam).seq == first.seq  # no time passed: same frame
        clock.t = 0.35  # frame 3 is due; frames 1 and 2 are skipped like a live camera would
        frame = next_frame(cam)
        assert int(frame.image[0, 0]) == levels[3] and frame.seq == 2 and frame.stamp_s == 0.35
        clock.t = 0.8
        next_frame(cam)
        assert cam.status.state == "failed"


def test_video_file_replay(tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    levels = write_video(path)
    with open_camera(f"file://{path}?fps=0", clock=ManualClock()) as cam:
        means = [float(next_frame(cam).image.mean()) for _ in levels]
        assert next_frame(cam).image.shape == (48, 64)
    assert all(abs(m - lv) < 6 for m, lv in zip(means, levels, strict=True)), means


def test_replay_errors_name_the_source(tmp_path: Path) -> None:
    with pytest.raises(CameraError, match="no such file"):
        open_camera(f"file://{tmp_path / 'missing.mp4'}").start()
    (tmp_path / "empty").mkdir()
    with pytest.raises(CameraError, match="holds no images"):
        open_camera(f"file://{tmp_path / 'empty'}").start()
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"this is not a video")
    with pytest.raises(CameraError, match=r"bad\.mp4"):
        open_camera(f"file://{bad}").start()
    with pytest.raises(CameraError, match="unknown option 'speed'"):
        open_camera(f"file://{tmp_path}?speed=2")
    with pytest.raises(CameraError, match="fps"):
        open_camera(f"file://{tmp_path}?fps=fast")


def test_unknown_scheme_lists_known_ones() -> None:
    with pytest.raises(CameraError, match=r"'rtsp'.*v4l2://.*file://.*sim://"):
        open_camera("rtsp://cam.local/stream")


def test_v4l2_missing_device_fails_to_open_with_the_url() -> None:
    cam = open_camera("v4l2:///dev/video-does-not-exist-42?width=320&height=240&fps=15")
    with pytest.raises(CameraError, match="video-does-not-exist-42"):
        cam.start()
    cam.close()


def test_latest_requires_start(tmp_path: Path) -> None:
    write_folder(tmp_path / "frames", n=1)
    cam = open_camera(f"file://{tmp_path / 'frames'}")
    with pytest.raises(CameraError, match="not started"):
        cam.latest()
    cam.close()
    with pytest.raises(CameraError, match="closed"):
        cam.start()


class FakeCapture:
    """Delivers ``n`` frames, then fails every read, like an unplugged camera."""

    def __init__(self, n: int) -> None:
        self.left = n
        self.released = False
        self.reads = 0

    def isOpened(self) -> bool:
        return True

    def read(self) -> tuple[bool, Any]:
        self.reads += 1
        time.sleep(0.002)
        if self.left <= 0:
            return False, None
        self.left -= 1
        return True, np.full((12, 16, 3), 100, np.uint8)

    def set(self, prop: int, value: float) -> bool:
        return True

    def release(self) -> None:
        self.released = True


def test_grabber_thread_and_a_camera_that_stops_delivering() -> None:
    clock = ManualClock()
    captures: list[FakeCapture] = []

    def open_capture() -> FakeCapture:
        captures.append(FakeCapture(3 if not captures else 0))
        return captures[-1]

    cam = GrabberCamera("fake://cam", open_capture, clock=clock, stale_after_s=1.0, failed_after_s=3.0,
                        reopen_after=5, reopen_backoff_s=0.01)
    before = {t.name for t in threading.enumerate()}
    cam.start()
    try:
        assert "camera.grab" in {t.name for t in threading.enumerate()} - before
        wait_for(lambda: cam.status.frames == 3)
        frame = next_frame(cam)
        assert frame.image.shape == (12, 16) and frame.seq == 3
        assert cam.status.state == "ok"
        wait_for(lambda: cam.status.last_error is not None)
        assert "stopped delivering" in str(cam.status.last_error)
        clock.t = 1.5
        assert cam.status.state == "stale"
        clock.t = 3.5
        assert cam.status.state == "failed" and cam.status.fps == 0.0
        assert next_frame(cam).seq == 3  # latest() keeps answering: the daemon carries on without it
        wait_for(lambda: len(captures) >= 2)  # after repeated failures the grabber reopened the device
        assert captures[0].released
    finally:
        cam.close()
    assert "camera.grab" not in {t.name for t in threading.enumerate()} - before
    assert cam.status.state == "failed"


def test_grabber_on_a_real_opencv_capture(tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    write_video(path, n=4)
    clock = ManualClock()

    def open_capture() -> cv2.VideoCapture:
        return cv2.VideoCapture(str(path))

    cam = GrabberCamera(f"file://{path}", open_capture, clock=clock, reopen_after=10**9)
    with cam:
        wait_for(lambda: cam.status.frames == 4)
        wait_for(lambda: cam.status.last_error is not None)  # end of file: reads fail
        assert cam.status.frames == 4
        clock.t = 10.0
        assert cam.status.state == "failed"


def box_world() -> World:
    room = Wall(points=((-2.0, -2.0), (2.0, -2.0), (2.0, 2.0), (-2.0, 2.0)), closed=True, material="styrofoam")
    return World(name="box", start=(0.0, 0.0, 0.0), walls=(room,))


def test_sim_camera_renders_on_demand_only() -> None:
    calls: list[int] = []
    pose = [0.0, 0.0, 0.0]

    def pose_fn() -> tuple[float, float, float]:
        calls.append(1)
        return (pose[0], pose[1], pose[2])

    clock = ManualClock()
    threads_before = threading.active_count()
    cam = open_camera("sim://?width=160&height=120&tilt_deg=30&noise=0", clock=clock, world=box_world(),
                      pose_fn=pose_fn)
    assert isinstance(cam, SimCamera)
    assert cam.geometry is not None and cam.geometry.tilt_deg == 30.0
    cam.start()
    assert threading.active_count() == threads_before  # no render thread
    assert calls == []  # nothing rendered until asked
    first = next_frame(cam)
    assert first.image.shape == (120, 160) and first.image.dtype == np.uint8 and len(calls) == 1
    pose[2] = 1.0  # turn: a different view
    clock.t = 0.1
    second = next_frame(cam)
    assert second.seq == 2 and second.stamp_s == 0.1 and len(calls) == 2
    assert np.abs(second.image.astype(int) - first.image.astype(int)).mean() > 1.0
    assert cam.status.state == "ok" and cam.status.fps == pytest.approx(10.0)
    # the fault knob: the camera hangs, status goes stale then failed, latest() still answers
    cam.set_delivering(False)
    clock.t = 1.5
    assert next_frame(cam).seq == 2 and cam.status.state == "stale"
    clock.t = 6.0
    assert cam.status.state == "failed" and cam.status.last_error is not None
    cam.set_delivering(True)
    assert next_frame(cam).seq == 3 and cam.status.state == "ok"
    cam.close()


def test_sim_camera_is_deterministic_and_capture_leaves_the_slot_alone() -> None:
    params = SimCameraParams(width_px=64, height_px=48, seed=7)
    a = SimCamera(box_world(), lambda: (0.0, 0.0, 0.5), params, clock=ManualClock())
    b = SimCamera(box_world(), lambda: (0.0, 0.0, 0.5), params, clock=ManualClock())
    np.testing.assert_array_equal(a.capture(), b.capture())
    a.start()
    assert a.status.frames == 0
    a.capture((0.5, 0.5, 0.0))
    assert a.status.frames == 0


def test_sim_url_needs_the_simulator() -> None:
    with pytest.raises(CameraError, match="pose"):
        open_camera("sim://", world=box_world())
    with pytest.raises(CameraError, match="world"):
        open_camera("sim://", pose_fn=lambda: (0.0, 0.0, 0.0))
    with pytest.raises(CameraError, match="unknown option 'zoom'"):
        open_camera("sim://?zoom=2", world=box_world(), pose_fn=lambda: (0.0, 0.0, 0.0))


def test_sim_url_may_name_a_builtin_world() -> None:
    from drivers.sim import world as world_module

    if not hasattr(world_module, "load_world"):
        pytest.skip("world loader not built yet")
    with open_camera("sim://bu-lab?width=64&height=48", clock=ManualClock(), pose_fn=lambda: (0.6, 0.6, 0.0)) as cam:
        assert next_frame(cam).image.shape == (48, 64)
    with pytest.raises(CameraError, match="no-such-world"):
        open_camera("sim://no-such-world", pose_fn=lambda: (0.0, 0.0, 0.0))


def test_culling_never_changes_the_picture() -> None:
    from drivers.sim.world import Cylinder, FloorMark

    room = Wall(points=((0.0, 0.0), (4.0, 0.0), (4.0, 3.0), (0.0, 3.0)), closed=True, material="smooth")
    box = Wall(points=((2.0, 1.0), (2.5, 1.0), (2.5, 1.4), (2.0, 1.4)), closed=True, material="styrofoam")
    world = World(name="w", start=(0.5, 0.5, 0.0), walls=(room, box),
                  cylinders=(Cylinder(center=(1.0, 2.2), radius=0.15, material="smooth"),),
                  floor_marks=(FloorMark(points=((0.3, 1.5), (3.5, 1.7)), width_m=0.05),))
    rng = np.random.default_rng(3)
    for pan in (0.0, 50.0):
        fast = SimCamera(world, lambda: (0.0, 0.0, 0.0), SimCameraParams(width_px=80, height_px=60, pan_deg=pan))
        slow = SimCamera(world, lambda: (0.0, 0.0, 0.0),
                         SimCameraParams(width_px=80, height_px=60, pan_deg=pan, cull=False))
        for _ in range(25):
            pose = (float(rng.uniform(0.2, 3.8)), float(rng.uniform(0.2, 2.8)), float(rng.uniform(-3.2, 3.2)))
            np.testing.assert_array_equal(fast.capture(pose), slow.capture(pose))
