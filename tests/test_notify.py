"""systemd notify protocol against a real datagram socket set as NOTIFY_SOCKET."""

from __future__ import annotations

import os
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest

from b14d.notify import Notifier


@pytest.fixture
def notify_socket(tmp_path: Path) -> Iterator[tuple[str, socket.socket]]:
    path = str(tmp_path / "notify")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(2.0)
    yield path, sock
    sock.close()


def _received(sock: socket.socket) -> list[str]:
    out = []
    sock.settimeout(0.2)
    try:
        while True:
            out.append(sock.recv(4096).decode())
    except TimeoutError:
        return out


def test_ready_watchdog_stopping_in_order(notify_socket: tuple[str, socket.socket]) -> None:
    path, sock = notify_socket
    with Notifier.from_env({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "2000000"}) as n:
        assert n.enabled and n.watchdog_interval_s == 2.0
        assert n.ready("running on sim://bu-lab")
        assert n.watchdog()
        assert n.status("base disconnected\nretrying")
        assert n.stopping()
    assert _received(sock) == [
        "READY=1\nSTATUS=running on sim://bu-lab",
        "WATCHDOG=1",
        "STATUS=base disconnected retrying",
        "STOPPING=1",
    ]


def test_abstract_namespace() -> None:
    name = f"b14d-test-{os.getpid()}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + name)
    sock.settimeout(2.0)
    try:
        n = Notifier(f"@{name}")
        assert n.ready()
        assert sock.recv(4096) == b"READY=1"
        n.close()
        n.close()
    finally:
        sock.close()


def test_no_env_is_a_no_op() -> None:
    n = Notifier.from_env({})
    assert not n.enabled and n.watchdog_interval_s is None
    assert not n.ready() and not n.watchdog() and not n.stopping()


def test_watchdog_pid_must_match() -> None:
    assert Notifier.from_env({"WATCHDOG_USEC": "1000000", "WATCHDOG_PID": "1"}, pid=2).watchdog_interval_s is None
    assert Notifier.from_env({"WATCHDOG_USEC": "1000000", "WATCHDOG_PID": "2"}, pid=2).watchdog_interval_s == 1.0
    assert Notifier.from_env({"WATCHDOG_USEC": "junk"}).watchdog_interval_s is None


def test_unreachable_socket_does_not_raise(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    n = Notifier(str(tmp_path / "nobody-listens"))
    assert n.enabled
    assert not n.ready()
    assert not n.watchdog()
    n.close()
    assert sum("cannot notify systemd" in r.message for r in caplog.records) == 1  # logged once, not per ping
    assert not Notifier("relative/path").enabled
