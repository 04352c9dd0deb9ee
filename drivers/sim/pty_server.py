"""Serve the firmware emulation on a pseudo-terminal, so a host driver talks to it as to a serial port.

``PtyServer(firmware, clock)`` opens a pty pair (``os.openpty``), puts the line in raw mode at 115200
8N1 (as a real B14r link; the baud setting is cosmetic on a pty), and exposes the slave's path
(``/dev/pts/N``) in :attr:`PtyServer.path`. :meth:`PtyServer.serve` runs until cancelled: it reads host
bytes from the master side into ``firmware.receive`` (the loop's reader callback, no polling) and runs the
simulation on ``clock`` exactly like the in-process transport: wake, run the due fixed ``dt`` steps,
write the output, sleep until the next step. With a :class:`~drivers.clock.ScaledClock` the simulation
runs ``speed`` times faster than real time; the host must then use the same speed
(``pty:///dev/pts/N?speed=X``) so both sides agree on how long 100 ms is.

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


class PtyServer:
    """A :class:`Firmware` on a pseudo-terminal (see the module docstring). Use as an async context manager
    or call :meth:`open` / :meth:`close` yourself; :meth:`serve` runs the simulation until cancelled."""

    def __init__(self, firmware: Firmware, clock: Clock, *, dt_s: float = 0.005) -> None:
        if not 1e-4 <= dt_s <= 0.1:
            raise ValueError(f"dt_s must be within 0.0001..0.1 s, got {dt_s}")
        self.firmware = firmware
        self.clock = clock
        self.dt_s = dt_s
        self.path = ""
        self.dropped_bytes = 0
        self.bytes_in = 0
        self.bytes_out = 0
        self._master = -1
        self._slave = -1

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
        if data:
            self.bytes_in += len(data)
            self.firmware.receive(data)

    async def _simulate(self) -> None:
        clock = self.clock
        fw = self.firmware
        dt = self.dt_s
        zero_s = clock.now_s() - fw.time_s
        while True:
            target = clock.now_s() - zero_s + 1e-9
            while fw.time_s + dt <= target:
                fw.advance(dt)
            for chunk in fw.take_chunks():
                self._write(chunk)
            await clock.sleep_until(zero_s + fw.time_s + dt)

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
