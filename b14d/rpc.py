"""The command socket: a ROUTER that answers msgpack requests, so plain REQ clients work and many at once.

Request: one msgpack map ``{"cmd": NAME, ...arguments}``; an optional ``"id"`` (any msgpack value) is
echoed in the reply so DEALER clients can match replies. Reply: one msgpack map, ``{"ok": true, ...}`` or
``{"ok": false, "error": "<clear reason>"}``. Both travel in a single frame after the usual envelope
(REQ: identity + empty delimiter; DEALER: identity, with or without the delimiter). Every request gets
exactly one reply, malformed or not; nothing a client sends can stop the server.

Commands live in a :class:`CommandRegistry`: the runtime registers ``status``, ``velocity``, ``stop`` and
``behavior``; later stages register theirs (``grid``, ``save_map``) the same way. A handler receives a
:class:`Request` whose typed getters (:meth:`Request.number` ...) raise :class:`CommandError` with a clear
message for missing or mistyped arguments; arguments a command does not declare are refused before the
handler runs. Handlers may be plain functions or coroutines; each runs under a timeout.
"""

from __future__ import annotations

import asyncio
import inspect
import logging
import math
from collections.abc import Awaitable, Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import zmq
import zmq.asyncio

from b14d.wire import WireError, packb, unpackb
from b14d.zmqsock import bind_with_options

__all__ = ["CommandError", "CommandRegistry", "Handler", "Request", "RpcServer"]

log = logging.getLogger(__name__)

Reply = dict[str, Any]
Handler = Callable[["Request"], Reply | Awaitable[Reply]]


class CommandError(Exception):
    """Raised by a handler (or the server) for a request it refuses; the message is the reply's ``error``."""


