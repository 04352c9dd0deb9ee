"""The async base driver: owns one rFLEX link, keeps the robot commanded, and publishes what it reports.

Device URLs are those of :mod:`drivers.transport` (``serial://``, ``pty://``, ``sim://``, ``spy+…``). Facts
relied on (``../shared/specs/rflex.md``, "Behaviour the host must respect"): the base stops by itself when
motion commands stop arriving, so both axes are resent every ``command_period_s`` (10 Hz), zeros included;
frames written back-to-back get lost, so writes are paced ``write_gap_s`` apart; reports come in bursts.

Policy lives here, written once: velocity clamping to the configured limits; a host-side watchdog (a
command lasts ``ttl_s`` if given, else ``command_timeout_s``, then the robot is stopped); bumper contact
stops forward motion (front panel: ``v > 0`` is clamped to 0; rear panel: ``v < 0``, configurable) and is
acted on at once, not at the next period.

Lifecycle of :meth:`BaseDriver.run`::

    connecting --(open, start-up sequence, first motor reports)--> running
    running --(LinkLostError, or no byte for link_silence_s)--> zero velocity attempted --> disconnected
    disconnected --(backoff: first, doubling, at most largest)--> connecting   (same URL, a new transport)

At the very first connection a port that does not open (:class:`PortOpenError`) or a base that never
reports (:class:`HardwareError`, after ``handshake_timeout_s``) is fatal: ``run`` raises. Later, while
reconnecting, they are retried. Cancelling ``run`` sends zero velocity and the shutdown sequence (under
``shutdown_timeout_s``), closes the transport and re-raises ``CancelledError``. Every wait goes through the
injected clock, so the same code runs at real time, scaled simulation time, or lock-step.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import AsyncGenerator, Awaitable
from dataclasses import fields

from drivers.base.config import BaseConfig
from drivers.base.protocol import BaseEvent, BaseProtocol
from drivers.clock import Clock
from drivers.errors import HardwareError, LinkLostError, PortOpenError, TransportError
from drivers.rflex.codec import DecoderStats, FrameDecoder
from drivers.transport import Transport, open_transport
from drivers.types import BumpState, Observation, Odometry, VelocityCommand

logger = logging.getLogger(__name__)

STATES = ("connecting", "running", "disconnected")
_STARTUP_ATTEMPTS = 3


async def wait_clock(clock: Clock, timeout_s: float, aw: Awaitable[object]) -> bool:
    """Await ``aw`` for at most ``timeout_s`` seconds of ``clock``; True if it finished (its exception, if
    any, propagates), False on timeout (``aw`` is then cancelled). Works with any Clock, including virtual
    ones whose seconds are not the event loop's."""
    task = asyncio.ensure_future(aw)
    timer = asyncio.ensure_future(clock.sleep(timeout_s))
    try:
        await asyncio.wait((task, timer), return_when=asyncio.FIRST_COMPLETED)
    finally:
        pending = [t for t in (task, timer) if not t.done()]
        for t in pending:
            t.cancel()
        if pending:
            await asyncio.wait(pending)
    if task.done() and not task.cancelled():
        task.result()
        return True
    return False


