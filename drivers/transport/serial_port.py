"""Serial-port transport for ``serial://DEVICE[?baud=N]`` and ``pty://DEVICE[?baud=N&speed=X]``.

Facts relied on: the rFLEX link is 115200 8N1, no flow control, raw mode (``../shared/specs/rflex.md``,
"Link"); a pseudo-terminal slave behaves like a serial port for that purpose (baud is ignored by ptys).

pyserial configures the port (raw mode, baud, 8N1, no flow control) and opens it non-blocking
(``timeout=0``); after that only its file descriptor is used. The bridge into asyncio is in ONE place:
``loop.add_reader`` on that descriptor calls :meth:`SerialTransport._on_readable`, which drains the kernel
buffer into a bytearray and wakes :meth:`SerialTransport.read`. Writes are ``os.write`` on the
non-blocking descriptor, waiting with ``loop.add_writer`` when the kernel buffer is full. No threads.

A readable descriptor that yields no bytes, or an I/O error, means the peer has gone (cable pulled,
simulator closed its pty master): the transport is then *lost* and raises
:class:`~drivers.errors.LinkLostError`; reconnecting means building and opening a new transport.
"""

from __future__ import annotations

import asyncio
import logging
import os

import serial

from drivers.clock import Clock
from drivers.errors import ConfigError, LinkLostError, PortOpenError, TransportError
from drivers.transport import DEFAULT_BAUD, ParsedUrl

logger = logging.getLogger(__name__)

_READ_CHUNK = 65536
_OPTIONS = {"serial": frozenset({"baud"}), "pty": frozenset({"baud", "speed"})}


