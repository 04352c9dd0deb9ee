"""The in-process simulator as a transport: ``sim://WORLD?speed=X&seed=S&faults=...``.

URL grammar::

    sim://bu-lab                         a built-in world (bu-lab, office, corridor)
    sim:///path/to/world.toml            a world file (sim://./rel/world.toml works too)
    query keys:
      speed=X      real-time factor the clock runs at (the clock is handed in, see below); speed=max
                   means lock-step and needs the lock-step clock (drivers.sim.lockstep)
      seed=S       one seed for the robot's noise, the firmware's counters and the faults (default 0)
      faults=SPEC  drivers.sim.faults grammar, e.g. faults=corrupt:0.001,split:8,link:5-6
      dt=S         simulation step, seconds (default 0.01)
      latency=S    how often the simulation hands its output to the reader (default 0.02 s simulated;
                   about a USB-serial adapter's 16 ms latency timer)
      link=MODE    what a fault-injected link drop looks like: "error" (default: read/write raise
                   LinkLostError and open raises PortOpenError until the link returns, like an unplugged
                   USB adapter) or "silent" (a pulled cable: no bytes either way)

Design. The transport owns a :class:`~drivers.sim.firmware.Firmware` around a
:class:`~drivers.sim.robot.SimRobot` (``.robot`` gives ground truth, ``.firmware`` the emulation) and,
while open, one task named ``sim.firmware`` that keeps simulated time up with the clock's time: it wakes
every ``latency`` seconds, runs as many fixed ``dt`` firmware steps as are due, hands the output bytes to
the reader, and sleeps on the clock again. Everything inside a batch happens at its exact simulated time
(``write`` first catches the simulation up to the clock, so commands arrive when they were sent, and the
firmware's timestamps are exact); only the hand-over waits, 0..``latency``, like behind the latency timer
of a USB-serial adapter. Waking per batch rather than per step keeps the event-loop overhead small
(lock-step ran 2-3x faster in the benchmark than when it woke for every 5 ms step). With a
:class:`~drivers.clock.ScaledClock` this is a real-time factor; with the lock-step clock
(:mod:`drivers.sim.lockstep`) the same loop runs as fast as the host keeps up (the virtual-time loop
jumps to the next wake only when every task waits). ``write`` hands bytes straight to the firmware's
input buffer (so flooding loses commands as on the real base); ``read`` returns what the firmware
emitted, in the chunks the ``split`` fault chooses.

Closing stops the task; the robot and firmware persist, and the next ``open`` first catches simulated
time up with the clock (at most ``max_catchup_s``), as a real base keeps running while its host
reconnects. While open, if the process stalls (a loaded machine) and simulated time falls more than
``max_lag_s`` (0.25 s) behind the clock, the excess is skipped rather than simulated blind: the world
pauses instead of running the robot past commands the host could not send meanwhile (``slipped_s``
counts it; never happens in lock-step). Bytes the host does not read are kept up to ``rx_limit_bytes``
(then new ones are lost, like a serial driver's buffer overrun).
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections import deque
from urllib.parse import parse_qs, urlsplit

from drivers.clock import Clock
from drivers.errors import ConfigError, LinkLostError, PortOpenError
from drivers.sim.faults import FaultConfig
from drivers.sim.firmware import Firmware, FirmwareConfig
from drivers.sim.robot import SimParams, SimRobot
from drivers.sim.world import load_world

_log = logging.getLogger(__name__)

DEFAULT_WORLD = "bu-lab"
# 10 ms: reports (100 ms), sonar sets (30 ms) and IR (100 ms) still land exactly on the step grid, and the
# lock-step simulation with a full asyncio host stays above 100x real time (5 ms: about 85x, per CPU second).
DEFAULT_DT_S = 0.01
DEFAULT_LATENCY_S = 0.02
_KNOWN_KEYS = ("speed", "seed", "faults", "dt", "latency", "link")


def parse_sim_url(url: str) -> dict[str, str]:
    """Split a ``sim://`` URL into ``world`` and its query values (strings); ConfigError names a bad part."""
    parts = urlsplit(url)
    if parts.scheme != "sim":
        raise ConfigError(f"not a sim:// URL: {url!r}")
    query = parse_qs(parts.query, keep_blank_values=True, strict_parsing=False)
    unknown = sorted(set(query) - set(_KNOWN_KEYS))
    if unknown:
        raise ConfigError(f"{url!r}: unknown query key(s) {unknown}; known: {list(_KNOWN_KEYS)}")
    out = {key: values[-1] for key, values in query.items()}
    out["world"] = (parts.netloc + parts.path) or DEFAULT_WORLD
    return out


