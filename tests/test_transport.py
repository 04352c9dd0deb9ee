"""Transports by URL: the factory's errors, clocks, and the serial backend over a real pty pair."""

from __future__ import annotations

import asyncio
import contextlib
import importlib.util
import logging
import math
import os
import select
from collections.abc import Iterator

import pytest

from drivers.clock import RealClock, ScaledClock
from drivers.errors import ConfigError, LinkLostError, PortOpenError, TransportError, UnknownSchemeError
from drivers.transport import Transport, clock_for_url, open_transport, parse_url
from drivers.transport.serial_port import SerialTransport
from drivers.transport.spy import SpyTransport


@pytest.fixture
def pty_pair() -> Iterator[tuple[int, str]]:
    """A pseudo-terminal: (master fd held by the "simulator", slave path for the transport)."""
    master, slave = os.openpty()
    path = os.ttyname(slave)
    os.close(slave)  # the transport opens the path itself, as the driver does with a simulator's pty
    yield master, path
    with contextlib.suppress(OSError):  # the test may have closed it to simulate the peer going away
        os.close(master)


def read_master(master: int, n: int, timeout_s: float = 2.0) -> bytes:
    out = b""
    while len(out) < n:
        ready, _, _ = select.select([master], [], [], timeout_s)
        if not ready:
            break
        out += os.read(master, n - len(out))
    return out


async def read_n(transport: Transport, n: int) -> bytes:
    out = b""
    while len(out) < n:
        out += await asyncio.wait_for(transport.read(), 2.0)
    return out


def test_unknown_scheme_lists_the_known_ones() -> None:
    with pytest.raises(UnknownSchemeError) as info:
        open_transport("bogus://thing", clock=RealClock())
    message = str(info.value)
    assert "'bogus'" in message
    for scheme in ("serial", "pty", "sim", "spy+"):
        assert scheme in message


def test_url_without_scheme_and_bad_options() -> None:
    with pytest.raises(ConfigError, match="no scheme"):
        open_transport("/dev/ttyUSB0", clock=RealClock())
    with pytest.raises(ConfigError, match=r"unknown option.*bud"):
        open_transport("serial:///dev/ttyUSB0?bud=9600", clock=RealClock())
    with pytest.raises(ConfigError, match="baud"):
        open_transport("serial:///dev/ttyUSB0?baud=fast", clock=RealClock())
    with pytest.raises(ConfigError, match="names no device"):
        open_transport("serial://", clock=RealClock())
    with pytest.raises(ConfigError, match="speed"):
        open_transport("serial:///dev/ttyS0?speed=3", clock=RealClock())


def test_url_parts() -> None:
    p = parse_url("serial:///dev/ttyUSB0?baud=115200")
    assert (p.scheme, p.target, dict(p.options)) == ("serial", "/dev/ttyUSB0", {"baud": "115200"})
    p = parse_url("sim://bu-lab?speed=20&seed=3")
    assert (p.scheme, p.target, dict(p.options)) == ("sim", "bu-lab", {"speed": "20", "seed": "3"})
    t = open_transport("serial:///dev/ttyS9?baud=9600", clock=RealClock())
    assert isinstance(t, SerialTransport) and (t.device, t.baud) == ("/dev/ttyS9", 9600)


def test_port_that_does_not_open_names_it(tmp_path: os.PathLike[str]) -> None:
    missing = f"{tmp_path}/no-such-tty"
    transport = open_transport(f"serial://{missing}", clock=RealClock())

    async def go() -> None:
        with pytest.raises(PortOpenError, match="no-such-tty"):
            await transport.open()
        await transport.aclose()

    asyncio.run(go())


def test_clock_for_url() -> None:
    sim = clock_for_url("sim://bu-lab?speed=20")
    assert isinstance(sim, ScaledClock) and sim.speed == 20
    assert clock_for_url("pty:///dev/pts/4?speed=5").speed == 5
    assert clock_for_url("spy+sim://bu-lab?speed=3").speed == 3
    assert isinstance(clock_for_url("serial:///dev/ttyUSB0"), RealClock)
    assert isinstance(clock_for_url("sim://bu-lab"), RealClock)
    with pytest.raises(ConfigError, match="speed"):
        clock_for_url("sim://bu-lab?speed=-1")
    with pytest.raises(ConfigError, match="speed"):
        clock_for_url("sim://bu-lab?speed=fast")
    if importlib.util.find_spec("drivers.sim.lockstep") is not None:
        assert clock_for_url("sim://bu-lab?speed=max").speed == math.inf


def test_pty_read_write_raw_and_link_lost(pty_pair: tuple[int, str]) -> None:
    master, path = pty_pair
    transport = open_transport(f"pty://{path}?speed=4", clock=RealClock())
    assert isinstance(transport, SerialTransport)
    every_byte = bytes(range(256)) * 2

    async def go() -> None:
        await transport.open()
        try:
            with pytest.raises(TransportError, match="opens once"):
                await transport.open()
            # Raw mode: every byte value passes untouched in both directions (no CR/LF mapping, no ^C, no XON).
            os.write(master, every_byte)
            assert await read_n(transport, len(every_byte)) == every_byte
            await transport.write(every_byte)
            assert read_master(master, len(every_byte)) == every_byte
            # Bytes that arrived before the peer went away are still delivered, then the loss is reported.
            os.write(master, b"last")
            await asyncio.sleep(0.05)
            os.close(master)
            assert await read_n(transport, 4) == b"last"
            with pytest.raises(LinkLostError, match="peer closed"):
                await asyncio.wait_for(transport.read(), 2.0)
            with pytest.raises(LinkLostError):
                await transport.write(b"x")
        finally:
            await transport.aclose()
            await transport.aclose()  # idempotent
        with pytest.raises(LinkLostError, match="closed"):
            await transport.read()

    asyncio.run(go())


def test_pty_reader_is_cancellable_and_loses_nothing(pty_pair: tuple[int, str]) -> None:
    master, path = pty_pair
    transport = open_transport(f"pty://{path}", clock=RealClock())

    async def go() -> None:
        await transport.open()
        try:
            with pytest.raises(TimeoutError):
                await asyncio.wait_for(transport.read(), 0.05)
            os.write(master, b"abc")
            assert await read_n(transport, 3) == b"abc"
        finally:
            await transport.aclose()

    asyncio.run(go())


def test_spy_logs_hex(pty_pair: tuple[int, str], caplog: pytest.LogCaptureFixture) -> None:
    master, path = pty_pair
    transport = open_transport(f"spy+pty://{path}", clock=RealClock())
    assert isinstance(transport, SpyTransport)
    assert transport.url == f"spy+pty://{path}"

    async def go() -> None:
        await transport.open()
        try:
            await transport.write(b"\x1b\x02")
            os.write(master, b"\x7c\x01")
            assert await read_n(transport, 2) == b"\x7c\x01"
        finally:
            await transport.aclose()

    with caplog.at_level(logging.DEBUG, logger="drivers.transport.spy"):
        asyncio.run(go())
    assert "tx 2: 1b 02" in caplog.text
    assert "rx 2: 7c 01" in caplog.text
    assert transport.bytes_written == 2  # backend extras reachable through the spy


@pytest.mark.skipif(importlib.util.find_spec("drivers.sim.inprocess") is None, reason="simulator not built yet")
def test_sim_scheme_builds_the_in_process_simulator() -> None:
    transport = open_transport("sim://bu-lab?speed=20", clock=clock_for_url("sim://bu-lab?speed=20"))
    assert type(transport).__name__ == "SimTransport"
    assert transport.url == "sim://bu-lab?speed=20"
