"""The daemon: runtime semantics on a fake base, then end to end on the simulator (in-process, CLI, pty)."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
import zmq
import zmq.asyncio
from zmqtools import FakeBase, Running, arun, fake_daemon, make_config, req_socket, request, subscribe, zmq_context

from b14d.cli import main as cli_main
from b14d.config import ConfigError
from b14d.notify import Notifier
from b14d.runtime import Daemon
from b14d.wire import Message, decode
from behaviors.base import BehaviorOutput
from drivers.clock import ScaledClock
from drivers.types import BumpState, IrScan, Observation, Odometry, SonarScan, VelocityCommand

REPO = Path(__file__).resolve().parent.parent
B14D = [sys.executable, "-m", "b14d.cli"]


async def collect(sub: zmq.asyncio.Socket, until: set[str], timeout_s: float = 10.0) -> dict[str, list[Message]]:
    """Messages by topic until every topic in ``until`` has been seen at least once."""
    got: dict[str, list[Message]] = {}
    deadline = time.monotonic() + timeout_s
    while not until <= set(got):
        remaining = deadline - time.monotonic()
        assert remaining > 0, f"saw only {sorted(got)} of {sorted(until)}"
        if await sub.poll(int(remaining * 1000)):
            msg = decode(await sub.recv())
            got.setdefault(msg.topic, []).append(msg)
    return got


# ---------------------------------------------------------------------------------------- on a fake base


@arun
async def test_telemetry_status_and_notify_order(tmp_path: Path) -> None:
    notify_path = str(tmp_path / "notify")
    nsock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    nsock.bind(notify_path)
    clock = ScaledClock(1.0)
    base = FakeBase(clock)
    notifier = Notifier(notify_path, watchdog_interval_s=0.3)
    daemon = Daemon(make_config(tmp_path, zmq={"status_hz": 5.0}), clock=clock, base=base, notifier=notifier)
    with zmq_context() as ctx:
        async with Running(daemon):
            sub = await subscribe(ctx, daemon.config.zmq.pub, "odom", "status", "sonar", "ir", "bump")
            now = clock.now_s()
            for _ in range(3):  # published while the subscription settles; some may be lost, one must arrive
                await base.queue.put(SonarScan(now, np.full(16, 1.5), np.full(16, now), 6.0))
                await base.queue.put(IrScan(now, np.arange(16, dtype=np.int64)))
                await base.queue.put(BumpState(now, (True, False)))
                await asyncio.sleep(0.15)
            got = await collect(sub, {"odom", "status", "sonar", "ir", "bump"})
            odom = got["odom"][-1].body
            assert (odom["x_m"], odom["y_m"], odom["theta_rad"]) == (1.0, 2.0, 0.5)
            assert got["sonar"][-1].body["ranges_m"] == [1.5] * 16
            assert got["ir"][-1].body["values"] == list(range(16))
            assert got["bump"][-1].body == {**got["bump"][-1].body, "panels": [True, False], "any": True}
            status = got["status"][-1].body
            assert status["state"] == "running" and status["behavior"] == "idle" and status["battery_v"] == 24.5
            seqs = [m.seq for m in got["odom"]]
            assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
            await asyncio.sleep(0.4)  # at least one more watchdog interval
            sub.close()
    nsock.settimeout(0.5)
    datagrams: list[str] = []
    with contextlib.suppress(TimeoutError):
        while True:
            datagrams.append(nsock.recv(4096).decode())
    nsock.close()
    kinds = [d.split("\n")[0].split("=")[0] for d in datagrams]
    assert kinds[0] == "READY" and kinds[-1] == "STOPPING"
    assert kinds.count("WATCHDOG") >= 2
    assert kinds.index("WATCHDOG") > kinds.index("READY")
    assert base.shutdown and base.commands[-1] == (0.0, 0.0, None)


@arun
async def test_teleop_holds_then_expires(tmp_path: Path) -> None:
    clock = ScaledClock(10.0)  # 10x: a 1 s ttl passes in 0.1 s
    daemon, base = fake_daemon(tmp_path, clock)
    with zmq_context() as ctx:
        async with Running(daemon):
            await asyncio.wait_for(daemon.ready.wait(), 5)
            sock = req_socket(ctx, daemon.config.zmq.rpc)
            assert (await request(sock, {"cmd": "velocity", "v_mps": 0.25, "ttl_s": 1.0}))["ok"]
            await clock.sleep(2.0)
            sock.close()
    moving = [c for c in base.commands if c[0] == 0.25]
    # The RPC itself, then the control loop re-issuing every 0.1 s with the short behaviour ttl, for ~1 s.
    assert 5 <= len(moving) <= 13
    assert moving[1][2] == daemon.config.behavior.command_ttl_s
    last_moving = max(i for i, c in enumerate(base.commands) if c[0] == 0.25)
    assert any(c[:2] == (0.0, 0.0) for c in base.commands[last_moving + 1:])  # then a zero command


@arun
async def test_camera_failure_is_reported_and_sonar_keeps_publishing(tmp_path: Path) -> None:
    pytest.importorskip("drivers.camera")
    clock = ScaledClock(1.0)
    base = FakeBase(clock)
    cfg = make_config(tmp_path, camera={"url": f"file://{tmp_path}/no-such-clip.mp4"})
    daemon = Daemon(cfg, clock=clock, base=base)
    with zmq_context() as ctx:
        async with Running(daemon):
            sub = await subscribe(ctx, cfg.zmq.pub, "odom", "status")
            got = await collect(sub, {"odom", "status"})
            camera = got["status"][-1].body["camera"]
            assert camera["state"] == "failed" and "no-such-clip" in str(camera)
            sub.close()


@pytest.mark.parametrize("fault", ["raises", "nan"])
@arun
async def test_faulty_behaviour_stops_robot_and_falls_back_to_idle(tmp_path: Path, fault: str) -> None:
    class Broken:
        name = "broken"

        def step(self, observation: Observation) -> BehaviorOutput:
            if fault == "raises":
                raise RuntimeError("oops")
            return BehaviorOutput(VelocityCommand(float("nan"), 0.0))

    clock = ScaledClock(1.0)
    daemon, base = fake_daemon(tmp_path, clock, behavior={"initial": "broken"})
    daemon.add_behavior(Broken())
    async with Running(daemon):
        for _ in range(100):
            if daemon.active_behavior == "idle":
                break
            await asyncio.sleep(0.02)
    assert daemon.active_behavior == "idle" and base.stops >= 2


@arun
async def test_events_reach_sinks_and_extra_tasks_run(tmp_path: Path) -> None:
    class Emitter:
        name = "emit"

        def step(self, observation: Observation) -> BehaviorOutput:
            return BehaviorOutput(None, (("sample", observation.stamp_s),))

    clock = ScaledClock(1.0)
    daemon = Daemon(make_config(tmp_path, behavior={"initial": "emit"}), clock=clock, base=FakeBase(clock))
    daemon.add_behavior(Emitter())
    events: list[object] = []
    seen: list[object] = []
    daemon.add_event_sink(events.append)
    daemon.add_observer(seen.append)
    mapper_ran = asyncio.Event()

    async def mapper() -> None:
        mapper_ran.set()
        await asyncio.Event().wait()

    daemon.add_task("mapper", mapper)
    async with Running(daemon):
        await asyncio.wait_for(mapper_ran.wait(), 5)
        for _ in range(100):
            if events and seen:
                break
            await asyncio.sleep(0.02)
    assert events and events[0][0] == "sample"  # type: ignore[index]
    assert seen


@arun
async def test_endpoint_that_does_not_bind_names_the_key(tmp_path: Path) -> None:
    clock = ScaledClock(1.0)
    cfg = make_config(tmp_path, zmq={"pub": "ipc:///nonexistent-dir/x/pub"})
    with pytest.raises(ConfigError) as exc:
        await Daemon(cfg, clock=clock, base=FakeBase(clock)).run()
    assert exc.value.key == "zmq.pub"
    with pytest.raises(ConfigError) as exc:
        await Daemon(make_config(tmp_path, behavior={"initial": "nosuch"}), clock=clock, base=FakeBase(clock)).run()
    assert exc.value.key == "behavior.initial"


# ---------------------------------------------------------------------------------------- the CLI


def test_check_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = tmp_path / "good.toml"
    good.write_text('[zmq]\npub = "tcp://127.0.0.1:0"\n')
    assert cli_main(["run", "--config", str(good), "--check-config"]) == 0
    out = capsys.readouterr().out
    assert "configuration OK" in out and "sim://bu-lab?speed=1" in out
    bad = tmp_path / "bad.toml"
    bad.write_text('[zmq]\npub = "nowhere"\n[base]\nmax_v_mps = "fast"\nwheels = 3\n')
    assert cli_main(["run", "--config", str(bad), "--check-config"]) == 2
    err = capsys.readouterr().err
    assert "zmq.pub" in err and "base.max_v_mps" in err and "base.wheels" in err
    assert cli_main(["run", "--check-config", "--base", "carrier-pigeon://coop"]) == 2
    assert "base.url" in capsys.readouterr().err
    assert cli_main(["run", "--check-config", "--pub", "tcp://127.0.0.1:1", "--rpc", "tcp://127.0.0.1:1"]) == 2
    assert "must differ" in capsys.readouterr().err


def test_bad_config_exits_2_without_starting(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[zmq]\nrpc = 5\n')
    proc = subprocess.run([*B14D, "run", "--config", str(bad)], capture_output=True, text=True, timeout=60,
                          cwd=REPO, check=False)
    assert proc.returncode == 2
    assert "zmq.rpc" in proc.stderr and "must be a string" in proc.stderr


# ---------------------------------------------------------------------------------------- on the simulator

def _sim_available() -> bool:
    try:
        import drivers.base
        import drivers.sim.inprocess
        import drivers.sim.pty_server  # noqa: F401
    except ImportError:
        return False
    return True


needs_sim = pytest.mark.skipif(not _sim_available(), reason="base driver or simulator not built yet")


@needs_sim
@arun
async def test_in_process_sim_publishes_and_velocity_moves_the_robot(tmp_path: Path) -> None:
    cfg = make_config(tmp_path, base={"url": "sim://bu-lab?speed=10&seed=3"}, zmq={"status_hz": 2.0})
    daemon = Daemon(cfg)
    with zmq_context() as ctx:
        async with Running(daemon):
            sub = await subscribe(ctx, cfg.zmq.pub, "odom", "sonar", "status", "ir")
            await asyncio.wait_for(daemon.ready.wait(), 20)
            robot = daemon.transport.robot
            x0, y0, _ = robot.true_pose()
            got = await collect(sub, {"odom", "sonar", "status", "ir"})
            assert len(got["sonar"][-1].body["ranges_m"]) == 16
            assert all(0 < r <= 6.0 for r in got["sonar"][-1].body["ranges_m"])
            assert got["status"][-1].body["state"] == "running"
            sock = req_socket(ctx, cfg.zmq.rpc)
            reply = await request(sock, {"cmd": "velocity", "v_mps": 0.3, "w_radps": 0.0, "ttl_s": 2.0})
            assert reply["ok"] and reply["v_mps"] == 0.3
            await daemon.clock.sleep(2.5)  # simulated seconds: the command held for 2 s, then the robot stops
            x1, y1, _ = robot.true_pose()
            moved = math.hypot(x1 - x0, y1 - y0)
            assert 0.3 < moved < 0.7  # about 0.3 m/s x 2 s, less the acceleration ramp
            await daemon.clock.sleep(1.0)
            assert abs(robot.measured_velocity[0]) < 0.01  # stopped after the ttl
            odom = daemon.observation()
            assert odom is not None and abs(math.hypot(odom.odom.x_m, odom.odom.y_m) - moved) < 0.05
            sock.close()
            sub.close()


class _RecordingFirmware:
    """A firmware whose host input is decoded and kept (to check what the daemon sent last)."""

    def __init__(self, seed: int = 0, faults: str | None = None) -> None:
        from drivers.rflex.codec import FrameDecoder
        from drivers.sim.faults import FaultConfig
        from drivers.sim.firmware import Firmware
        from drivers.sim.robot import SimRobot
        from drivers.sim.world import load_world

        self.robot = SimRobot(load_world("bu-lab"), seed=seed)
        fault_cfg = FaultConfig.from_spec(faults) if faults else None

        outer = self

        class Recording(Firmware):
            def receive(self, data: bytes) -> None:
                outer.host_frames.extend(outer.decoder.feed(data))
                super().receive(data)

        self.firmware = Recording(self.robot, faults=fault_cfg, seed=seed)
        self.decoder = FrameDecoder()
        self.host_frames: list[Any] = []

    def axis_commands(self) -> list[tuple[int, int]]:
        from drivers.rflex.messages import AxisSetDir, decode_message

        out = []
        for frame in self.host_frames:
            with contextlib.suppress(Exception):
                msg = decode_message(frame)
                if isinstance(msg, AxisSetDir):
                    out.append((msg.axis, msg.velocity))
        return out


@needs_sim
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_sends_zero_velocity_and_exits_0(tmp_path: Path, signum: int) -> None:
    """The CLI as a subprocess on a pty served by this test: drive, SIGTERM, check the last axis commands."""
    import threading

    from drivers.sim.pty_server import PtyServer

    speed = 5.0
    rec = _RecordingFirmware(seed=2)
    server = PtyServer(rec.firmware, ScaledClock(speed))  # type: ignore[arg-type]
    path = server.open()
    stop = threading.Event()

    def serve() -> None:
        async def main() -> None:
            task = asyncio.create_task(server.serve())
            await asyncio.to_thread(stop.wait)
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task

        asyncio.run(main())

    thread = threading.Thread(target=serve, name="pty-sim")
    thread.start()
    pub, rpc = f"ipc://{tmp_path}/pub", f"ipc://{tmp_path}/rpc"
    proc = subprocess.Popen([*B14D, "run", "--base", f"pty://{path}?speed={speed:g}", "--pub", pub, "--rpc", rpc],
                            cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    ctx = zmq.Context()
    try:
        req = ctx.socket(zmq.REQ)
        req.setsockopt(zmq.LINGER, 0)
        req.connect(rpc)
        state = ""
        deadline = time.monotonic() + 60
        while state != "running":
            assert time.monotonic() < deadline and proc.poll() is None, "daemon did not start"
            req.send(msgpack.packb({"cmd": "status"}))
            if req.poll(2000):
                state = msgpack.unpackb(req.recv())["state"]
            else:  # a REQ socket cannot send twice: start over
                req.close()
                req = ctx.socket(zmq.REQ)
                req.setsockopt(zmq.LINGER, 0)
                req.connect(rpc)
            time.sleep(0.1)
        req.send(msgpack.packb({"cmd": "velocity", "v_mps": 0.3, "w_radps": 0.2, "ttl_s": 10.0}))
        assert req.poll(5000) and msgpack.unpackb(req.recv())["ok"]
        time.sleep(0.5)
        assert any(v > 0 for axis, v in rec.axis_commands() if axis == 0)  # it was driving
        t0 = time.monotonic()
        proc.send_signal(signum)
        status = proc.wait(timeout=30)
        exit_s = time.monotonic() - t0
        req.close()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        stop.set()
        thread.join()
        server.close()
        ctx.destroy(linger=0)
    _, err = proc.communicate()
    assert status == 0, err.decode()
    commands = rec.axis_commands()
    last = dict(commands)  # the last command of each axis
    assert last == {0: 0, 1: 0}, commands[-6:]
    assert exit_s < 30  # the 2 s target is checked by the benchmark (no timing assertions in tests)


class _PtySim:
    """A firmware on a pty served in this test's event loop; ``path`` may be a stable symlink to it."""

    def __init__(self, rec: _RecordingFirmware, speed: float, link: Path | None = None) -> None:
        from drivers.sim.pty_server import PtyServer

        self.rec = rec
        self.clock = ScaledClock(speed)
        self.link = link
        self.server = PtyServer(rec.firmware, self.clock)  # type: ignore[arg-type]
        self.task: asyncio.Task[None] | None = None

    def start(self) -> str:
        path = self.server.open()
        if self.link is not None:
            tmp = self.link.with_suffix(".new")
            tmp.symlink_to(path)
            tmp.replace(self.link)  # atomic: like udev re-pointing /dev/serial/by-id/...
        self.task = asyncio.create_task(self.server.serve(), name="pty-sim")
        return str(self.link) if self.link is not None else path

    async def stop(self) -> None:
        if self.task is not None:
            self.task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self.task
        self.server.close()


