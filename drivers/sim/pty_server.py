"""Serve the firmware emulation on a pseudo-terminal, so a host driver talks to it as to a serial port.

``PtyServer(firmware, clock)`` opens a pty pair (``os.openpty``), puts the line in raw mode at 115200
8N1 (as a real B14r link; the baud setting is cosmetic on a pty), and exposes the slave's path
(``/dev/pts/N``) in :attr:`PtyServer.path`. :meth:`PtyServer.serve` runs until cancelled: it reads host
bytes from the master side into ``firmware.receive`` (the loop's reader callback, no polling) and runs the
simulation on ``clock`` like the in-process transport: every ``latency_s`` (simulated, default 10 ms)
it wakes, runs the due fixed ``dt`` steps and writes their output.
Host bytes first catch the simulation up to the clock, so they arrive at the right simulated time (if
the server was late and reads several frames at once, they are spread over the time it was late rather
than delivered as a burst the firmware would take for flooding); only the hand-over of output waits for
the next wake. If this process stalls and simulated time falls more than
``max_lag_s`` behind the clock, the excess is skipped (:attr:`PtyServer.slipped_s`): the world pauses
rather than simulating the gap without the commands still queued in the pty. With a
:class:`~drivers.clock.ScaledClock` the simulation runs ``speed`` times faster than real time; the host
must then use the same speed (``pty:///dev/pts/N?speed=X``) so both sides agree on how long 100 ms is.

The server keeps its own descriptor of the slave open, so the pty survives a host that closes and
reopens it (without that, the master would read EIO once the last slave descriptor closes). While no
host reads, output piles up in the kernel's tty buffer and, once that is full, is dropped (counted in
:attr:`PtyServer.dropped_bytes`); a host that reopens may first read a stale tail, which its decoder
resyncs on, as on a real serial line. Fault injection is the firmware's (:mod:`drivers.sim.faults`):
the ``split`` fault writes each chunk with its own ``write`` call (the kernel may still merge chunks a
slow reader has not fetched yet).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import termios
import tty

from drivers.clock import Clock
from drivers.errors import PortOpenError
from drivers.sim.firmware import Firmware

_log = logging.getLogger(__name__)

_READ_CHUNK = 4096
_START = b"\x1b\x02"  # rFLEX start marker


class PtyServer:
    """A :class:`Firmware` on a pseudo-terminal (see the module docstring). Use as an async context manager
    or call :meth:`open` / :meth:`close` yourself; :meth:`serve` runs the simulation until cancelled."""

    def __init__(
        self, firmware: Firmware, clock: Clock, *, dt_s: float = 0.005, latency_s: float = 0.01, max_lag_s: float = 0.25
    ) -> None:
        if not 1e-4 <= dt_s <= 0.1:
            raise ValueError(f"dt_s must be within 0.0001..0.1 s, got {dt_s}")
        if not 0 <= latency_s <= 1.0:
            raise ValueError(f"latency_s must be within 0..1 s, got {latency_s}")
        self.firmware = firmware
        self.clock = clock
        self.dt_s = dt_s
        self.latency_s = latency_s
        self.max_lag_s = max_lag_s
        self.slipped_s = 0.0  # simulated time skipped because this process stalled
        self.path = ""
        self.dropped_bytes = 0
        self.bytes_in = 0
        self.bytes_out = 0
        self._master = -1
        self._slave = -1
        self._zero_s = 0.0  # the clock time at which simulated time was 0

    def open(self) -> str:
        """Create the pty pair; returns the path hosts open. PortOpenError if the OS refuses."""
        if self._master >= 0:
            return self.path
        try:
            master, slave = os.openpty()
        except OSError as exc:
            raise PortOpenError(f"cannot create a pseudo-terminal: {exc}") from exc
        try:
            tty.setraw(slave)
            attrs = termios.tcgetattr(slave)
            attrs[4] = attrs[5] = termios.B115200  # ispeed, ospeed
            termios.tcsetattr(slave, termios.TCSANOW, attrs)
            os.set_blocking(master, False)
            self.path = os.ttyname(slave)
        except OSError as exc:
            os.close(master)
            os.close(slave)
            raise PortOpenError(f"cannot set up the pseudo-terminal: {exc}") from exc
        self._master, self._slave = master, slave
        _log.info("serving the simulated base on %s", self.path)
        return self.path

    def close(self) -> None:
        """Close both descriptors (idempotent); hosts then see the device go away."""
        for fd in (self._master, self._slave):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = -1

    async def __aenter__(self) -> PtyServer:
        self.open()
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        self.close()

    async def serve(self) -> None:
        """Run the simulation and the byte pump until cancelled (the pty stays open; call :meth:`close`)."""
        if self._master < 0:
            self.open()
        loop = asyncio.get_running_loop()
        master = self._master
        self._zero_s = self.clock.now_s() - self.firmware.time_s
        loop.add_reader(master, self._on_readable)
        try:
            await self._simulate()
        finally:
            loop.remove_reader(master)

    def _on_readable(self) -> None:
        try:
            data = os.read(self._master, _READ_CHUNK)
        except BlockingIOError:
            return
        except OSError as exc:  # EIO: no slave descriptor open (cannot happen while we hold one)
            _log.debug("pty read failed: %s", exc)
            return
        if not data:
            return
        self.bytes_in += len(data)
        fw = self.firmware
        start_s = fw.time_s
        end_s = self._due_s()
        frames = data.split(_START)
        if end_s - start_s <= self.latency_s + 2 * self.dt_s or len(frames) <= 2:
            # The usual case: we were idle and read the bytes as they came. Catch the simulation up to
            # "now" first, so they arrive at the right simulated time.
            self._run_until(end_s)
            fw.receive(data)
            return
        # We were late (this process was not scheduled) and read several frames at once: the host wrote
        # them somewhere in [start, end]. Spread them over that span instead of delivering a burst the
        # firmware's small input buffer would take for flooding.
        pieces = [frames[0]] if frames[0] else []
        pieces += [_START + f for f in frames[1:]]
        for k, piece in enumerate(pieces):
            self._run_until(start_s + (end_s - start_s) * k / len(pieces))
            fw.receive(piece)
        self._run_until(end_s)

    def _due_s(self) -> float:
        """The simulated time the clock says it is now; skips the excess over ``max_lag_s`` after a stall."""
        target = self.clock.now_s() - self._zero_s
        excess = target - self.firmware.time_s - self.max_lag_s
        if excess > 0:
            # This process stalled (a loaded machine): the host's commands of that gap are still in the pty
            # buffer, so simulating the gap blind would trip the failsafe. Pause the world instead.
            self._zero_s += excess
            self.slipped_s += excess
            target -= excess
        return target + 1e-9  # float slack, so a step that ends exactly "now" runs

    def _run_until(self, t_s: float) -> None:
        """Run the fixed steps up to simulated time ``t_s`` and write their output."""
        fw = self.firmware
        dt = self.dt_s
        while fw.time_s + dt <= t_s:
            fw.advance(dt)
        for chunk in fw.take_chunks():
            self._write(chunk)

    async def _simulate(self) -> None:
        fw = self.firmware
        dt = self.dt_s
        while True:
            # Bytes may have come in while this process was not scheduled, and this timer may run before
            # the reader callback: take them first, so they are spread over the late span too.
            self._on_readable()
            self._run_until(self._due_s())
            # Write every `latency_s`: output is emitted at its exact simulated time inside a batch, only
            # the hand-over waits (as behind a USB-serial adapter's latency timer).
            await self.clock.sleep_until(self._zero_s + fw.time_s + max(self.latency_s, dt))

    def _write(self, chunk: bytes) -> None:
        try:
            n = os.write(self._master, chunk)
        except BlockingIOError:
            n = 0
        except OSError as exc:
            _log.debug("pty write failed: %s", exc)
            n = 0
        self.bytes_out += n
        if n < len(chunk):
            self.dropped_bytes += len(chunk) - n
