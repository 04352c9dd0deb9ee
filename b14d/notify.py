"""systemd service notification (``sd_notify``) over the ``$NOTIFY_SOCKET`` datagram socket.

The protocol: each notification is one datagram of newline-separated ``KEY=VALUE`` lines sent to the
AF_UNIX socket named by ``$NOTIFY_SOCKET``; a leading ``@`` names a socket in the abstract namespace.
b14d sends ``READY=1`` after the base handshake, ``WATCHDOG=1`` from the healthy control path (at least
twice per ``$WATCHDOG_USEC``), ``STATUS=...`` on state changes and ``STOPPING=1`` when shutting down.

Nothing here reads the environment at import: the CLI passes ``os.environ`` to :meth:`Notifier.from_env`.
Without ``$NOTIFY_SOCKET`` every method is a no-op, so the daemon runs the same outside systemd. Sending
never blocks and never raises: a notification that cannot be delivered is logged (once per kind of error)
because losing one must not stop the robot.
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Mapping
from types import TracebackType

__all__ = ["Notifier"]

log = logging.getLogger(__name__)


class Notifier:
    """Sends sd_notify datagrams to ``socket_path`` (``None`` = disabled; ``@name`` = abstract namespace).

    ``watchdog_interval_s`` is the systemd watchdog timeout (``$WATCHDOG_USEC``), or ``None`` when systemd
    did not ask for keep-alives; ping at half of it or more often.
    """

    def __init__(self, socket_path: str | None, *, watchdog_interval_s: float | None = None) -> None:
        self.socket_path = socket_path or None
        self.watchdog_interval_s = watchdog_interval_s
        self._sock: socket.socket | None = None
        self._address: str | bytes | None = None
        self._reported: set[str] = set()
        self.sent_count = 0
        if self.socket_path is not None:
            if self.socket_path.startswith("@"):
                self._address = b"\0" + self.socket_path[1:].encode()
            elif self.socket_path.startswith("/"):
                self._address = self.socket_path
            else:
                log.warning("ignoring NOTIFY_SOCKET=%r: neither an absolute path nor @abstract", self.socket_path)
                self.socket_path = None

    @classmethod
    def from_env(cls, environ: Mapping[str, str], *, pid: int | None = None) -> Notifier:
        """A notifier configured from ``NOTIFY_SOCKET``, ``WATCHDOG_USEC`` and ``WATCHDOG_PID`` in ``environ``.

        ``WATCHDOG_USEC`` is honoured only if ``WATCHDOG_PID`` is absent or equals ``pid`` (default: ours).
        """
        interval_s: float | None = None
        usec = environ.get("WATCHDOG_USEC", "")
        wd_pid = environ.get("WATCHDOG_PID", "")
        my_pid = os.getpid() if pid is None else pid
        if usec.isdigit() and int(usec) > 0 and (not wd_pid or (wd_pid.isdigit() and int(wd_pid) == my_pid)):
            interval_s = int(usec) / 1e6
        return cls(environ.get("NOTIFY_SOCKET") or None, watchdog_interval_s=interval_s)

    @property
    def enabled(self) -> bool:
        return self._address is not None

    def __enter__(self) -> Notifier:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        """Close the socket (idempotent). Later notifications reopen it."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def notify(self, *lines: str) -> bool:
        """Send one datagram of ``lines``; returns whether it was handed to the socket (False if disabled)."""
        if self._address is None:
            return False
        payload = "\n".join(lines)
        try:
            if self._sock is None:
                sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                sock.setblocking(False)
                self._sock = sock
            self._sock.sendto(payload.encode("utf-8"), self._address)
        except OSError as exc:
            kind = type(exc).__name__
            if kind not in self._reported:
                self._reported.add(kind)
                log.warning("cannot notify systemd at %s: %s", self.socket_path, exc)
            return False
        self.sent_count += 1
        return True

    def ready(self, status: str | None = None) -> bool:
        """``READY=1`` (with a ``STATUS=`` line if given): start-up is complete."""
        return self.notify("READY=1", *([_status_line(status)] if status else []))

    def watchdog(self) -> bool:
        """``WATCHDOG=1``: the keep-alive ping."""
        return self.notify("WATCHDOG=1")

    def status(self, text: str) -> bool:
        """``STATUS=text``: a one-line human-readable state shown by ``systemctl status``."""
        return self.notify(_status_line(text))

    def stopping(self, status: str | None = None) -> bool:
        """``STOPPING=1``: shutdown has begun."""
        return self.notify("STOPPING=1", *([_status_line(status)] if status else []))


def _status_line(text: str) -> str:
    return "STATUS=" + " ".join(text.split())  # one line: newlines would start new assignments
