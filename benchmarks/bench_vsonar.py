"""Visual sonar speed: extraction frames per second at 320x240 and 640x480 (target >= 500 fps at 320x240 on one
core), and the simulated camera's rendering rate. Run: ``.venv/bin/python -m benchmarks vsonar``."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import cv2

from drivers import vsonar
from drivers.sim.camera import SimCameraParams, SimRenderer
from drivers.sim.world import Cylinder, FloorMark, Wall, World


def _scene() -> World:
    """An L-shaped room like paper 000's training area, with a box, a cylinder and a strip of tape."""
    room = Wall(points=((0.0, 0.0), (3.5, 0.0), (3.5, 1.0), (2.0, 1.0), (2.0, 2.0), (0.0, 2.0)), closed=True,
                material="styrofoam")
    box = Wall(points=((2.6, 0.2), (3.0, 0.2), (3.0, 0.5), (2.6, 0.5)), closed=True, material="smooth")
    return World(name="bench", start=(0.4, 0.6, 0.0), walls=(room, box),
                 cylinders=(Cylinder(center=(1.6, 0.75), radius=0.1, material="smooth"),),
                 floor_marks=(FloorMark(points=((1.2, 1.4), (1.2, 0.3)), width_m=0.05),))


def _rate(fn: Callable[[int], object], min_time_s: float = 1.0) -> tuple[float, float]:
    """Calls per second of ``fn(i)`` (median of 3 timed batches) and the best single call in ms.

    On a shared machine the batch rate includes time stolen by other processes; the best single call is
    closer to what one idle core does. Both are printed.
    """
    fn(0)
    n = 1
    while True:  # size a batch to take ~min_time_s / 3
        t0 = time.perf_counter()
        for i in range(n):
            fn(i)
        dt = time.perf_counter() - t0
        if dt > min_time_s / 3:
            break
        n *= 2
    rates = []
    best_s = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for i in range(n):
            t1 = time.perf_counter()
            fn(i)
            best_s = min(best_s, time.perf_counter() - t1)
        rates.append(n / (time.perf_counter() - t0))
    return sorted(rates)[1], best_s * 1e3


def main() -> None:
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)  # one core, as the target says
    try:
        world = _scene()
        poses = [(0.4 + 0.05 * k, 0.6 + 0.03 * k, -0.05 + 0.1 * k) for k in range(16)]
        for width, height in ((320, 240), (640, 480)):
            renderer = SimRenderer(world, SimCameraParams(width_px=width, height_px=height))

            def render(i: int, r: SimRenderer = renderer) -> object:
                return r.render(poses[i % len(poses)])

            rate, ms = _rate(render)
            print(f"renderer   {width}x{height}: {rate:8.0f} fps  (best frame {ms:.2f} ms = {1e3 / ms:.0f} fps)")
            images = [renderer.render(p) for p in poses]
            params = vsonar.VisualSonarParams()
            for detector in ("canny", "sobel"):
                p = vsonar.VisualSonarParams(detector=detector)

                def extract(i: int, p: vsonar.VisualSonarParams = p, imgs: list[Any] = images) -> object:
                    return vsonar.extract(imgs[i % len(imgs)], p)

                rate, ms = _rate(extract)
                target = "  (target >= 500 fps)" if (width, height, detector) == (320, 240, "canny") else ""
                print(f"extraction {width}x{height} {detector}: {rate:8.0f} fps  "
                      f"(best frame {ms:.3f} ms = {1e3 / ms:.0f} fps){target}")
            detail = vsonar.analyze(images[0], params)

            def draw(i: int, img: Any = images[0], d: vsonar.VisualSonarDetail = detail) -> object:
                return vsonar.annotate(img, d)

            rate, ms = _rate(draw)
            print(f"annotate   {width}x{height}: {rate:8.0f} fps  (best frame {ms:.2f} ms)")
    finally:
        cv2.setNumThreads(threads)


if __name__ == "__main__":
    main()
