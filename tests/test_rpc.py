"""The command socket: REQ and DEALER clients, every kind of bad request, and the daemon answering after each.

The daemon runs in-process on a fake base (the protocol the runtime needs from ``drivers.base.BaseDriver``),
so these tests exercise the RPC layer and the runtime's command semantics without a simulator.
"""

from __future__ import annotations

import asyncio
import functools
import math
from collections.abc import AsyncIterator, Callable, Coroutine
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
import zmq
import zmq.asyncio

from b14d.config import Config, parse_config
from b14d.rpc import CommandError, CommandRegistry, Request
from b14d.runtime import Daemon
from behaviors.base import BehaviorOutput
from drivers.clock import Clock, ScaledClock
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


BAD_REQUESTS: list[tuple[Any, bool, str]] = [
    (b"\xc1\xc1 not msgpack", True, "not a msgpack map"),
    (b"", True, "not a msgpack map"),
    (msgpack.packb({"cmd": "status"}) + b"\x00", True, "not a msgpack map"),  # trailing garbage
    ([1, 2, 3], False, "must be a msgpack map"),
    ("status", False, "must be a msgpack map"),
    ({}, False, "lacks 'cmd'"),
    ({"command": "status"}, False, "lacks 'cmd'"),
    ({"cmd": 7}, False, "'cmd' must be a string"),
    ({"cmd": None}, False, "'cmd' must be a string"),
    ({"cmd": "fly"}, False, "unknown command 'fly'"),
    ({"cmd": "velocity", "v_mps": "fast"}, False, "'v_mps' must be a number"),
    ({"cmd": "velocity", "v_mps": True}, False, "'v_mps' must be a number"),
    ({"cmd": "velocity", "v_mps": [0.1]}, False, "'v_mps' must be a number"),
    ({"cmd": "velocity", "w_radps": float("nan")}, False, "finite"),
    ({"cmd": "velocity", "v_mps": float("inf")}, False, "finite"),
    ({"cmd": "velocity", "v_mps": 0.1, "ttl_s": -1}, False, "'ttl_s' must be > 0"),
    ({"cmd": "velocity", "v_mps": 0.1, "ttl_s": "long"}, False, "'ttl_s' must be a number"),
    ({"cmd": "velocity", "speed": 0.1}, False, "unknown argument(s) speed"),
    ({"cmd": "status", "verbose": True}, False, "unknown argument(s) verbose"),
    ({"cmd": "behavior", "name": 3}, False, "'name' must be a string"),
    ({"cmd": "behavior", "name": "dance"}, False, "unknown behaviour 'dance'"),
]


@arun
async def test_bad_requests_get_clear_errors_and_the_daemon_keeps_answering(tmp_path: Path) -> None:
    clock = ScaledClock(1.0)
    base = FakeBase(clock)
    daemon = Daemon(make_config(tmp_path), clock=clock, base=base)
    ctx = zmq.asyncio.Context()
    try:
        async with Running(daemon):
            sock = req_socket(ctx, daemon.config.zmq.rpc)
            for body, raw, fragment in BAD_REQUESTS:
                reply = await request(sock, body, raw=raw)
                assert not reply["ok"], body
                assert fragment in reply["error"], (body, reply)
                assert (await request(sock, {"cmd": "status"}))["ok"]
            assert base.commands == [(0.0, 0.0, None)]  # only the stop of the initial switch to idle
            sock.close()
    finally:
        ctx.destroy(linger=0)
    assert base.shutdown