class SimTransport:
    """Transport to an in-process simulated B14r (see the module docstring for the URL and the design).

    Constructing loads the world and builds the robot (raises :class:`ConfigError` for a bad URL,
    :class:`drivers.errors.WorldError` for a bad world); nothing runs until :meth:`open`.
    """

    def __init__(
        self,
        url: str,
        clock: Clock,
        *,
        robot_params: SimParams | None = None,
        firmware_config: FirmwareConfig | None = None,
        max_catchup_s: float = 10.0,
        max_lag_s: float = 0.25,
        rx_limit_bytes: int = 1 << 16,
    ) -> None:
        self.url = url
        q = parse_sim_url(url)
        try:
            seed = int(q.get("seed", "0"))
            self.dt_s = float(q.get("dt", str(DEFAULT_DT_S)))
            self.latency_s = float(q.get("latency", str(DEFAULT_LATENCY_S)))
        except ValueError as exc:
            raise ConfigError(f"{url!r}: seed must be an integer, dt and latency numbers ({exc})") from exc
        if not 1e-4 <= self.dt_s <= 0.1:
            raise ConfigError(f"{url!r}: dt must be within 0.0001..0.1 s, got {self.dt_s}")
        if not 0 <= self.latency_s <= 1.0:
            raise ConfigError(f"{url!r}: latency must be within 0..1 s, got {self.latency_s}")
        link_mode = q.get("link", "error")
        if link_mode not in ("error", "silent"):
            raise ConfigError(f"{url!r}: link must be 'error' or 'silent', got {link_mode!r}")
        self._link_errors = link_mode == "error"
        speed = q.get("speed", "")
        if speed == "max" and math.isfinite(clock.speed):
            raise ConfigError(
                f"{url!r}: speed=max needs the lock-step clock (drivers.sim.lockstep.LockstepClock), "
                f"got a clock at speed {clock.speed}"
            )
        if speed not in ("", "max"):
            try:
                wanted = float(speed)
            except ValueError as exc:
                raise ConfigError(f"{url!r}: speed must be a number or 'max', got {speed!r}") from exc
            if wanted != clock.speed:
                _log.warning("%s: the URL says speed %s but the clock runs at %s; the clock wins",
                             url, wanted, clock.speed)
        faults = FaultConfig.from_spec(q["faults"]) if q.get("faults") else None
        self.world = load_world(q["world"])
        self.robot = SimRobot(self.world, robot_params, seed=seed)
        self.firmware = Firmware(self.robot, faults=faults, seed=seed, config=firmware_config)
        self._clock = clock
        self._max_catchup_s = max_catchup_s
        self._max_lag_s = max_lag_s
        self.slipped_s = 0.0  # simulated time skipped because the process stalled (see _steps_until)
        self._rx_limit = rx_limit_bytes
        self._chunks: deque[bytes] = deque()
        self._buffered = 0
        self.overrun_bytes = 0
        self._wakeup = asyncio.Event()
        self._task: asyncio.Task[None] | None = None
        self._zero_s: float | None = None  # the clock time at which simulated time was 0
        self._is_open = False
        self._lost = False

    # ------------------------------------------------------------------ Transport

    async def open(self) -> None:
        """Start the simulation task. PortOpenError while a fault-injected link drop is in progress."""
        if self._is_open:
            return
        self._catch_up()
        if self._link_errors and not self.firmware.link_up():
            t_s = self.firmware.time_s
            raise PortOpenError(f"{self.url}: simulated link is down (fault injection) at t={t_s:.3f} s")
        self._lost = False
        self._chunks.clear()
        self._buffered = 0
        self._is_open = True
        self._wakeup = asyncio.Event()
        self._task = asyncio.get_running_loop().create_task(self._run(), name="sim.firmware")
        self._task.add_done_callback(lambda _t: self._wakeup.set())

    async def read(self) -> bytes:
        """Wait for at least one byte from the base. LinkLostError when closed or the link drops."""
        while True:
            if self._chunks:
                if len(self._chunks) > 1 and not self._splitting:
                    data = b"".join(self._chunks)
                    self._chunks.clear()
                else:
                    data = self._chunks.popleft()
                self._buffered -= len(data)
                return data
            self._raise_if_gone()
            self._wakeup.clear()
            await self._wakeup.wait()

    async def write(self, data: bytes) -> None:
        """Bytes to the base's input buffer (they take effect over the next simulation steps)."""
        self._raise_if_gone()
        # The simulation may be behind the clock (it runs in batches): bring it to "now" first, so the
        # bytes arrive at the right simulated time.
        self._steps_until(self._clock.now_s())
        self._deliver(self.firmware.take_chunks())
        self.firmware.receive(bytes(data))

    async def aclose(self) -> None:
        """Stop the simulation task (idempotent). The simulated robot persists for a later :meth:`open`."""
        self._is_open = False
        task, self._task = self._task, None
        self._wakeup.set()
        if task is None:
            return
        task.cancel()
        try:
            await task
        except asyncio.CancelledError:
            current = asyncio.current_task()
            if current is not None and current.cancelling():
                raise
        except Exception:  # the task's crash was already surfaced to read(); closing must still succeed
            _log.debug("%s: simulation task had failed", self.url, exc_info=True)

    # ------------------------------------------------------------------ internals

    @property
    def _splitting(self) -> bool:
        faults = self.firmware.faults
        return faults is not None and faults.split_max_bytes > 0

    def _raise_if_gone(self) -> None:
        task = self._task
        if task is not None and task.done() and not task.cancelled():
            exc = task.exception()
            if exc is not None:
                raise exc
        if not self._is_open:
            raise LinkLostError(f"{self.url}: transport is closed")
        if self._lost:
            raise LinkLostError(f"{self.url}: simulated link dropped (fault injection)")

    def _catch_up(self) -> None:
        """Bring simulated time up to the clock (after a close, or at the first open)."""
        now = self._clock.now_s()
        if self._zero_s is None:
            self._zero_s = now - self.firmware.time_s
            return
        gap = now - self._zero_s - self.firmware.time_s
        if gap > self._max_catchup_s:
            _log.warning("%s: closed for %.1f simulated s; catching up only %.1f s", self.url, gap, self._max_catchup_s)
            self._zero_s += gap - self._max_catchup_s
        fw = self.firmware
        target = now - self._zero_s + 1e-9
        while fw.time_s + self.dt_s <= target:
            fw.advance(self.dt_s)
        fw.take_output()  # nobody was listening

    def _steps_until(self, clock_now_s: float) -> None:
        assert self._zero_s is not None
        fw = self.firmware
        dt = self.dt_s
        target = clock_now_s - self._zero_s
        excess = target - fw.time_s - self._max_lag_s
        if excess > 0:
            # The process stalled (a loaded machine): simulating the whole gap blind would run the robot
            # past commands the host could not send meanwhile (and trip the failsafe). Let the simulated
            # world pause for the excess instead.
            self._zero_s += excess
            self.slipped_s += excess
            target -= excess
        target += 1e-9  # float slack, so a step that ends exactly "now" runs
        while fw.time_s + dt <= target:
            fw.advance(dt)

    async def _run(self) -> None:
        clock = self._clock
        fw = self.firmware
        dt = self.dt_s
        assert self._zero_s is not None
        while True:
            self._steps_until(clock.now_s())
            chunks = fw.take_chunks()
            if chunks:
                self._deliver(chunks)
            if self._link_errors and not fw.link_up():
                self._lost = True
                self._wakeup.set()
            # Hand over every `latency_s`: everything inside a batch happens at its exact simulated time,
            # only the delivery waits (as behind a USB-serial adapter's latency timer). Waking per batch
            # rather than per step keeps the event-loop overhead small.
            await clock.sleep_until(self._zero_s + fw.time_s + max(self.latency_s, dt))

    def _deliver(self, chunks: list[bytes]) -> None:
        for chunk in chunks:
            if self._buffered + len(chunk) > self._rx_limit:
                self.overrun_bytes += len(chunk)
                continue
            self._chunks.append(chunk)
            self._buffered += len(chunk)
        self._wakeup.set()
