"""Byte transports to an rFLEX base, chosen by URL (pyserial's ``serial_for_url`` idea).

URL grammar::

    serial://DEVICE[?baud=N]          a serial port, e.g. serial:///dev/ttyUSB0?baud=115200 (default 115200)
    pty://DEVICE[?baud=N&speed=X]     a simulator's pseudo-terminal, e.g. pty:///dev/pts/5 (same backend)
    sim://WORLD[?speed=X&seed=S&...]  the in-process simulator (``drivers.sim.inprocess.SimTransport``,
                                      imported only when such a URL is used; it parses its own options)
    spy+URL                           any of the above, logging every byte in hex at DEBUG

An unknown scheme raises :class:`~drivers.errors.UnknownSchemeError` naming the known ones; a device that
does not open raises :class:`~drivers.errors.PortOpenError` from :meth:`Transport.open`. There is never a
fall-back to the simulator: it runs only when the URL says ``sim://``.

``speed`` is the simulated-time factor: :func:`clock_for_url` returns ``ScaledClock(speed)`` for a ``sim://``
or ``pty://`` URL that has one, so the host side and the simulator agree on time; ``speed=max`` (lock-step,
as fast as possible) gives ``drivers.sim.lockstep.LockstepClock``, which needs ``lockstep.run``; everything
else gets the :class:`~drivers.clock.RealClock`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Protocol, runtime_checkable
from urllib.parse import parse_qs, urlsplit

from drivers.clock import Clock, RealClock, ScaledClock
from drivers.errors import ConfigError, TransportError, UnknownSchemeError

SPY_PREFIX = "spy+"
DEFAULT_BAUD = 115200


@runtime_checkable
class Transport(Protocol):
    """A byte pipe to a base. Built by :func:`open_transport`, used by one owner at a time.

    ``open`` raises :class:`~drivers.errors.PortOpenError`; ``read`` waits for at least one byte and
    returns everything available, raising :class:`~drivers.errors.LinkLostError` once the peer has gone
    (after returning any bytes that arrived before); ``write`` raises ``LinkLostError`` likewise;
    ``aclose`` is idempotent. ``read`` and ``write`` may be cancelled without losing received bytes.
    """

    url: str

    async def open(self) -> None: ...

    async def read(self) -> bytes: ...

    async def write(self, data: bytes) -> None: ...

    async def aclose(self) -> None: ...


@dataclass(frozen=True, slots=True)
class ParsedUrl:
    """A device URL split into parts. ``target`` is the device path (serial, pty) or the world (sim)."""

    url: str
    scheme: str
    target: str
    options: Mapping[str, str]


def parse_url(url: str) -> ParsedUrl:
    """Split ``url`` (without a ``spy+`` prefix). Raises ConfigError for a URL with no scheme or a
    repeated option."""
    parts = urlsplit(url)
    if not parts.scheme or "://" not in url:
        raise ConfigError(f"device URL {url!r} has no scheme; expected SCHEME://..., e.g. serial:///dev/ttyUSB0")
    target = parts.netloc + parts.path if parts.netloc else parts.path
    options: dict[str, str] = {}
    for key, values in parse_qs(parts.query, keep_blank_values=True).items():
        if len(values) != 1:
            raise ConfigError(f"device URL {url!r}: option {key!r} is given {len(values)} times")
        options[key] = values[0]
    return ParsedUrl(url=url, scheme=parts.scheme.lower(), target=target, options=MappingProxyType(options))


def url_speed(parsed: ParsedUrl) -> float | None:
    """The ``speed`` option as a positive float (``max`` = infinity), or None if absent. ConfigError if
    malformed."""
    raw = parsed.options.get("speed")
    if raw is None:
        return None
    if raw == "max":
        return math.inf
    try:
        speed = float(raw)
    except ValueError:
        speed = math.nan
    if not (math.isfinite(speed) and speed > 0):
        raise ConfigError(f"device URL {parsed.url!r}: speed must be a positive number, got {raw!r}")
    return speed


def _build_serial(parsed: ParsedUrl, clock: Clock) -> Transport:
    from drivers.transport.serial_port import SerialTransport

    return SerialTransport.from_url(parsed, clock)


def _build_sim(parsed: ParsedUrl, clock: Clock) -> Transport:
    try:
        from drivers.sim.inprocess import SimTransport
    except ImportError as exc:
        raise TransportError(f"{parsed.url!r}: the in-process simulator is not available: {exc}") from exc
    transport: Transport = SimTransport(parsed.url, clock)
    return transport


# The scheme registry: a constant table (a new scheme is a new backend module plus one line here).
SCHEMES: Mapping[str, Callable[[ParsedUrl, Clock], Transport]] = MappingProxyType(
    {"serial": _build_serial, "pty": _build_serial, "sim": _build_sim}
)


def known_schemes() -> list[str]:
    """The schemes :func:`open_transport` accepts, including the ``spy+`` wrapper form."""
    return [*sorted(SCHEMES), f"{SPY_PREFIX}<scheme>"]


def open_transport(url: str, *, clock: Clock) -> Transport:
    """Build (not open) the transport for ``url``.

    Raises :class:`UnknownSchemeError` (listing the known schemes) or :class:`ConfigError` for a bad option.
    """
    if url.startswith(SPY_PREFIX):
        from drivers.transport.spy import SpyTransport

        return SpyTransport(open_transport(url[len(SPY_PREFIX) :], clock=clock))
    parsed = parse_url(url)
    build = SCHEMES.get(parsed.scheme)
    if build is None:
        raise UnknownSchemeError(
            f"unknown device URL scheme {parsed.scheme!r} in {url!r}; known schemes: {', '.join(known_schemes())}"
        )
    return build(parsed, clock)


def clock_for_url(url: str) -> Clock:
    """``ScaledClock(speed)`` for ``sim://`` and ``pty://`` URLs with ``speed``, the lock-step clock for
    ``speed=max``, else a RealClock."""
    if url.startswith(SPY_PREFIX):
        url = url[len(SPY_PREFIX) :]
    parsed = parse_url(url)
    speed = url_speed(parsed) if parsed.scheme in ("sim", "pty") else None
    if speed is None:
        return RealClock()
    if math.isinf(speed):
        from drivers.sim.lockstep import LockstepClock

        return LockstepClock()
    return ScaledClock(speed)


__all__ = [
    "SCHEMES",
    "ParsedUrl",
    "Transport",
    "clock_for_url",
    "known_schemes",
    "open_transport",
    "parse_url",
    "url_speed",
]
