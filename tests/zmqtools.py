"""Helpers shared by the tests that drive the daemon over ZeroMQ (``test_rpc``, ``test_daemon``, ``test_wire``,
``test_mapper``): the async-test runner, a fake base, the daemon as a context manager, REQ/SUB sockets.

A plain module (``tests`` is on ``sys.path`` under pytest's rootdir import mode), not a conftest, so each test
file names what it uses.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import math
from collections.abc import AsyncIterator, Callable, Coroutine, Iterator
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import zmq
import zmq.asyncio

from b14d.config import Config, parse_config
from b14d.runtime import Daemon
from b14d.wire import topic_prefix
from drivers.clock import Clock
from drivers.types import Observation, Odometry, SonarScan, VelocityCommand

ASYNC_TEST_TIMEOUT_S = 90.0


def arun(fn: Callable[..., Coroutine[Any, Any, None]]) -> Callable[..., None]:
    """Run an async test body in a fresh event loop (no asyncio plugin is installed)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> None:
        # A bound well inside pytest-timeout's, so a hang fails with the traceback of the stuck await.
        asyncio.run(asyncio.wait_for(fn(*args, **kwargs), ASYNC_TEST_TIMEOUT_S))

    return wrapper


class FakeBase:
    """Stands in for BaseDriver: clamps like it, records every command, emits scripted events."""

    def __init__(self, clock: Clock, max_v_mps: float = 0.5, max_w_radps: float = 1.0) -> None:
        self.clock = clock
        self.max_v_mps = max_v_mps
        self.max_w_radps = max_w_radps
        self.state = "connecting"
        self.stats: dict[str, int] = {"frames_ok": 0, "bad_checksum": 1, "bad_length": 2, "missing_end": 3}
        self.commands: list[tuple[float, float, float | None]] = []
        self.stops = 0
        self.shutdown = False
        self.queue: asyncio.Queue[object] = asyncio.Queue()

    async def run(self, ready: asyncio.Event | None = None) -> None:
        self.state = "running"
        if ready is not None:
            ready.set()
        try:
            while True:
                await self.clock.sleep(0.1)
                self.stats["frames_ok"] += 1
                await self.queue.put(self._odom())
        except asyncio.CancelledError:
            self.commands.append((0.0, 0.0, None))
            self.shutdown = True
            raise

    def _odom(self) -> Odometry:
        return Odometry(self.clock.now_s(), 1.0, 2.0, 0.5, 0.0, 0.0)

    def set_velocity(self, v_mps: float, w_radps: float, ttl_s: float | None = None) -> VelocityCommand:
        if not (math.isfinite(v_mps) and math.isfinite(w_radps)):
            raise ValueError("velocity must be finite")  # as BaseDriver does
        cmd = VelocityCommand(float(np.clip(v_mps, -self.max_v_mps, self.max_v_mps)),
                              float(np.clip(w_radps, -self.max_w_radps, self.max_w_radps)))
        self.commands.append((cmd.v_mps, cmd.w_radps, ttl_s))
        return cmd

    def stop(self) -> None:
        self.stops += 1
        self.commands.append((0.0, 0.0, None))

    def latest(self) -> Observation:
        now = self.clock.now_s()
        sonar = SonarScan(now, np.full(16, 2.0), np.full(16, now), 6.0)
        return Observation(now, self._odom(), sonar=sonar, battery_v=24.5)

    async def events(self) -> AsyncIterator[object]:
        while True:
            yield await self.queue.get()


def make_config(tmp_path: Path, **sections: dict[str, Any]) -> Config:
    data: dict[str, Any] = {"zmq": {"pub": f"ipc://{tmp_path}/pub", "rpc": f"ipc://{tmp_path}/rpc"}}
    for name, table in sections.items():
        data.setdefault(name, {}).update(table)
    return parse_config(data)


class Running:
    """``async with Running(daemon)``: the daemon's run() as a task; stopped and awaited on exit."""

    def __init__(self, daemon: Daemon) -> None:
        self.daemon = daemon
        self.task: asyncio.Task[None] | None = None

    async def __aenter__(self) -> Daemon:
        self.task = asyncio.create_task(self.daemon.run(), name="daemon")
        waiter = asyncio.create_task(self.daemon.running.wait())
        done, _ = await asyncio.wait({self.task, waiter}, timeout=10, return_when=asyncio.FIRST_COMPLETED)
        if self.task in done:
            waiter.cancel()
            await self.task  # raises what run() raised
        assert waiter in done, "daemon did not start"
        return self.daemon

    async def __aexit__(self, *exc: object) -> None:
        assert self.task is not None
        self.daemon.request_stop()
        await asyncio.wait_for(self.task, 5)


async def request(sock: zmq.asyncio.Socket, body: bytes | Any, *, raw: bool = False) -> dict[str, Any]:
    await sock.send(body if raw else msgpack.packb(body))
    assert await sock.poll(3000), "no reply"
    reply = msgpack.unpackb(await sock.recv())
    assert isinstance(reply, dict) and isinstance(reply["ok"], bool)
    if not reply["ok"]:
        assert isinstance(reply["error"], str) and reply["error"]
    return reply


def req_socket(ctx: zmq.asyncio.Context, endpoint: str, kind: int = zmq.REQ) -> zmq.asyncio.Socket:
    sock = ctx.socket(kind)
    sock.setsockopt(zmq.LINGER, 0)
    sock.connect(endpoint)
    return sock


async def subscribe(ctx: zmq.asyncio.Context, endpoint: str, *topics: str) -> zmq.asyncio.Socket:
    """A SUB socket (no linger) connected to ``endpoint``, subscribed to the wire prefix of each topic."""
    sub = ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.LINGER, 0)
    for t in topics:
        sub.setsockopt(zmq.SUBSCRIBE, topic_prefix(t))
    sub.connect(endpoint)
    return sub


def fake_daemon(tmp_path: Path, clock: Clock, **sections: dict[str, Any]) -> tuple[Daemon, FakeBase]:
    """A daemon on a fresh :class:`FakeBase` with :func:`make_config` ``(tmp_path, **sections)``; both returned."""
    base = FakeBase(clock)
    return Daemon(make_config(tmp_path, **sections), clock=clock, base=base), base


@contextlib.contextmanager
def zmq_context() -> Iterator[zmq.asyncio.Context]:
    """``with zmq_context() as ctx``: an asyncio ZeroMQ context, destroyed with linger 0 on exit (whatever
    sockets the test left open), so a failing test never hangs in ``term``."""
    ctx = zmq.asyncio.Context()
    try:
        yield ctx
    finally:
        ctx.destroy(linger=0)
