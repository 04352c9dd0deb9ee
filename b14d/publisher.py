"""The telemetry PUB socket owner: single-frame wire messages (:mod:`b14d.wire`), never blocking the loop.

:meth:`Publisher.publish` is synchronous and never waits: it sends with ``NOBLOCK`` and counts a message
that ZeroMQ refuses (high-water mark) as dropped, because a slow subscriber must never stall the control
path. A PUB socket with no subscriber simply discards.

Per-topic rate limits (messages per clock second, 0 = unlimited): a message arriving within the period of
the last one sent on its topic is held as that topic's *pending* message, replacing any older pending one
(latest wins, nothing queues up), and :meth:`Publisher.run` sends it when the period is over. So a burst
of ten odometry reports becomes one message carrying the newest pose, and the last state before a pause
is always delivered. ``seq`` counts messages actually handed to the socket.

``LINGER`` is set small so that closing the daemon does not hang on an unreachable subscriber.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections.abc import Mapping
from typing import Any

import zmq

from b14d.wire import TopicEncoder
from drivers.clock import Clock

__all__ = ["Publisher"]

log = logging.getLogger(__name__)


class Publisher:
    """Owns one bound PUB socket. Create, :meth:`bind`, run :meth:`run` as a task, :meth:`close` at the end.

    ``rates_hz`` maps topic -> most messages per clock second (absent or 0 = unlimited).
    """

    def __init__(
        self,
        context: zmq.Context[Any],
        endpoint: str,
        clock: Clock,
        *,
        rates_hz: Mapping[str, float] | None = None,
        linger_ms: int = 100,
        sndhwm: int = 1000,
    ) -> None:
        self._context = context
        self._requested = endpoint
        self._clock = clock
        self._period_s = {t: 1.0 / r for t, r in (rates_hz or {}).items() if r > 0 and math.isfinite(r)}
        self._linger_ms = linger_ms
        self._sndhwm = sndhwm
        self._socket: zmq.Socket[bytes] | None = None
        self._encoder = TopicEncoder()
        self._last_sent_s: dict[str, float] = {}
        self._pending: dict[str, tuple[dict[str, Any], float]] = {}
        self._wake = asyncio.Event()
        self.endpoint = endpoint
        self.sent: dict[str, int] = {}
        self.dropped = 0
        self.coalesced = 0

    def bind(self) -> str:
        """Bind the socket; returns the actual endpoint (port 0 / ``*`` resolved). Raises ``zmq.ZMQError``."""
        sock: zmq.Socket[bytes] = self._context.socket(zmq.PUB)
        try:
            sock.setsockopt(zmq.LINGER, self._linger_ms)
            sock.setsockopt(zmq.SNDHWM, self._sndhwm)
            sock.bind(self._requested)
        except zmq.ZMQError:
            sock.close(linger=0)
            raise
        self._socket = sock
        last = sock.getsockopt(zmq.LAST_ENDPOINT)
        self.endpoint = last.decode() if isinstance(last, bytes) and last else self._requested
        log.info("telemetry PUB bound at %s", self.endpoint)
        return self.endpoint

    def close(self) -> None:
        """Close the socket (idempotent); pending rate-limited messages are discarded."""
        if self._socket is not None:
            self._socket.close(linger=self._linger_ms)
            self._socket = None
        self._pending.clear()

    def publish(self, topic: str, payload: Mapping[str, Any], stamp_s: float | None = None) -> None:
        """Send ``payload`` on ``topic`` now, or hold it as the topic's pending message (rate limit).

        ``stamp_s`` defaults to the clock's now. Raises :class:`b14d.wire.WireError` for a payload that
        cannot be encoded (a programming error, reported to the caller rather than dropped silently).
        """
        stamp = self._clock.now_s() if stamp_s is None else stamp_s
        period = self._period_s.get(topic)
        if period is not None:
            now = self._clock.now_s()
            last = self._last_sent_s.get(topic)
            if last is not None and now - last < period:
                if topic in self._pending:
                    self.coalesced += 1
                self._pending[topic] = (dict(payload), stamp)
                self._wake.set()
                return
            self._last_sent_s[topic] = now
        self._send(topic, payload, stamp)

    def _send(self, topic: str, payload: Mapping[str, Any], stamp_s: float) -> None:
        frame = self._encoder.encode(topic, payload, stamp_s)
        if self._socket is None:
            self.dropped += 1
            return
        try:
            self._socket.send(frame, zmq.NOBLOCK, copy=len(frame) < 65536)
        except zmq.Again:
            self.dropped += 1
            return
        self.sent[topic] = self.sent.get(topic, 0) + 1

    def next_seq(self, topic: str) -> int:
        """The ``seq`` of the next message that will be sent on ``topic``."""
        return self._encoder.next_seq(topic)

    async def run(self) -> None:
        """Send pending rate-limited messages when their topic's period is over. Runs until cancelled."""
        while True:
            if not self._pending:
                self._wake.clear()
                await self._wake.wait()
                continue
            now = self._clock.now_s()
            due: list[tuple[float, str]] = []
            for topic in self._pending:
                due.append((self._last_sent_s.get(topic, -math.inf) + self._period_s.get(topic, 0.0), topic))
            due.sort()
            deadline, topic = due[0]
            if deadline > now:
                self._wake.clear()
                # Wake early if a new topic becomes pending (its deadline may be sooner).
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._wake.wait(), timeout=self._clock.to_wall_s(deadline - now))
                continue
            payload, stamp = self._pending.pop(topic)
            self._last_sent_s[topic] = now
            self._send(topic, payload, stamp)