async def _wait_state(daemon: Daemon, state: str, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while daemon.status()["state"] != state:
        assert time.monotonic() < deadline, f"state stayed {daemon.status()['state']!r}, expected {state!r}"
        await asyncio.sleep(0.02)


@needs_sim
@arun
async def test_pty_with_corrupted_bytes_keeps_odometry_true(tmp_path: Path) -> None:
    speed = 10.0
    rec = _RecordingFirmware(seed=5, faults="corrupt:0.01")
    sim_pty = _PtySim(rec, speed)
    path = sim_pty.start()
    cfg = make_config(tmp_path, base={"url": f"pty://{path}?speed={speed:g}"})
    daemon = Daemon(cfg)
    assert daemon.clock.speed == speed
    ctx = zmq.asyncio.Context()
    try:
        async with Running(daemon):
            await asyncio.wait_for(daemon.ready.wait(), 30)
            sock = req_socket(ctx, cfg.zmq.rpc)
            robot = rec.robot
            t0_m, r0_rad = robot.encoder_translation_m, robot.encoder_rotation_rad
            x0, y0, _ = robot.true_pose()
            odoms: list[Odometry] = []
            daemon.add_observer(lambda v: odoms.append(v) if isinstance(v, Odometry) else None)
            # A gentle arc for ~6 simulated seconds, renewing the command like a teleop client.
            for _ in range(6):
                assert (await request(sock, {"cmd": "velocity", "v_mps": 0.25, "w_radps": 0.15, "ttl_s": 1.5}))["ok"]
                await daemon.clock.sleep(1.0)
            assert (await request(sock, {"cmd": "stop"}))["ok"]
            await daemon.clock.sleep(1.5)  # stopped and the last reports in
            obs = daemon.observation()
            assert obs is not None
            odom = obs.odom
            true_dist = robot.encoder_translation_m - t0_m
            true_turn = robot.encoder_rotation_rad - r0_rad
            assert true_dist > 1.0 and true_turn > 0.5
            # The daemon's odometry integrates the simulator's wheel encoders: its path length and heading must
            # agree with them within 2 % despite the corrupted frames.
            path_m = sum(math.hypot(b.x_m - a.x_m, b.y_m - a.y_m) for a, b in itertools.pairwise(odoms))
            assert abs(path_m - true_dist) <= 0.02 * true_dist, (path_m, true_dist)
            assert abs(odom.theta_rad - true_turn) <= 0.02 * true_turn, (odom.theta_rad, true_turn)
            # Against the true pose the simulator adds floor drift the encoders cannot see (a few %, by design).
            x1, y1, _ = robot.true_pose()
            chord_true = math.hypot(x1 - x0, y1 - y0)
            assert abs(math.hypot(odom.x_m, odom.y_m) - chord_true) <= 0.05 * true_dist
            status = (await request(sock, {"cmd": "status"}))
            assert status["bad_frames"] > 0 and status["frames_ok"] > 100
            assert status["bad_frames"] == status["stats"]["bad_frames"]
            sock.close()
    finally:
        ctx.destroy(linger=0)
        await sim_pty.stop()


@needs_sim
@arun
async def test_pty_peer_closing_disconnects_and_reconnects_on_the_same_path(tmp_path: Path) -> None:
    speed = 10.0
    rec = _RecordingFirmware(seed=6)
    link = tmp_path / "ttyB14"
    first = _PtySim(rec, speed, link)
    path = first.start()
    cfg = make_config(tmp_path, base={"url": f"pty://{path}?speed={speed:g}", "reconnect_backoff_s": [0.5, 1.0]},
                      zmq={"status_hz": 5.0})
    nsock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    nsock.bind(str(tmp_path / "notify"))
    nsock.setblocking(False)
    lines: list[str] = []
    # Read as systemd does, while the daemon runs (a datagram socket queues only ~10 datagrams).
    asyncio.get_running_loop().add_reader(nsock.fileno(), lambda: lines.extend(nsock.recv(4096).decode().splitlines()))
    daemon = Daemon(cfg, notifier=Notifier(str(tmp_path / "notify")))
    second: _PtySim | None = None
    ctx = zmq.asyncio.Context()
    try:
        async with Running(daemon):
            await asyncio.wait_for(daemon.ready.wait(), 30)
            sub = await subscribe(ctx, cfg.zmq.pub, "status")
            sock = req_socket(ctx, cfg.zmq.rpc)
            assert (await request(sock, {"cmd": "velocity", "v_mps": 0.2, "ttl_s": 10.0}))["ok"]
            await daemon.clock.sleep(1.0)
            await first.stop()  # the peer goes away
            await _wait_state(daemon, "disconnected")
            reply = await request(sock, {"cmd": "velocity", "v_mps": 0.2})
            assert not reply["ok"] and "disconnected" in reply["error"]
            await daemon.clock.sleep(2.0)  # retries fail meanwhile (the symlink points at a dead pty)
            assert daemon.status()["state"] in ("disconnected", "connecting")
            second = _PtySim(rec, speed, link)  # same firmware and robot: the base kept running
            second.start()
            await _wait_state(daemon, "running")
            states: list[str] = []
            deadline = time.monotonic() + 10
            while "running" not in states and time.monotonic() < deadline:
                if await sub.poll(500):
                    states.append(decode(await sub.recv()).body["state"])
            assert "running" in states
            assert daemon.status()["stats"]["link_losses"] >= 1
            assert (await request(sock, {"cmd": "status"}))["state"] == "running"
            sock.close()
            sub.close()
    finally:
        ctx.destroy(linger=0)
        if second is not None:
            await second.stop()
    # After the link went, the robot was stopped: the firmware's failsafe on the dead link at least (the host
    # cannot reach a base it lost), and the host's first commands after reconnecting are zero.
    assert abs(rec.robot.measured_velocity[0]) < 0.01
    # systemd saw the state changes: ready, disconnected, running again, stopping.
    await asyncio.sleep(0.1)
    asyncio.get_running_loop().remove_reader(nsock.fileno())
    nsock.close()
    statuses = [x for x in lines if x.startswith("STATUS=base ")]
    assert lines[0] == "READY=1" and lines[-2] == "STOPPING=1"
    i_down = next(i for i, x in enumerate(statuses) if x.startswith("STATUS=base disconnected"))
    assert any(x.startswith("STATUS=base running") for x in statuses[i_down:])


@needs_sim
@arun
async def test_sim_camera_feeds_visual_sonar(tmp_path: Path) -> None:
    pytest.importorskip("drivers.sim.camera")
    cfg = make_config(tmp_path, base={"url": "sim://bu-lab?speed=5&seed=1"},
                      camera={"url": "sim://", "image_hz": 2.0, "image_width_px": 80}, zmq={"status_hz": 5.0})
    daemon = Daemon(cfg)
    with zmq_context() as ctx:
        async with Running(daemon):
            sub = await subscribe(ctx, cfg.zmq.pub, "vsonar", "status", "sonar", "image")
            got = await collect(sub, {"vsonar", "status", "sonar", "image"}, timeout_s=30)
            img = got["image"][-1].body
            import cv2
            import numpy as np

            decoded = cv2.imdecode(np.frombuffer(img["data"], np.uint8), cv2.IMREAD_GRAYSCALE)
            assert img["format"] == "jpeg" and decoded.shape == (img["height"], img["width"]) == (60, 80)
            vs = got["vsonar"][-1].body
            assert len(vs["heights"]) == 8 and all(0.0 <= h <= 1.0 for h in vs["heights"])
            assert len(vs["ranges_m"]) == 8
            statuses = [m.body["camera"] for m in got["status"] if m.body["camera"] is not None]
            assert statuses and statuses[-1]["url"] == "sim://"
            obs = daemon.observation()
            assert obs is not None and obs.vsonar is not None
            sub.close()


@needs_sim
def test_port_that_does_not_open_is_fatal_never_the_simulator(tmp_path: Path) -> None:
    pub, rpc = f"ipc://{tmp_path}/pub", f"ipc://{tmp_path}/rpc"
    proc = subprocess.run([*B14D, "run", "--base", f"serial://{tmp_path}/no-such-tty", "--pub", pub, "--rpc", rpc],
                          capture_output=True, text=True, timeout=60, cwd=REPO, check=False)
    assert proc.returncode == 1
    assert "fatal: PortOpenError" in proc.stderr and "no-such-tty" in proc.stderr
    assert "sim://" not in proc.stderr and "base running" not in proc.stderr


@needs_sim
@arun
async def test_silent_port_fails_the_handshake(tmp_path: Path) -> None:
    """A port that opens but where no base answers: HardwareError at start (not a hang, not a simulator)."""
    import tty

    from drivers.errors import HardwareError

    master, slave = os.openpty()
    try:
        tty.setraw(slave)
        cfg = make_config(tmp_path, base={"url": f"pty://{os.ttyname(slave)}?speed=10"})
        with pytest.raises(ExceptionGroup) as exc:
            await Daemon(cfg).run()
        assert exc.group_contains(HardwareError)
    finally:
        os.close(master)
        os.close(slave)