class SerialTransport:
    """A serial port or pty slave, non-blocking, bridged into the running event loop.

    Must be opened, used and closed on one event loop.
    """

    def __init__(self, url: str, clock: Clock, *, device: str, baud: int = DEFAULT_BAUD) -> None:
        self.url = url
        self.device = device
        self.baud = baud
        self._clock = clock
        self._ser: serial.Serial | None = None
        self._fd = -1
        self._loop: asyncio.AbstractEventLoop | None = None
        self._rx = bytearray()
        self._rx_ready = asyncio.Event()
        self._lost: str | None = None  # why the link is gone, once it is
        self._write_waiter: asyncio.Future[None] | None = None
        self._closed = False
        self.bytes_read = 0
        self.bytes_written = 0

    @classmethod
    def from_url(cls, parsed: ParsedUrl, clock: Clock) -> SerialTransport:
        """Build from a parsed ``serial://`` or ``pty://`` URL; ConfigError for a bad or unknown option."""
        allowed = _OPTIONS[parsed.scheme]
        unknown = sorted(set(parsed.options) - allowed)
        if unknown:
            known = ", ".join(sorted(allowed))
            raise ConfigError(f"device URL {parsed.url!r}: unknown option(s) {', '.join(unknown)}; known: {known}")
        if not parsed.target:
            raise ConfigError(f"device URL {parsed.url!r} names no device (expected e.g. {parsed.scheme}:///dev/ttyS0)")
        baud_raw = parsed.options.get("baud", str(DEFAULT_BAUD))
        try:
            baud = int(baud_raw)
        except ValueError:
            baud = -1
        if baud <= 0:
            raise ConfigError(f"device URL {parsed.url!r}: baud must be a positive integer, got {baud_raw!r}")
        return cls(parsed.url, clock, device=parsed.target, baud=baud)

    async def open(self) -> None:
        """Open the device; PortOpenError naming it if it does not open. Opening twice is an error."""
        if self._closed or self._ser is not None:
            raise TransportError(f"{self.url}: a transport opens once; build a new one to reconnect")
        try:
            ser = serial.Serial(
                port=self.device,
                baudrate=self.baud,
                bytesize=serial.EIGHTBITS,
                parity=serial.PARITY_NONE,
                stopbits=serial.STOPBITS_ONE,
                timeout=0,
                write_timeout=0,
                xonxoff=False,
                rtscts=False,
                dsrdtr=False,
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise PortOpenError(f"{self.url}: cannot open {self.device}: {exc}") from exc
        self._ser = ser
        self._fd = ser.fileno()
        os.set_blocking(self._fd, False)
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(self._fd, self._on_readable)
        logger.info("opened %s (%s at %d baud)", self.url, self.device, self.baud)

    # -- the asyncio bridge ------------------------------------------------------------------------------

    def _on_readable(self) -> None:
        """Event-loop callback: move what the kernel has into the receive buffer."""
        try:
            data = os.read(self._fd, _READ_CHUNK)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._lose(f"read failed: {exc}")
            return
        if not data:
            # Readable but empty: hang-up (pty master closed, USB adapter unplugged).
            self._lose("the peer closed the line")
            return
        self._rx += data
        self.bytes_read += len(data)
        self._rx_ready.set()

    def _lose(self, why: str) -> None:
        if self._lost is None:
            self._lost = why
            logger.warning("%s: link lost: %s", self.url, why)
        self._stop_watching()
        self._rx_ready.set()  # wake a waiting reader so it raises
        self._wake_writer()

    def _wake_writer(self) -> None:
        waiter = self._write_waiter
        if waiter is not None and not waiter.done():
            waiter.set_result(None)

    def _stop_watching(self) -> None:
        if self._loop is not None and self._fd >= 0:
            self._loop.remove_reader(self._fd)
            self._loop.remove_writer(self._fd)

    # -- the Transport API ---------------------------------------------------------------------------

    async def read(self) -> bytes:
        """Wait for at least one byte; return all that are buffered. LinkLostError once the peer has gone."""
        self._check_open()
        while not self._rx:
            if self._lost is not None:
                raise LinkLostError(f"{self.url}: {self._lost}")
            self._rx_ready.clear()
            await self._rx_ready.wait()
            if self._closed and not self._rx:
                raise LinkLostError(f"{self.url}: transport closed")
        data = bytes(self._rx)
        self._rx.clear()
        return data

    async def write(self, data: bytes) -> None:
        """Write all of ``data`` (waits while the kernel buffer is full). LinkLostError if the peer has gone."""
        self._check_open()
        view = memoryview(data)
        while view:
            if self._lost is not None:
                raise LinkLostError(f"{self.url}: {self._lost}")
            try:
                n = os.write(self._fd, view)
            except (BlockingIOError, InterruptedError):
                await self._writable()
                self._check_open()
                continue
            except OSError as exc:
                self._lose(f"write failed: {exc}")
                raise LinkLostError(f"{self.url}: write failed: {exc}") from exc
            view = view[n:]
            self.bytes_written += n

    async def _writable(self) -> None:
        assert self._loop is not None
        self._write_waiter = self._loop.create_future()
        self._loop.add_writer(self._fd, self._wake_writer)
        try:
            await self._write_waiter
        finally:
            self._write_waiter = None
            if self._fd >= 0:
                self._loop.remove_writer(self._fd)

    async def aclose(self) -> None:
        """Stop watching the descriptor and close the port. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._stop_watching()
        ser, self._ser = self._ser, None
        self._fd = -1
        self._rx_ready.set()
        self._wake_writer()
        if ser is not None:
            try:
                ser.close()
            except (serial.SerialException, OSError) as exc:
                # Closing a port whose device vanished can fail; the descriptor is released either way.
                logger.debug("%s: close: %s", self.url, exc)
            logger.info("closed %s", self.url)

    def _check_open(self) -> None:
        if self._closed:
            raise LinkLostError(f"{self.url}: transport closed")
        if self._ser is None:
            raise TransportError(f"{self.url}: not open (call open() first)")

    @property
    def lost(self) -> bool:
        """True once the peer has gone."""
        return self._lost is not None