class Request:
    """One decoded request map with typed argument getters (the getters raise :class:`CommandError`)."""

    def __init__(self, cmd: str, args: Mapping[str, Any]) -> None:
        self.cmd = cmd
        self.args = dict(args)

    def __contains__(self, key: str) -> bool:
        return key in self.args

    def _missing(self, key: str) -> CommandError:
        return CommandError(f"{self.cmd}: missing argument {key!r}")

    def _wrong(self, key: str, what: str, value: Any) -> CommandError:
        return CommandError(f"{self.cmd}: {key!r} must be {what}, got {type(value).__name__} {value!r:.60}")

    def number(self, key: str, default: float | None = None) -> float:
        """A finite int or float argument (booleans refused); ``default`` if absent (required when None)."""
        if key not in self.args:
            if default is None:
                raise self._missing(key)
            return default
        value = self.args[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self._wrong(key, "a number", value)
        try:
            out = float(value)
        except OverflowError:  # an int too large for a float
            out = math.copysign(math.inf, value)
        if not math.isfinite(out):
            raise self._wrong(key, "a finite number", value)
        return out

    def optional_number(self, key: str) -> float | None:
        """Like :meth:`number`, ``None`` when absent (msgpack nil also counts as absent)."""
        if self.args.get(key) is None:
            return None
        return self.number(key)

    def string(self, key: str, default: str | None = None) -> str:
        """A string argument; ``default`` if absent (required when None)."""
        if key not in self.args:
            if default is None:
                raise self._missing(key)
            return default
        value = self.args[key]
        if not isinstance(value, str):
            raise self._wrong(key, "a string", value)
        return value

    def boolean(self, key: str, default: bool | None = None) -> bool:
        """A boolean argument; ``default`` if absent (required when None)."""
        if key not in self.args:
            if default is None:
                raise self._missing(key)
            return default
        value = self.args[key]
        if not isinstance(value, bool):
            raise self._wrong(key, "true or false", value)
        return value


@dataclass(frozen=True)
class _Command:
    name: str
    handler: Handler
    args: frozenset[str]
    help: str


class CommandRegistry:
    """Named command handlers with their declared argument names."""

    def __init__(self) -> None:
        self._commands: dict[str, _Command] = {}

    def register(self, name: str, handler: Handler, *, args: Iterable[str] = (), help: str = "") -> None:
        """Add command ``name``; ``args`` are the argument names it accepts (others are refused).

        Raises ``ValueError`` if ``name`` is already registered (replacing silently hides wiring bugs).
        """
        if name in self._commands:
            raise ValueError(f"command {name!r} is already registered")
        self._commands[name] = _Command(name, handler, frozenset(args), help)

    def names(self) -> list[str]:
        return sorted(self._commands)

    def describe(self) -> dict[str, dict[str, Any]]:
        """``{name: {"args": [...], "help": ...}}`` for the ``help`` reply."""
        return {c.name: {"args": sorted(c.args), "help": c.help} for c in self._commands.values()}

    async def dispatch(self, raw: bytes, *, timeout_s: float = 5.0, max_bytes: int | None = None) -> Reply:
        """The reply map for one raw request body. Never raises (except cancellation)."""
        req_id: Any = None
        try:
            try:
                message = unpackb(raw, max_bytes=max_bytes)
            except WireError as exc:
                raise CommandError(f"request is not a msgpack map: {exc}") from None
            if not isinstance(message, dict):
                raise CommandError(f"request must be a msgpack map like {{'cmd': 'status'}}, "
                                   f"got a {type(message).__name__}")
            req_id = message.pop("id", None)
            if "cmd" not in message:
                raise CommandError(f"request lacks 'cmd' (commands: {', '.join(self.names())})")
            cmd = message.pop("cmd")
            if not isinstance(cmd, str):
                raise CommandError(f"'cmd' must be a string, got {type(cmd).__name__}")
            command = self._commands.get(cmd)
            if command is None:
                raise CommandError(f"unknown command {cmd[:40]!r} (commands: {', '.join(self.names())})")
            extra = sorted(str(k) for k in message if k not in command.args)
            if extra:
                allowed = ", ".join(sorted(command.args)) or "none"
                raise CommandError(f"{cmd}: unknown argument(s) {', '.join(extra)} (accepted: {allowed})")
            result = command.handler(Request(cmd, message))
            if inspect.isawaitable(result):
                try:
                    # asyncio.timeout, not wait_for: 3.11's wait_for may swallow a concurrent cancellation.
                    async with asyncio.timeout(timeout_s):
                        result = await result
                except TimeoutError:
                    raise CommandError(f"{cmd}: timed out after {timeout_s} s") from None
            reply: Reply = {"ok": True, **result}
        except CommandError as exc:
            reply = {"ok": False, "error": str(exc)}
        except Exception as exc:
            # A handler bug must not take the daemon down; it is logged with its traceback and reported.
            log.exception("command handler failed")
            reply = {"ok": False, "error": f"internal error: {type(exc).__name__}: {exc}"}
        if req_id is not None:
            reply["id"] = req_id
        return reply


class RpcServer:
    """Owns the bound ROUTER socket and answers requests through a :class:`CommandRegistry`.

    Requests are answered one at a time in arrival order (handlers are short; a slow one is cut off by
    ``timeout_s``). ``max_request_bytes`` is enforced by ZeroMQ (``MAXMSGSIZE``: an oversized message drops
    that peer's connection) and again when decoding.
    """

    def __init__(
        self,
        context: zmq.asyncio.Context,
        endpoint: str,
        registry: CommandRegistry,
        *,
        timeout_s: float = 5.0,
        max_request_bytes: int = 65536,
        linger_ms: int = 100,
    ) -> None:
        self._context = context
        self._requested = endpoint
        self.registry = registry
        self._timeout_s = timeout_s
        self._max_bytes = max_request_bytes
        self._linger_ms = linger_ms
        self._socket: zmq.asyncio.Socket | None = None
        self.endpoint = endpoint
        self.requests = 0
        self.errors = 0

    def bind(self) -> str:
        """Bind the ROUTER; returns the actual endpoint. Raises ``zmq.ZMQError``."""
        sock = self._context.socket(zmq.ROUTER)
        # Envelope frames are small; allow them on top of the body limit.
        self.endpoint = bind_with_options(
            sock, self._requested, {zmq.LINGER: self._linger_ms, zmq.MAXMSGSIZE: self._max_bytes + 1024}
        )
        self._socket = sock
        log.info("command ROUTER bound at %s", self.endpoint)
        return self.endpoint

    def close(self) -> None:
        """Close the socket (idempotent)."""
        if self._socket is not None:
            self._socket.close(linger=self._linger_ms)
            self._socket = None

    async def run(self) -> None:
        """Answer requests until cancelled."""
        sock = self._socket
        if sock is None:
            raise RuntimeError("RpcServer.run() before bind()")
        while True:
            frames: list[bytes] = await sock.recv_multipart()
            envelope, body = _split_envelope(frames)
            self.requests += 1
            if body is None:
                reply: Reply = {"ok": False, "error": "request must be exactly one frame after the envelope"}
            else:
                reply = await self.registry.dispatch(body, timeout_s=self._timeout_s, max_bytes=self._max_bytes)
            if not reply.get("ok"):
                self.errors += 1
            try:
                data = packb(reply)
            except WireError as exc:
                log.error("cannot encode reply %r: %s", reply, exc)
                data = packb({"ok": False, "error": f"internal error: reply not encodable: {exc}"})
            try:
                await sock.send_multipart([*envelope, data], flags=zmq.NOBLOCK)
            except zmq.Again:
                log.warning("dropping a reply: the client's queue is full")


def _split_envelope(frames: list[bytes]) -> tuple[list[bytes], bytes | None]:
    """``(envelope, body)``: ROUTER prepends the peer identity; REQ adds an empty delimiter frame."""
    if len(frames) < 2:
        return frames, None
    if b"" in frames[1:]:
        i = frames.index(b"", 1)
        envelope, rest = frames[: i + 1], frames[i + 1:]
    else:
        envelope, rest = frames[:1], frames[1:]
    if len(rest) != 1:
        return envelope, None
    return envelope, rest[0]
