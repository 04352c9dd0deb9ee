"""The daemon's footprint and latency, measured on a ``b14d run`` subprocess through /proc.

1. Default configuration (the in-process simulator in bu-lab at speed 1, default rates): CPU share of one
   core and RSS of the daemon process while it streams and a subscriber takes every topic. Targets:
   < 10 % of one core, < 150 MB. (The simulator's own physics runs inside that process here.)
2. The daemon alone on a pseudo-terminal: this process plays the firmware (``drivers.sim.firmware`` on a pty
   pair) and timestamps every chunk it writes that holds a motor report; the daemon (``pty://``) publishes
   ``odom``; latency = SUB receive time - write time of the newest motor report before it, p50/p99 (both
   sides on this machine's monotonic clock), with the default rate limit and with none (``odom_hz = 0``:
   the pipeline alone). Also the daemon's CPU and RSS without the simulator.

Run: ``.venv/bin/python -m benchmarks daemon``.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import time
import tty
from collections.abc import Callable
from pathlib import Path

import msgpack
import numpy as np
import zmq
import zmq.asyncio

REPO = Path(__file__).resolve().parent.parent
WARMUP_S = 4.0
MEASURE_S = 15.0
_TICKS = os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _TICKS  # utime + stime


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _start(args: list[str], tmp: str) -> tuple[subprocess.Popen[bytes], str, str]:
    pub, rpc = f"ipc://{tmp}/pub", f"ipc://{tmp}/rpc"
    cmd = [sys.executable, "-m", "b14d.cli", "-q", "run", "--pub", pub, "--rpc", rpc, *args]
    proc = subprocess.Popen(cmd, cwd=REPO, stdin=subprocess.DEVNULL)
    return proc, pub, rpc


def _stop(proc: subprocess.Popen[bytes]) -> tuple[int, float]:
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    try:
        status = proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        status = proc.wait()
    return status, time.monotonic() - t0


def _subscriber(ctx: zmq.asyncio.Context, pub: str, prefix: bytes) -> zmq.asyncio.Socket:
    """A SUB socket (no linger) connected to ``pub``, taking the topics that start with ``prefix``."""
    sub = ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.LINGER, 0)
    sub.setsockopt(zmq.SUBSCRIBE, prefix)
    sub.connect(pub)
    return sub


async def _wait_running(ctx: zmq.asyncio.Context, pub: str, timeout_s: float = 60.0) -> None:
    sub = _subscriber(ctx, pub, b"status ")
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if await sub.poll(500):
                body = msgpack.unpackb((await sub.recv()).partition(b" ")[2])
                if body.get("state") == "running":
                    return
        raise RuntimeError("the daemon did not reach state 'running'")
    finally:
        sub.close()


async def _drain(sub: zmq.asyncio.Socket) -> None:
    """Drop what queued up during the warm-up, so rates and latencies count only live messages."""
    while await sub.poll(0):
        await sub.recv()


async def _sample(
    sub: zmq.asyncio.Socket, pid: int, on_message: Callable[[bytes], None]
) -> tuple[float, float, float]:
    """Receive from ``sub`` for ``MEASURE_S``, handing each message to ``on_message`` as it arrives, while
    sampling the daemon ``pid``; returns ``(elapsed_s, CPU share of one core, RSS peak MB)``."""
    cpu0, t0 = _cpu_s(pid), time.monotonic()
    rss_peak = 0.0
    while time.monotonic() - t0 < MEASURE_S:
        if await sub.poll(100):
            on_message(await sub.recv())
        rss_peak = max(rss_peak, _rss_mb(pid))
    elapsed = time.monotonic() - t0
    return elapsed, (_cpu_s(pid) - cpu0) / elapsed, rss_peak


async def _measure_default() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        proc, pub, _ = _start([], tmp)
        ctx = zmq.asyncio.Context()
        try:
            await _wait_running(ctx, pub)
            sub = _subscriber(ctx, pub, b"")
            await asyncio.sleep(WARMUP_S)
            await _drain(sub)
            counts: dict[str, int] = {}

            def count(msg: bytes) -> None:
                topic = msg.partition(b" ")[0].decode()
                counts[topic] = counts.get(topic, 0) + 1

            elapsed, cpu, rss_peak = await _sample(sub, proc.pid, count)
            sub.close()
        finally:
            status, stop_s = _stop(proc)
            ctx.term()
    rates = ", ".join(f"{t} {n / elapsed:.1f}/s" for t, n in sorted(counts.items()))
    print(f"default config (sim://bu-lab?speed=1, in-process simulator), {elapsed:.0f} s:")
    print(f"  CPU {100 * cpu:.1f} % of one core (target < 10 %), RSS peak {rss_peak:.0f} MB (target < 150 MB)")
    print(f"  topics: {rates}")
    print(f"  SIGTERM -> exit {status} in {stop_s:.2f} s")


class _PtyFirmware:
    """This process plays the base: the firmware emulation on the master side of a pty pair."""

    def __init__(self) -> None:
        from drivers.rflex.codec import FrameDecoder
        from drivers.sim.firmware import Firmware
        from drivers.sim.robot import SimRobot
        from drivers.sim.world import load_world

        self.firmware = Firmware(SimRobot(load_world("bu-lab"), seed=1), seed=1)
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)
        os.set_blocking(self.master, False)
        self._decoder = FrameDecoder()
        self.report_times: list[float] = []

    def close(self) -> None:
        os.close(self.master)
        os.close(self.slave)

    async def serve(self) -> None:
        from drivers.rflex.codec import Frame, Port
        from drivers.rflex.messages import MOT_SYSTEM_REPORT

        loop = asyncio.get_running_loop()
        loop.add_reader(self.master, self._on_readable)
        dt_s = 0.005
        t0 = time.monotonic()
        steps = 0
        try:
            while True:
                due = int((time.monotonic() - t0) / dt_s)
                while steps < due:
                    self.firmware.advance(dt_s)
                    steps += 1
                out = self.firmware.take_output()
                if out:
                    with contextlib.suppress(BlockingIOError):
                        os.write(self.master, out)
                    frames: list[Frame] = self._decoder.feed(out)
                    if any(f.port == Port.MOT and f.opcode == MOT_SYSTEM_REPORT for f in frames):
                        self.report_times.append(time.monotonic())
                await asyncio.sleep(dt_s)
        finally:
            loop.remove_reader(self.master)

    def _on_readable(self) -> None:
        with contextlib.suppress(BlockingIOError, OSError):
            self.firmware.receive(os.read(self.master, 4096))


async def _measure_pty_latency(odom_hz: float | None) -> None:
    fw = _PtyFirmware()
    server = asyncio.create_task(fw.serve(), name="firmware")
    with tempfile.TemporaryDirectory() as tmp:
        args = ["--base", f"pty://{fw.path}?speed=1"]
        if odom_hz is not None:
            cfg = Path(tmp) / "b14d.toml"
            cfg.write_text(f"[zmq]\nodom_hz = {odom_hz}\n")
            args += ["--config", str(cfg)]
        proc, pub, _ = _start(args, tmp)
        ctx = zmq.asyncio.Context()
        latencies: list[float] = []
        try:
            await _wait_running(ctx, pub)
            sub = _subscriber(ctx, pub, b"odom ")
            await asyncio.sleep(WARMUP_S)
            await _drain(sub)

            def latency(_msg: bytes) -> None:
                now = time.monotonic()
                before = [t for t in fw.report_times[-20:] if t <= now]
                if before:
                    latencies.append(now - before[-1])

            elapsed, cpu, rss_peak = await _sample(sub, proc.pid, latency)
            sub.close()
        finally:
            status, stop_s = _stop(proc)
            server.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await server
            fw.close()
            ctx.term()
    lat_ms = np.array(latencies) * 1e3
    limit = "default odom rate limit" if odom_hz is None else f"odom_hz = {odom_hz:g}"
    print(f"daemon alone on a pty (the firmware in the benchmark process; {limit}), {elapsed:.0f} s:")
    print(f"  CPU {100 * cpu:.1f} % of one core, RSS peak {rss_peak:.0f} MB")
    if lat_ms.size:
        print(f"  motor-report frame written -> odom received: p50 {np.percentile(lat_ms, 50):.2f} ms, "
              f"p99 {np.percentile(lat_ms, 99):.2f} ms, max {lat_ms.max():.2f} ms over {lat_ms.size} messages")
    else:
        print("  no odom messages received: latency not measured")
    print(f"  SIGTERM -> exit {status} in {stop_s:.2f} s")


def main() -> None:
    asyncio.run(_measure_default())
    asyncio.run(_measure_pty_latency(None))
    asyncio.run(_measure_pty_latency(0.0))


if __name__ == "__main__":
    main()