@arun
async def test_status_velocity_stop_behavior(tmp_path: Path) -> None:
    clock = ScaledClock(1.0)
    base = FakeBase(clock)
    daemon = Daemon(make_config(tmp_path), clock=clock, base=base)
    ctx = zmq.asyncio.Context()
    try:
        async with Running(daemon):
            await asyncio.wait_for(daemon.ready.wait(), 5)
            sock = req_socket(ctx, daemon.config.zmq.rpc)
            status = await request(sock, {"cmd": "status"})
            assert status["ok"] and status["state"] == "running" and status["behavior"] == "idle"
            assert status["battery_v"] == 24.5 and status["bad_frames"] == 6 and status["bad_checksum"] == 1
            assert status["uptime_s"] >= 0 and status["camera"] is None

            reply = await request(sock, {"cmd": "velocity", "v_mps": 0.2, "w_radps": -0.1})
            assert reply == {"ok": True, "v_mps": 0.2, "w_radps": -0.1, "ttl_s": 1.0, "clamped": False,
                             "behavior": "teleop"}
            assert base.commands[-1] == (0.2, -0.1, 1.0)

            # Huge values are clamped, and the reply says so; ttl_s is clamped to the teleop maximum.
            reply = await request(sock, {"cmd": "velocity", "v_mps": 1e300, "w_radps": -2**62, "ttl_s": 1e9})
            assert reply["ok"] and reply["clamped"]
            assert (reply["v_mps"], reply["w_radps"], reply["ttl_s"]) == (0.5, -1.0, 10.0)

            reply = await request(sock, {"cmd": "behavior"})
            assert reply == {"ok": True, "behavior": "teleop", "available": ["idle", "teleop"]}
            stops = base.stops
            reply = await request(sock, {"cmd": "stop"})
            assert reply["ok"] and reply["behavior"] == "idle" and base.stops == stops + 1
            assert (await request(sock, {"cmd": "behavior", "name": "teleop"}))["behavior"] == "teleop"
            helped = await request(sock, {"cmd": "help"})
            assert {"status", "velocity", "stop", "behavior", "help"} <= set(helped["commands"])
            assert helped["commands"]["velocity"]["args"] == ["ttl_s", "v_mps", "w_radps"]
            sock.close()
    finally:
        ctx.destroy(linger=0)


@arun
async def test_velocity_refused_while_an_autonomous_behaviour_drives(tmp_path: Path) -> None:
    class Wander:
        name = "wander"

        def step(self, observation: Observation) -> BehaviorOutput:
            return BehaviorOutput(VelocityCommand(0.3, 0.0))

    clock = ScaledClock(1.0)
    base = FakeBase(clock)
    daemon = Daemon(make_config(tmp_path, behavior={"initial": "wander"}), clock=clock, base=base)
    daemon.add_behavior(Wander())
    ctx = zmq.asyncio.Context()
    try:
        async with Running(daemon):
            sock = req_socket(ctx, daemon.config.zmq.rpc)
            reply = await request(sock, {"cmd": "velocity", "v_mps": 0.1})
            assert not reply["ok"] and "'wander' is driving" in reply["error"]
            assert (await request(sock, {"cmd": "stop"}))["behavior"] == "idle"
            assert (await request(sock, {"cmd": "velocity", "v_mps": 0.1}))["ok"]
            sock.close()
    finally:
        ctx.destroy(linger=0)


@arun
async def test_dealer_clients_with_and_without_delimiter_and_many_at_once(tmp_path: Path) -> None:
    clock = ScaledClock(1.0)
    daemon = Daemon(make_config(tmp_path), clock=clock, base=FakeBase(clock))
    ctx = zmq.asyncio.Context()
    try:
        async with Running(daemon):
            ep = daemon.config.zmq.rpc
            dealer = req_socket(ctx, ep, zmq.DEALER)
            await dealer.send_multipart([b"", msgpack.packb({"cmd": "status", "id": 41})])
            frames = await asyncio.wait_for(dealer.recv_multipart(), 3)
            assert frames[0] == b"" and msgpack.unpackb(frames[1])["id"] == 41
            await dealer.send(msgpack.packb({"cmd": "status", "id": "x"}))  # no delimiter
            frames = await asyncio.wait_for(dealer.recv_multipart(), 3)
            assert len(frames) == 1 and msgpack.unpackb(frames[0])["id"] == "x"
            # Several frames after the envelope: refused, with a reply.
            await dealer.send_multipart([b"", b"a", b"b"])
            frames = await asyncio.wait_for(dealer.recv_multipart(), 3)
            assert "exactly one frame" in msgpack.unpackb(frames[-1])["error"]
            # Pipelined requests on one DEALER come back in order, ids matched.
            for i in range(20):
                await dealer.send_multipart([b"", msgpack.packb({"cmd": "behavior", "id": i})])
            ids = [msgpack.unpackb((await asyncio.wait_for(dealer.recv_multipart(), 3))[-1])["id"] for _ in range(20)]
            assert ids == list(range(20))
            clients = [req_socket(ctx, ep) for _ in range(8)]
            replies = await asyncio.gather(*(request(c, {"cmd": "status"}) for c in clients))
            assert all(r["ok"] for r in replies)
            for c in [dealer, *clients]:
                c.close()
    finally:
        ctx.destroy(linger=0)