class BaseDriver:
    """Drives one base through one transport URL (or a given transport); see the module docstring.

    Not thread-safe: call everything from the event loop that runs :meth:`run`.
    """

    def __init__(self, url_or_transport: str | Transport, clock: Clock, config: BaseConfig | None = None) -> None:
        self.config = config if config is not None else BaseConfig()
        self._clock = clock
        if isinstance(url_or_transport, str):
            self.url = url_or_transport
            # Built now so an unknown scheme or a bad option fails at start, before any task runs.
            self._next_transport: Transport | None = open_transport(self.url, clock=clock)
            self._given: Transport | None = None
        else:
            self.url = url_or_transport.url
            self._next_transport = url_or_transport
            self._given = url_or_transport
        self.protocol = BaseProtocol(self.config)
        self.state = "connecting"
        self.transport: Transport | None = None
        self._cmd = VelocityCommand.zero()
        self._cmd_deadline_s = -math.inf
        self._sent = VelocityCommand.zero()
        self._brake_wanted: bool | None = None
        self._kick = asyncio.Event()
        self._handshake = asyncio.Event()
        self._write_lock = asyncio.Lock()
        self._last_write_s = -math.inf
        self._last_rx_s = -math.inf
        self._subscribers: list[asyncio.Queue[BaseEvent | None]] = []
        self._decoder: FrameDecoder | None = None
        self._decoder_done = DecoderStats()
        self._bump_stopping = False
        self._started_s = clock.now_s()
        self._counters = {
            "frames_sent": 0,
            "link_losses": 0,
            "connects": 0,
            "watchdog_stops": 0,
            "bump_stops": 0,
            "dropped_events": 0,
        }

    # -- commands (synchronous: they take effect at once and are resent by the command task) ----------

    def set_velocity(self, v_mps: float, w_radps: float, ttl_s: float | None = None) -> VelocityCommand:
        """Command a body velocity, clamped to ``max_v_mps`` / ``max_w_radps``; returns what was accepted.

        The command holds for ``ttl_s`` (default ``command_timeout_s``) unless renewed; then the watchdog
        zeroes it. Raises ValueError for a non-finite value or a non-positive ``ttl_s``.
        """
        if not (math.isfinite(v_mps) and math.isfinite(w_radps)):
            raise ValueError(f"velocity must be finite, got v_mps={v_mps!r} w_radps={w_radps!r}")
        if ttl_s is not None and not (math.isfinite(ttl_s) and ttl_s > 0):
            raise ValueError(f"ttl_s must be a positive number of seconds, got {ttl_s!r}")
        cfg = self.config
        cmd = VelocityCommand(
            max(-cfg.max_v_mps, min(cfg.max_v_mps, float(v_mps))),
            max(-cfg.max_w_radps, min(cfg.max_w_radps, float(w_radps))),
        )
        changed = cmd != self._cmd
        self._cmd = cmd
        self._cmd_deadline_s = self._clock.now_s() + (cfg.command_timeout_s if ttl_s is None else ttl_s)
        if changed:
            self._kick.set()  # send now rather than at the next period
        return cmd

    def stop(self) -> None:
        """Zero velocity now (and until the next :meth:`set_velocity`)."""
        self._cmd = VelocityCommand.zero()
        self._cmd_deadline_s = -math.inf
        self._kick.set()

    def set_brake(self, engaged: bool) -> None:
        """Engage or release the brake (sent by the command task; zero velocity while engaging)."""
        if engaged:
            self.stop()
        self._brake_wanted = engaged
        self._kick.set()

    # -- what the base reports -----------------------------------------------------------------------

    def latest(self) -> Observation:
        """The most recent value of everything (odometry at the origin before the first report)."""
        now = self._clock.now_s()
        p = self.protocol
        odom = p.odometry if p.odometry is not None else Odometry(now, p.x_m, p.y_m, p.theta_rad, 0.0, 0.0)
        battery = p.battery.voltage_v if p.battery is not None else None
        return Observation(stamp_s=now, odom=odom, sonar=p.sonar, ir=p.ir, bump=p.bump, battery_v=battery)

    async def events(self) -> AsyncGenerator[BaseEvent, None]:
        """Every value as it arrives (Odometry, SonarScan, IrScan, BumpState, BatteryReading).

        Each iterator has its own queue of ``event_queue_size``; a slow consumer loses the oldest events
        (counted in ``stats["dropped_events"]``), never blocks the driver. Ends when :meth:`run` ends.
        """
        queue: asyncio.Queue[BaseEvent | None] = asyncio.Queue(self.config.event_queue_size)
        self._subscribers.append(queue)
        try:
            while True:
                item = await queue.get()
                if item is None:
                    return
                yield item
        finally:
            self._subscribers.remove(queue)

    @property
    def command(self) -> VelocityCommand:
        """The velocity last sent to the base (after watchdog and bumper policy)."""
        return self._sent

    @property
    def uptime_s(self) -> float:
        return self._clock.now_s() - self._started_s

    @property
    def stats(self) -> dict[str, int]:
        """Counters: decoder (frames_ok, bad_checksum, bad_length, missing_end, bad_escape, bytes_discarded,
        bad_frames), protocol (odom_glitches, bad_messages, voltage_glitches, …) and driver (frames_sent,
        link_losses, connects, watchdog_stops, bump_stops, dropped_events). Cumulative over reconnects."""
        out: dict[str, int] = {}
        current = self._decoder.stats if self._decoder is not None else DecoderStats()
        for f in fields(DecoderStats):
            out[f.name] = getattr(self._decoder_done, f.name) + getattr(current, f.name)
        out["bad_frames"] = self._decoder_done.bad_frames + current.bad_frames
        out.update(self.protocol.counters)
        out.update(self._counters)
        return out

    # -- the link ----------------------------------------------------------------------------------------

    async def run(self, ready: asyncio.Event | None = None) -> None:
        """Own the link until cancelled; see the module docstring. Sets ``ready`` once motor reports flow."""
        lo, hi = self.config.reconnect_backoff_s
        delay = lo
        first = True
        try:
            while True:
                self.state = "connecting"
                transport = self._take_transport()
                self.transport = transport
                try:
                    if await self._open(transport, fatal=first):
                        await self._session(transport, ready, first=first)
                        if self._handshake.is_set():
                            first = False
                            delay = lo
                except asyncio.CancelledError:
                    await self._shutdown(transport)
                    raise
                finally:
                    self._end_decoder()
                    await transport.aclose()
                self.state = "disconnected"
                logger.info("%s: reconnecting in %.1f s", self.url, delay)
                await self._clock.sleep(delay)
                delay = min(hi, delay * 2)
        finally:
            self.state = "disconnected"
            self.transport = None
            for queue in self._subscribers:
                self._offer(queue, None)

    def _take_transport(self) -> Transport:
        if self._next_transport is not None:
            transport, self._next_transport = self._next_transport, None
            return transport
        if self._given is not None:
            return self._given  # a caller-supplied transport is reopened (if it supports that)
        return open_transport(self.url, clock=self._clock)

    async def _open(self, transport: Transport, *, fatal: bool) -> bool:
        try:
            await transport.open()
        except TransportError as exc:
            if fatal:
                raise
            logger.warning("%s: reconnect failed: %s", self.url, exc)
            return False
        return True

    def _end_decoder(self) -> None:
        if self._decoder is not None:
            done, cur = self._decoder_done, self._decoder.stats
            for f in fields(DecoderStats):
                setattr(done, f.name, getattr(done, f.name) + getattr(cur, f.name))
            self._decoder = None

    async def _session(self, transport: Transport, ready: asyncio.Event | None, *, first: bool) -> None:
        """One connected period: start-up, then rx and command tasks until the link goes.

        Returns on link loss (after trying to zero the velocity); raises HardwareError on a failed first
        handshake.
        """
        self._decoder = FrameDecoder()
        self.protocol.reset_link()
        self._handshake.clear()
        self._counters["connects"] += 1
        self._last_rx_s = self._clock.now_s()
        reason: BaseException | None = None
        fatal: HardwareError | None = None
        me = asyncio.current_task()
        cancelling_before = me.cancelling() if me is not None else 0
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self._rx_loop(transport, self._decoder), name="base.rx")
                # A frame of the start-up sequence can be lost on the line, so it is repeated (up to three
                # times within handshake_timeout_s) until motor reports flow.
                for _attempt in range(_STARTUP_ATTEMPTS):
                    await self._write_frames(transport, self.protocol.startup_frames())
                    wait_s = self.config.handshake_timeout_s / _STARTUP_ATTEMPTS
                    if await wait_clock(self._clock, wait_s, self._handshake.wait()):
                        break
                    logger.info("%s: no motor reports yet; repeating the start-up sequence", self.url)
                else:
                    raise HardwareError(
                        f"{self.url}: no motor reports within {self.config.handshake_timeout_s} s of the start-up "
                        "sequence (is the base powered and on this port?)"
                    )
                self.state = "running"
                logger.info("%s: base running", self.url)
                if ready is not None:
                    ready.set()
                tg.create_task(self._cmd_loop(transport), name="base.cmd")
        except* LinkLostError as group:
            reason = group.exceptions[0]
        except* HardwareError as group:
            error = group.exceptions[0]
            assert isinstance(error, HardwareError)
            if first:
                fatal = error
            reason = error
        # Python 3.11's TaskGroup leaves the cancel request it used to abort its body counted on this task
        # after a child failed; undo it, or the next ``cancelling()``-aware await (a transport's aclose)
        # would take this handled link loss for a cancellation of the driver.
        while me is not None and me.cancelling() > cancelling_before:
            me.uncancel()
        if fatal is not None:
            raise fatal  # outside ``except*``, so it is not wrapped in an ExceptionGroup
        self._counters["link_losses"] += 1
        logger.warning("%s: link lost: %s", self.url, reason)
        self.state = "disconnected"
        await self._attempt_zero(transport)

    async def _rx_loop(self, transport: Transport, decoder: FrameDecoder) -> None:
        protocol = self.protocol
        while True:
            data = await transport.read()
            now = self._clock.now_s()
            self._last_rx_s = now
            for frame in decoder.feed(data):
                for event in protocol.handle(frame, now):
                    if isinstance(event, Odometry):
                        self._handshake.set()
                    elif isinstance(event, BumpState):
                        self._kick.set()  # act on contact now
                    self._publish(event)

    async def _cmd_loop(self, transport: Transport) -> None:
        cfg = self.config
        clock = self._clock
        next_status_s = clock.now_s()
        while True:
            now = clock.now_s()
            if now - self._last_rx_s > cfg.link_silence_s:
                raise LinkLostError(f"{self.url}: no bytes from the base for {now - self._last_rx_s:.1f} s")
            self._kick.clear()
            brake = self._brake_wanted
            if brake is not None:
                self._brake_wanted = None
                await self._write_frames(transport, [self.protocol.brake_frame(brake)])
            cmd = self._effective_command(now)
            await self._write_frames(transport, self.protocol.axis_frames(cmd.v_mps, cmd.w_radps))
            self._sent = cmd
            if now >= next_status_s:
                await self._write_frames(transport, [self.protocol.status_request()])
                next_status_s = now + cfg.status_period_s
            # The next resend is one period after this one started, whether this one was periodic or kicked
            # early by a new command or a bump: the gap between sends never exceeds the period.
            next_send_s = now + cfg.command_period_s
            if not self._kick.is_set():
                await wait_clock(clock, next_send_s - clock.now_s(), self._kick.wait())

    def _effective_command(self, now_s: float) -> VelocityCommand:
        """The command after the watchdog and the bumper policy."""
        cmd = self._cmd
        if now_s > self._cmd_deadline_s and cmd != VelocityCommand.zero():
            self._counters["watchdog_stops"] += 1
            logger.warning("no velocity command for %.2f s: stopping", self.config.command_timeout_s)
            self._cmd = cmd = VelocityCommand.zero()
        v = cmd.v_mps
        blocked = (v > 0 and self.protocol.front_contact) or (
            v < 0 and self.config.bump_stops_reverse and self.protocol.rear_contact
        )
        if blocked:
            if not self._bump_stopping:
                self._counters["bump_stops"] += 1
                logger.warning("bumper contact: translation %.2f m/s held at 0", v)
            self._bump_stopping = True
            return VelocityCommand(0.0, cmd.w_radps)
        self._bump_stopping = False
        return cmd

    async def _write_frames(self, transport: Transport, frames: list[bytes]) -> None:
        """Write frames one by one, each at least ``write_gap_s`` after the previous write."""
        gap = self.config.write_gap_s
        for frame in frames:
            async with self._write_lock:
                await self._clock.sleep_until(self._last_write_s + gap)
                await transport.write(frame)
                self._last_write_s = self._clock.now_s()
                self._counters["frames_sent"] += 1

    async def _attempt_zero(self, transport: Transport) -> None:
        """Try to stop the robot over a link that may be gone (a failure is logged, not raised)."""
        self._sent = VelocityCommand.zero()
        try:
            frames = self.protocol.axis_frames(0, 0)
            done = await wait_clock(self._clock, self.config.shutdown_timeout_s, self._write_frames(transport, frames))
        except TransportError as exc:
            logger.info("%s: zero velocity not sent: %s", self.url, exc)
            return
        if not done:
            logger.info("%s: zero velocity not sent within %.1f s", self.url, self.config.shutdown_timeout_s)

    async def _shutdown(self, transport: Transport) -> None:
        """Zero velocity and the shutdown sequence, under ``shutdown_timeout_s``; failures are logged.

        Sent whatever the state: a start-up sequence may have been (partly) sent before the first reports.
        """
        self._sent = VelocityCommand.zero()
        try:
            frames = self.protocol.shutdown_frames()
            done = await wait_clock(self._clock, self.config.shutdown_timeout_s, self._write_frames(transport, frames))
        except TransportError as exc:
            logger.warning("%s: shutdown sequence failed: %s", self.url, exc)
            return
        if done:
            logger.info("%s: base stopped and shut down", self.url)
        else:
            logger.warning("%s: shutdown sequence not sent within %.1f s", self.url, self.config.shutdown_timeout_s)

    def _publish(self, event: BaseEvent) -> None:
        for queue in self._subscribers:
            self._offer(queue, event)

    def _offer(self, queue: asyncio.Queue[BaseEvent | None], item: BaseEvent | None) -> None:
        if queue.full():
            queue.get_nowait()
            self._counters["dropped_events"] += 1
        queue.put_nowait(item)


__all__ = ["STATES", "BaseDriver", "PortOpenError", "wait_clock"]
