"""The command socket: REQ and DEALER clients, every kind of bad request, and the daemon answering after each.

The daemon runs in-process on a fake base (the protocol the runtime needs from ``drivers.base.BaseDriver``),
so these tests exercise the RPC layer and the runtime's command semantics without a simulator.
"""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import msgpack
import pytest
import zmq
import zmq.asyncio
from zmqtools import FakeBase, Running, arun, fake_daemon, make_config, req_socket, request, zmq_context

from b14d.rpc import CommandError, CommandRegistry, Request
from b14d.runtime import Daemon
from behaviors.base import BehaviorOutput
from drivers.clock import ScaledClock
from drivers.types import Observation, VelocityCommand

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
    daemon, base = fake_daemon(tmp_path, clock)
    with zmq_context() as ctx:
        async with Running(daemon):
            sock = req_socket(ctx, daemon.config.zmq.rpc)
            for body, raw, fragment in BAD_REQUESTS:
                reply = await request(sock, body, raw=raw)
                assert not reply["ok"], body
                assert fragment in reply["error"], (body, reply)
                assert (await request(sock, {"cmd": "status"}))["ok"]
            assert base.commands == [(0.0, 0.0, None)]  # only the stop of the initial switch to idle
            sock.close()
    assert base.shutdown


@arun
async def test_status_velocity_stop_behavior(tmp_path: Path) -> None:
    clock = ScaledClock(1.0)
    daemon, base = fake_daemon(tmp_path, clock)
    with zmq_context() as ctx:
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


@arun
async def test_velocity_refused_while_an_autonomous_behaviour_drives(tmp_path: Path) -> None:
    class Wander:
        name = "wander"

        def step(self, observation: Observation) -> BehaviorOutput:
            return BehaviorOutput(VelocityCommand(0.3, 0.0))

    clock = ScaledClock(1.0)
    daemon, _ = fake_daemon(tmp_path, clock, behavior={"initial": "wander"})
    daemon.add_behavior(Wander())
    with zmq_context() as ctx:
        async with Running(daemon):
            sock = req_socket(ctx, daemon.config.zmq.rpc)
            reply = await request(sock, {"cmd": "velocity", "v_mps": 0.1})
            assert not reply["ok"] and "'wander' is driving" in reply["error"]
            assert (await request(sock, {"cmd": "stop"}))["behavior"] == "idle"
            assert (await request(sock, {"cmd": "velocity", "v_mps": 0.1}))["ok"]
            sock.close()


@arun
async def test_dealer_clients_with_and_without_delimiter_and_many_at_once(tmp_path: Path) -> None:
    clock = ScaledClock(1.0)
    daemon = Daemon(make_config(tmp_path), clock=clock, base=FakeBase(clock))
    with zmq_context() as ctx:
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


@arun
async def test_oversized_request_drops_only_that_peer(tmp_path: Path) -> None:
    clock = ScaledClock(1.0)
    cfg = make_config(tmp_path, zmq={"max_request_bytes": 1024})
    daemon = Daemon(cfg, clock=clock, base=FakeBase(clock))
    with zmq_context() as ctx:
        async with Running(daemon):
            big = req_socket(ctx, cfg.zmq.rpc, zmq.DEALER)
            await big.send_multipart([b"", msgpack.packb({"cmd": "status", "pad": "x" * 100_000})])
            assert not await big.poll(300)
            other = req_socket(ctx, cfg.zmq.rpc)
            assert (await request(other, {"cmd": "status"}))["ok"]
            big.close()
            other.close()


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