@arun
async def test_oversized_request_drops_only_that_peer(tmp_path: Path) -> None:
    clock = ScaledClock(1.0)
    cfg = make_config(tmp_path, zmq={"max_request_bytes": 1024})
    daemon = Daemon(cfg, clock=clock, base=FakeBase(clock))
    ctx = zmq.asyncio.Context()
    try:
        async with Running(daemon):
            big = req_socket(ctx, cfg.zmq.rpc, zmq.DEALER)
            await big.send_multipart([b"", msgpack.packb({"cmd": "status", "pad": "x" * 100_000})])
            assert not await big.poll(300)
            other = req_socket(ctx, cfg.zmq.rpc)
            assert (await request(other, {"cmd": "status"}))["ok"]
            big.close()
            other.close()
    finally:
        ctx.destroy(linger=0)


@arun
async def test_handler_failures_and_timeouts_become_error_replies() -> None:
    registry = CommandRegistry()

    def boom(req: Request) -> dict[str, Any]:
        raise ZeroDivisionError("bad luck")

    async def slow(req: Request) -> dict[str, Any]:
        await asyncio.sleep(10)
        return {}

    def refuse(req: Request) -> dict[str, Any]:
        raise CommandError("refuse: not today")

    def echo(req: Request) -> dict[str, Any]:
        return {"x": req.number("x"), "flag": req.boolean("flag", False), "s": req.string("s", "")}

    registry.register("boom", boom)
    registry.register("slow", slow)
    registry.register("refuse", refuse)
    registry.register("echo", echo, args=("x", "flag", "s"))
    with pytest.raises(ValueError, match="already registered"):
        registry.register("echo", echo)
    reply = await registry.dispatch(msgpack.packb({"cmd": "boom"}))
    assert reply == {"ok": False, "error": "internal error: ZeroDivisionError: bad luck"}
    reply = await registry.dispatch(msgpack.packb({"cmd": "slow"}), timeout_s=0.05)
    assert reply == {"ok": False, "error": "slow: timed out after 0.05 s"}
    assert (await registry.dispatch(msgpack.packb({"cmd": "refuse"})))["error"] == "refuse: not today"
    reply = await registry.dispatch(msgpack.packb({"cmd": "echo", "x": 3, "id": [1]}))
    assert reply == {"ok": True, "x": 3.0, "flag": False, "s": "", "id": [1]}
    reply = await registry.dispatch(msgpack.packb({"cmd": "echo"}))
    assert reply["error"] == "echo: missing argument 'x'"
    reply = await registry.dispatch(msgpack.packb({"cmd": "echo", "x": 1, "flag": "yes"}))
    assert "'flag' must be true or false" in reply["error"]
    reply = await registry.dispatch(msgpack.packb({"cmd": "echo", "x": 2**64 - 1}))
    assert reply["ok"] and reply["x"] == float(2**64 - 1)
    reply = await registry.dispatch(msgpack.packb({1: 2}), max_bytes=100)
    assert not reply["ok"]  # non-string map keys are refused by the decoder
    reply = await registry.dispatch(b"\x92" * 5000)  # deeply nested garbage
    assert not reply["ok"]
