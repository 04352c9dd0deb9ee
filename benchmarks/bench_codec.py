"""rFLEX codec throughput: decoder MB/s on a realistic stuffed stream, encoder frames/s.

The stream mixes what a B14r sends at default rates: per-axis SYSTEM_REPORTs (25 data bytes),
SONAR_REPORTs with two readings, IR_REPORTs with two banks, SYS_STATUS and the odd DIO_REPORT, with
random counter values so that 1B / 7C bytes (and their stuffing) occur at their natural rate.
"""

from __future__ import annotations

import random
import time

from drivers.rflex import messages as m
from drivers.rflex.codec import Frame, FrameDecoder, encode_frame


def realistic_frames(n: int, seed: int = 0) -> list[Frame]:
    """``n`` frames in the proportions a base streams them."""
    rng = random.Random(seed)
    frames: list[Frame] = []
    seq = 0
    while len(frames) < n:
        seq = (seq + 1) & 0xFF
        ts = rng.randrange(2**32)
        for axis in (0, 1):
            pos = rng.randrange(-(2**31), 2**31)
            vel = rng.randrange(-40000, 40000)
            frames.append(m.SystemReport(0, ts, axis, pos, vel, 0, 0, frame_id=seq).to_frame())
        readings = ((rng.randrange(8), rng.randrange(9000)), (16 + rng.randrange(8), rng.randrange(9000)))
        frames.append(m.SonarReport(0, ts, readings, frame_id=seq).to_frame())
        frames.append(m.SonarReport(0, ts, readings[::-1], frame_id=seq).to_frame())
        banks = (bytes(rng.randrange(256) for _ in range(13)), bytes(rng.randrange(256) for _ in range(13)))
        frames.append(m.IrReport(banks, frame_id=seq).to_frame())
        if seq % 10 == 0:
            frames.append(m.SysStatus(ts, 1180, 0, frame_id=seq).to_frame())
        if seq % 25 == 0:
            frames.append(m.DioReport(ts, 0x40, rng.randrange(16), frame_id=seq).to_frame())
    return frames[:n]


def main() -> None:
    frames = realistic_frames(20000)
    stream = b"".join(encode_frame(f) for f in frames)
    mb = len(stream) / 1e6
    for chunk in (4096, 256, 32):
        dec = FrameDecoder()
        t0 = time.perf_counter()
        n = 0
        for i in range(0, len(stream), chunk):
            n += len(dec.feed(stream[i : i + chunk]))
        dt = time.perf_counter() - t0
        assert n == len(frames), (n, len(frames))
        print(f"decoder, {chunk:5d}-byte chunks: {mb / dt:6.2f} MB/s, {n / dt:9.0f} frames/s")
    raw = len(stream) / len(frames)
    print(f"stream: {len(frames)} frames, {len(stream)} bytes ({raw:.1f} bytes/frame stuffed)")
    for stuff in (True, False):
        t0 = time.perf_counter()
        for f in frames:
            encode_frame(f, stuff=stuff)
        dt = time.perf_counter() - t0
        print(f"encoder (stuff={stuff}): {len(frames) / dt:9.0f} frames/s")
    msgs = [m.AxisSetDir(0, 25247, 42079, 30000, 1) for _ in range(20000)]
    t0 = time.perf_counter()
    for msg in msgs:
        encode_frame(msg.to_frame())
    dt = time.perf_counter() - t0
    print(f"AxisSetDir message -> wire: {len(msgs) / dt:9.0f} frames/s")
    t0 = time.perf_counter()
    for f in frames:
        m.decode_message(f)
    dt = time.perf_counter() - t0
    print(f"decode_message: {len(frames) / dt:9.0f} messages/s")
