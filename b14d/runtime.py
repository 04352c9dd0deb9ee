"""The supervisor: one :class:`Daemon` composes the base driver, telemetry, commands, behaviours and camera.

Structure (``../shared/STYLE.md``, structured concurrency): :meth:`Daemon.run` acquires its resources
transactionally in an :class:`contextlib.AsyncExitStack` (ZeroMQ sockets, notifier, camera, executor: each
undo registered right after its acquisition), then runs ONE :class:`asyncio.TaskGroup` of named tasks:

==========  ==================================================================================================
base        ``BaseDriver.run``: owns the serial link (open, start-up sequence, reconnect, shutdown sequence)
ready       waits for the base handshake, then ``READY=1``
telemetry   base events (odometry, sonar, IR, bumpers) -> observers and the PUB socket
publish     :meth:`Publisher.run`: sends rate-limited messages when their period is over
status      ``status`` at ``zmq.status_hz`` and at once on a state change (+ systemd ``STATUS=``)
rpc         the command socket
control     the behaviour slot: steps the ONE active behaviour every ``behavior.period_s``, applies its
            velocity command, hands its events to the event sinks, and sends ``WATCHDOG=1`` while healthy
camera      (only with ``camera.url``) visual sonar from the latest frame, extracted in a named executor
+ extra     tasks added with :meth:`Daemon.add_task` (the ``mapper`` and ``fusion`` slots, recorders, ...)
==========  ==================================================================================================

A crash in any task cancels the others and surfaces from :meth:`run` (as an ``ExceptionGroup``); the base
driver stops the motors in its cancellation path. Shutdown is the same path on purpose:
:meth:`Daemon.request_stop` (the CLI wires SIGTERM/SIGINT to it) sends ``STOPPING=1`` and unwinds the task
group, so the driver sends zero velocity and its shutdown sequence, the exit stack closes files and sockets,
and :meth:`run` returns normally.

Behaviours follow ``behaviors.base.Behavior``: a ``name`` and ``step(observation) -> BehaviorOutput``
(command and events). A ``None`` command means "no command this tick"; the driver's host-side watchdog then
stops the robot after ``base.command_timeout_s``. Built in: ``idle`` (commands zero) and ``teleop`` (holds
the latest ``velocity`` RPC for its ``ttl_s``). A ``velocity``
command is accepted under ``idle`` (switching to ``teleop``) or ``teleop``; an autonomous behaviour must be
switched off first. ``stop`` always stops the robot and switches to ``idle``.

The control path is *healthy* (so ``WATCHDOG=1`` is sent, at a third of ``$WATCHDOG_USEC``) while the control
loop ticks, the base task is alive and, when the link is up, odometry is fresh. A link that is down and being
retried is healthy (the driver reconnects with backoff; systemd restarting us would not help).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import dataclasses
import logging
import math
import time
import urllib.parse
from collections.abc import AsyncIterator, Awaitable, Callable, Mapping
from typing import TYPE_CHECKING, Any, Protocol

import zmq
import zmq.asyncio

from b14d.config import Config, ConfigError
from b14d.notify import Notifier
from b14d.publisher import Publisher
from b14d.rpc import CommandError, CommandRegistry, Request, RpcServer
from b14d.wire import finite_or_none, payload_for, vsonar_payload
from behaviors.base import Behavior, Idle, Teleop
from drivers.clock import Clock
from drivers.transport import clock_for_url, open_transport
from drivers.types import Observation, VelocityCommand, VisualSonar

if TYPE_CHECKING:
    from drivers.camera import Camera
    from drivers.vsonar import VisualSonarParams

__all__ = ["BaseLike", "Daemon"]

log = logging.getLogger(__name__)

Event = object
EventSink = Callable[[Event], None]
Observer = Callable[[object], None]
PublishObserver = Callable[[str, Mapping[str, Any], float], None]


class BaseLike(Protocol):
    """The part of ``drivers.base.BaseDriver`` the runtime uses (tests substitute a fake)."""

    @property
    def state(self) -> str: ...

    @property
    def stats(self) -> Mapping[str, int]: ...

    async def run(self, ready: asyncio.Event | None = None) -> None: ...

    def set_velocity(self, v_mps: float, w_radps: float, ttl_s: float | None = None) -> VelocityCommand: ...

    def stop(self) -> None: ...

    def latest(self) -> Observation: ...

    def events(self) -> AsyncIterator[object]: ...


# Keys of the status map that components may not claim with add_status_provider.
_STATUS_KEYS = frozenset({"state", "ready", "battery_v", "frames_ok", "bad_frames", "bad_checksum", "bad_length",
                          "missing_end", "uptime_s", "behavior", "camera", "base_url", "stats", "published_dropped"})


class _ShutdownRequestedError(Exception):
    """Raised inside the task group to unwind it for an orderly stop (never escapes :meth:`Daemon.run`)."""


class Daemon:
    """The on-robot service for one base. Build, optionally extend (:meth:`add_behavior`, :meth:`add_task`,
    :meth:`add_observer`, :meth:`add_event_sink`, ``registry.register``), then ``await run()``.

    ``clock``/``base``/``notifier`` are injectable (tests); by default the clock comes from the base URL
    (``drivers.transport.clock_for_url``), the base is ``drivers.base.BaseDriver`` on that URL, and the
    notifier is disabled. ``transport`` (optional) is handed to the driver instead of the URL, so a test can
    keep a handle on the simulator's ground truth.
    """

    def __init__(
        self,
        config: Config,
        *,
        clock: Clock | None = None,
        base: BaseLike | None = None,
        transport: Any = None,
        notifier: Notifier | None = None,
        zmq_context: zmq.asyncio.Context | None = None,
    ) -> None:
        self.config = config
        self.clock: Clock = clock if clock is not None else clock_for_url(config.base.url)
        self._base_override = base
        self._transport = transport
        self.notifier = notifier if notifier is not None else Notifier(None)
        self._ctx_override = zmq_context
        self.registry = CommandRegistry()
        self.behaviors: dict[str, Behavior] = {}
        self.teleop = Teleop(default_ttl_s=config.behavior.teleop_ttl_s)
        self.add_behavior(Idle())
        self.add_behavior(self.teleop)
        self._active: Behavior = self.behaviors["idle"]
        self._extra_tasks: list[tuple[str, Callable[[], Awaitable[None]]]] = []
        self._observers: list[Observer] = []
        self._event_sinks: list[EventSink] = []
        self._publish_observers: list[PublishObserver] = []
        self._status_providers: dict[str, Callable[[], Mapping[str, Any]]] = {}
        self._stop = asyncio.Event()
        self.ready = asyncio.Event()  # set after the base handshake (READY=1)
        self.running = asyncio.Event()  # set once sockets are bound and tasks started
        self.base: BaseLike | None = None
        self.publisher: Publisher | None = None
        self.rpc: RpcServer | None = None
        self.camera: Camera | None = None
        self._camera_error: str | None = None
        self._vsonar: VisualSonar | None = None
        self._start_wall_s = time.monotonic()
        self._last_watchdog_wall_s = -math.inf
        self._base_task: asyncio.Task[None] | None = None
        self._stopping = False
        self._register_commands()

    # ------------------------------------------------------------------ extension points (before run)

    def add_behavior(self, behavior: Behavior) -> None:
        """Make ``behavior`` selectable by name (``behavior`` command, ``behavior.initial``)."""
        if behavior.name in self.behaviors:
            raise ValueError(f"behaviour {behavior.name!r} is already registered")
        self.behaviors[behavior.name] = behavior

    def add_task(self, name: str, factory: Callable[[], Awaitable[None]]) -> None:
        """Run ``factory()`` as a named task of the task group (e.g. ``"mapper"``, ``"fusion"``).

        It is cancelled at shutdown; an exception from it stops the daemon (as any task's would).
        """
        self._extra_tasks.append((name, factory))

    def add_observer(self, observer: Observer) -> None:
        """Call ``observer(value)`` for every driver value (Odometry, SonarScan, IrScan, BumpState, ...) and
        every VisualSonar, in the loop thread. It must return quickly (queue heavy work elsewhere)."""
        self._observers.append(observer)

    def add_event_sink(self, sink: EventSink) -> None:
        """Call ``sink(event)`` for every event a behaviour returns (e.g. labelled samples)."""
        self._event_sinks.append(sink)

    def add_status_provider(self, name: str, provider: Callable[[], Mapping[str, Any]]) -> None:
        """Add ``name: provider()`` to every ``status`` map (e.g. ``collection``: samples, discards, errors).
        The provider runs in the loop thread and must return a small msgpack-able map quickly."""
        if name in self._status_providers or name in _STATUS_KEYS:
            raise ValueError(f"status key {name!r} is already taken")
        self._status_providers[name] = provider

    def add_publish_observer(self, observer: PublishObserver) -> None:
        """Call ``observer(topic, payload, stamp_s)`` for every message handed to :meth:`publish`, before the
        PUB socket's rate limits (the session recorder). In the loop thread; it must return quickly."""
        self._publish_observers.append(observer)

    # ------------------------------------------------------------------ services for components

    def publish(self, topic: str, payload: Mapping[str, Any], stamp_s: float | None = None) -> None:
        """Publish on the telemetry socket (no-op before :meth:`run` binds it)."""
        if self._publish_observers:
            stamp = self.clock.now_s() if stamp_s is None else stamp_s
            for observer in self._publish_observers:
                observer(topic, payload, stamp)
        if self.publisher is not None:
            self.publisher.publish(topic, payload, stamp_s)

    def observation(self) -> Observation | None:
        """The latest observation (base sensors + fresh visual sonar), ``None`` before the base has data."""
        if self.base is None:
            return None
        try:
            obs = self.base.latest()
        except LookupError:  # the driver has nothing yet
            return None
        vs = self._vsonar
        if vs is not None and self.clock.now_s() - vs.stamp_s <= self.config.camera.stale_after_s:
            obs = dataclasses.replace(obs, vsonar=vs)
        return obs

    @property
    def active_behavior(self) -> str:
        return self._active.name

    def switch_behavior(self, name: str) -> None:
        """Make ``name`` the active behaviour: the robot is stopped first. Raises ``KeyError`` if unknown."""
        behavior = self.behaviors[name]
        if self.base is not None:
            self.base.stop()
        reset = getattr(behavior, "reset", None)
        if callable(reset):
            reset()
        if behavior is not self._active:
            log.info("behaviour %s -> %s", self._active.name, name)
        self._active = behavior

    def request_stop(self) -> None:
        """Begin an orderly shutdown (idempotent; safe from a signal handler installed on the loop)."""
        if not self._stop.is_set():
            log.info("shutdown requested")
            self._stop.set()

    # ------------------------------------------------------------------ the run

    async def run(self) -> None:
        """Run until :meth:`request_stop` (returns normally) or a task fails (raises).

        Raises ``ConfigError`` for an unknown ``behavior.initial``, ``zmq.ZMQError`` (wrapped in a
        :class:`ConfigError` naming ``zmq.pub``/``zmq.rpc``) for an endpoint that does not bind, and whatever
        the driver raises for a base URL that cannot be used (``UnknownSchemeError``, ``PortOpenError``).
        """
        cfg = self.config
        if cfg.behavior.initial not in self.behaviors:
            raise ConfigError([("behavior.initial", f"unknown behaviour {cfg.behavior.initial!r} "
                                                    f"(known: {', '.join(sorted(self.behaviors))})")])
        self._start_wall_s = time.monotonic()
        async with contextlib.AsyncExitStack() as stack:
            ctx = self._ctx_override
            if ctx is None:
                ctx = zmq.asyncio.Context()
                stack.callback(ctx.term)
            self.publisher = Publisher(ctx, cfg.zmq.pub, self.clock, rates_hz=cfg.zmq.rates_hz(),
                                       linger_ms=cfg.zmq.linger_ms, sndhwm=cfg.zmq.sndhwm)
            _bind(self.publisher.bind, "zmq.pub", cfg.zmq.pub)
            stack.callback(self.publisher.close)
            self.rpc = RpcServer(ctx, cfg.zmq.rpc, self.registry, timeout_s=cfg.zmq.rpc_timeout_s,
                                 max_request_bytes=cfg.zmq.max_request_bytes, linger_ms=cfg.zmq.linger_ms)
            _bind(self.rpc.bind, "zmq.rpc", cfg.zmq.rpc)
            stack.callback(self.rpc.close)
            stack.callback(self.notifier.close)
            self.base = self._base_override if self._base_override is not None else self._make_base()
            executor: concurrent.futures.ThreadPoolExecutor | None = None
            vs_params: VisualSonarParams | None = None
            if cfg.camera.url:
                executor = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="b14d-vsonar")
                stack.callback(executor.shutdown, wait=True, cancel_futures=True)
                vs_params = self._vsonar_params()
                self.camera = self._open_camera(stack)
            self.switch_behavior(cfg.behavior.initial)
            try:
                async with asyncio.TaskGroup() as tg:
                    self._base_task = tg.create_task(self.base.run(self.ready), name="base")
                    tg.create_task(self._ready_task(), name="ready")
                    tg.create_task(self._telemetry_task(), name="telemetry")
                    tg.create_task(self.publisher.run(), name="publish")
                    tg.create_task(self._status_task(), name="status")
                    tg.create_task(self.rpc.run(), name="rpc")
                    tg.create_task(self._control_task(), name="control")
                    if self.camera is not None and executor is not None and vs_params is not None:
                        tg.create_task(self._camera_task(self.camera, executor, vs_params), name="camera")
                    for name, factory in self._extra_tasks:
                        tg.create_task(_as_coroutine(factory), name=name)
                    tg.create_task(self._until_stop(), name="stop")
                    self.running.set()
            except* _ShutdownRequestedError:
                log.info("stopped")
            finally:
                self._stopping = True

    def _make_base(self) -> BaseLike:
        from drivers.base import BaseDriver

        url = self.config.base.url
        target: Any = self._transport
        if target is None and urllib.parse.urlsplit(url).scheme == "sim":
            # The in-process simulator is built here (building does not open it) so that its ground truth
            # (``transport.robot``) reaches the simulated camera and tests; it survives the driver's reconnects.
            self._transport = target = open_transport(url, clock=self.clock)
        if target is None:
            target = url  # real ports: the driver builds a fresh transport for every (re)connection
        driver: BaseLike = BaseDriver(target, self.clock, self.config.base.to_base_config())
        return driver

    @property
    def transport(self) -> Any:
        """The base's transport: the simulator's (``.robot`` = ground truth) for ``sim://``, else the driver's
        current one (``None`` with an injected base, before :meth:`run`, or while disconnected)."""
        if self._transport is not None:
            return self._transport
        return getattr(self.base, "transport", None)

    def _vsonar_params(self) -> VisualSonarParams:
        from drivers.vsonar import VisualSonarParams, params_from_mapping

        table = self.config.vsonar
        return params_from_mapping(table, where="vsonar") if table else VisualSonarParams()

    def _open_camera(self, stack: contextlib.AsyncExitStack) -> Camera | None:
        """Open the camera; a failure is reported in ``status`` and the daemon goes on with sonar alone."""
        from drivers.camera import open_camera
        from drivers.errors import CameraError

        url = self.config.camera.url
        kwargs: dict[str, Any] = {}
        robot = getattr(self._transport, "robot", None)
        if urllib.parse.urlsplit(url).scheme == "sim" and robot is not None:
            # The simulated camera renders the simulator's world from the robot's true pose.
            kwargs["pose_fn"] = robot.true_pose
            world = getattr(self._transport, "world", None) or getattr(robot, "world", None)
            if world is not None:
                kwargs["world"] = world
        try:
            camera = open_camera(url, clock=self.clock, **kwargs)
            camera.start()
        except CameraError as exc:
            log.error("camera %s does not open: %s (continuing without visual sonar)", url, exc)
            self._camera_error = str(exc)
            return None
        stack.callback(camera.close)
        return camera

    async def _until_stop(self) -> None:
        await self._stop.wait()
        self._stopping = True
        self.notifier.stopping("stopping: motors stopped, closing")
        raise _ShutdownRequestedError

    async def _ready_task(self) -> None:
        await self.ready.wait()
        url = self.config.base.url
        log.info("base ready on %s", url)
        self.notifier.ready(self._status_text())

    # ------------------------------------------------------------------ telemetry

    async def _telemetry_task(self) -> None:
        assert self.base is not None
        async for value in self.base.events():
            self._observe(value)

    def _observe(self, value: object) -> None:
        for observer in self._observers:
            observer(value)
        item = payload_for(value)
        if item is not None:
            topic, payload, stamp_s = item
            self.publish(topic, payload, stamp_s)

    def status(self) -> dict[str, Any]:
        """The ``status`` map (topic and command): link state, battery, frame counters, uptime, behaviour."""
        base = self.base
        stats = dict(base.stats) if base is not None else {}
        battery: float | None = None
        if base is not None:
            with contextlib.suppress(LookupError):
                battery = finite_or_none(base.latest().battery_v)
        bad = {k: int(stats.get(k, 0)) for k in ("bad_checksum", "bad_length", "missing_end")}
        camera: dict[str, Any] | None = None
        if self.camera is not None:
            camera = {k: (finite_or_none(v) if isinstance(v, float) else v)
                      for k, v in self.camera.status.as_dict().items()}
        elif self.config.camera.url:
            camera = {"url": self.config.camera.url, "state": "failed", "last_error": self._camera_error}
        return {
            "state": base.state if base is not None else "connecting",
            "ready": self.ready.is_set(),
            "battery_v": battery,
            "frames_ok": int(stats.get("frames_ok", 0)),
            "bad_frames": int(stats.get("bad_frames", sum(bad.values()))),
            **bad,
            "uptime_s": time.monotonic() - self._start_wall_s,
            "behavior": self._active.name,
            "camera": camera,
            "base_url": self.config.base.url,
            "stats": {str(k): int(v) for k, v in stats.items()},
            "published_dropped": self.publisher.dropped if self.publisher is not None else 0,
            **{name: dict(provider()) for name, provider in self._status_providers.items()},
        }

    def _status_text(self) -> str:
        s = self.status()
        cam = f"; camera {s['camera']['state']}" if s["camera"] else ""
        return f"base {s['state']} ({s['base_url']}); behavior {s['behavior']}{cam}"

    async def _status_task(self) -> None:
        period_s = 1.0 / self.config.zmq.status_hz
        poll_s = min(period_s, 0.1)
        last_key: tuple[Any, ...] | None = None
        last_text = ""
        next_s = self.clock.now_s()
        while True:
            status = self.status()
            camera_state = status["camera"]["state"] if status["camera"] else None
            key = (status["state"], status["behavior"], camera_state, status["ready"])
            now_s = self.clock.now_s()
            if key != last_key or now_s >= next_s:
                self.publish("status", status, now_s)
                next_s = now_s + period_s
                if key != last_key:
                    text = self._status_text()
                    if (last_key is not None or self.ready.is_set()) and text != last_text:
                        self.notifier.status(text)
                        last_text = text
                    last_key = key
            await self.clock.sleep(poll_s)

    # ------------------------------------------------------------------ control (behaviour slot)

    async def _control_task(self) -> None:
        assert self.base is not None
        period_s = self.config.behavior.period_s
        next_s = self.clock.now_s()
        while True:
            self._control_step()
            next_s += period_s
            now_s = self.clock.now_s()
            if next_s < now_s - period_s:  # fell behind (e.g. a stall): do not try to catch up in a burst
                next_s = now_s
            await self.clock.sleep_until(next_s)

    def _control_step(self) -> None:
        base = self.base
        assert base is not None
        obs = self.observation() if base.state == "running" else None
        if obs is not None:
            behavior = self._active
            try:
                out = behavior.step(obs)
                command, events = out.command, out.events
                if command is not None and behavior is self._active:
                    # Raises ValueError for a non-finite command: a behaviour bug, handled like any other.
                    base.set_velocity(command.v_mps, command.w_radps, self.config.behavior.command_ttl_s)
            except Exception:
                # A faulty behaviour must not take the robot's safety down with it: stop, fall back to idle.
                log.exception("behaviour %r failed; stopping the robot and switching to idle", behavior.name)
                self.switch_behavior("idle")
                events = ()
            for event in events:
                for sink in self._event_sinks:
                    sink(event)
        if self._healthy(obs):
            self._watchdog_ping()

    def _healthy(self, obs: Observation | None) -> bool:
        if self._base_task is None or self._base_task.done() or self._stopping:
            return False
        if self.base is not None and self.base.state == "running" and obs is not None:
            stale_s = max(1.0, 5 * self.config.base.command_period_s)
            return self.clock.now_s() - obs.odom.stamp_s <= stale_s
        return True

    def _watchdog_ping(self) -> None:
        interval = self.notifier.watchdog_interval_s
        if interval is None:
            return
        now = time.monotonic()
        if now - self._last_watchdog_wall_s >= interval / 3:
            self._last_watchdog_wall_s = now
            self.notifier.watchdog()

    # ------------------------------------------------------------------ camera + visual sonar

    async def _camera_task(self, camera: Camera, executor: concurrent.futures.Executor,
                           params: VisualSonarParams) -> None:
        from drivers.camera import encode_jpeg
        from drivers.vsonar import extract

        loop = asyncio.get_running_loop()
        last_seq = -1
        cam_cfg = self.config.camera
        image_period_s = 1.0 / cam_cfg.image_hz if cam_cfg.image_hz > 0 else math.inf
        next_image_s = self.clock.now_s()

        def work(want_image: bool) -> tuple[VisualSonar | None, dict[str, Any] | None]:
            nonlocal last_seq
            frame = camera.latest()
            if frame is None or frame.seq == last_seq:
                return None, None
            last_seq = frame.seq
            image: dict[str, Any] | None = None
            if want_image:  # the JPEG for remote viewers, encoded here, off the loop, like the extraction
                data, width, height = encode_jpeg(frame.image, cam_cfg.image_width_px)
                image = {"format": "jpeg", "width": width, "height": height, "data": data,
                         "frame_seq": frame.seq, "frame_stamp_s": frame.stamp_s}
            return extract(frame.image, params, stamp_s=frame.stamp_s), image

        period_s = cam_cfg.vsonar_period_s
        next_s = self.clock.now_s()
        failures = 0
        while True:
            want_image = self.clock.now_s() >= next_image_s
            try:
                vs, image = await loop.run_in_executor(executor, work, want_image)
            except (ValueError, RuntimeError, OSError) as exc:  # cv2.error is an Exception subclass too
                failures += 1
                if failures == 1 or failures % 100 == 0:
                    log.warning("visual sonar failed (%d times): %s", failures, exc)
                vs, image = None, None
            if vs is not None:
                self._vsonar = vs
                for observer in self._observers:
                    observer(vs)
                self.publish("vsonar", vsonar_payload(vs), vs.stamp_s)
            if image is not None:
                self.publish("image", image, vs.stamp_s if vs is not None else None)
                next_image_s = max(next_image_s + image_period_s, self.clock.now_s())
            next_s = max(next_s + period_s, self.clock.now_s())
            await self.clock.sleep_until(next_s)

    # ------------------------------------------------------------------ commands

    def _register_commands(self) -> None:
        r = self.registry
        r.register("help", self._cmd_help, help="list the commands and their arguments")
        r.register("status", self._cmd_status, help="the status map (as on the status topic)")
        r.register("velocity", self._cmd_velocity, args=("v_mps", "w_radps", "ttl_s"),
                   help="drive: v_mps, w_radps (clamped to the limits), optional ttl_s; switches idle to teleop")
        r.register("stop", self._cmd_stop, help="stop the robot and switch to the idle behaviour")
        r.register("behavior", self._cmd_behavior, args=("name",),
                   help="without name: the active behaviour; with name: switch to it (the robot stops first)")

    def _cmd_help(self, req: Request) -> dict[str, Any]:
        return {"commands": self.registry.describe()}

    def _cmd_status(self, req: Request) -> dict[str, Any]:
        return self.status()

    def _cmd_velocity(self, req: Request) -> dict[str, Any]:
        v = req.number("v_mps", 0.0)
        w = req.number("w_radps", 0.0)
        ttl = req.optional_number("ttl_s")
        bcfg = self.config.behavior
        if ttl is not None and ttl <= 0:
            raise CommandError(f"velocity: 'ttl_s' must be > 0, got {ttl}")
        ttl_s = min(bcfg.teleop_max_ttl_s, ttl if ttl is not None else bcfg.teleop_ttl_s)
        if self._active.name not in ("idle", "teleop"):
            raise CommandError(f"velocity: behaviour {self._active.name!r} is driving; send "
                               f"{{'cmd': 'behavior', 'name': 'teleop'}} (or 'stop') first")
        base = self.base
        if base is None or base.state != "running":
            state = base.state if base is not None else "starting"
            raise CommandError(f"velocity: the base is {state}, not running")
        if self._active.name == "idle":
            self.switch_behavior("teleop")
        clamped = base.set_velocity(v, w, ttl_s)
        self.teleop.command(clamped, ttl_s)
        return {"v_mps": clamped.v_mps, "w_radps": clamped.w_radps, "ttl_s": ttl_s,
                "clamped": (clamped.v_mps, clamped.w_radps) != (v, w), "behavior": self._active.name}

    def _cmd_stop(self, req: Request) -> dict[str, Any]:
        self.switch_behavior("idle")
        return {"behavior": "idle", "state": self.base.state if self.base is not None else "starting"}

    def _cmd_behavior(self, req: Request) -> dict[str, Any]:
        if "name" in req:
            name = req.string("name")
            if name not in self.behaviors:
                raise CommandError(f"behavior: unknown behaviour {name[:40]!r} "
                                   f"(known: {', '.join(sorted(self.behaviors))})")
            self.switch_behavior(name)
        return {"behavior": self._active.name, "available": sorted(self.behaviors)}


def _bind(bind: Callable[[], str], key: str, endpoint: str) -> None:
    try:
        bind()
    except zmq.ZMQError as exc:
        raise ConfigError([(key, f"cannot bind {endpoint}: {exc}")]) from exc


async def _as_coroutine(factory: Callable[[], Awaitable[None]]) -> None:
    await factory()
