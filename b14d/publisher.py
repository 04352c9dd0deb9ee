"""The telemetry PUB socket owner: single-frame wire messages (:mod:`b14d.wire`), never blocking the loop.

:meth:`Publisher.publish` is synchronous and never waits: it sends with ``NOBLOCK`` and counts a message
that ZeroMQ refuses (high-water mark) as dropped, because a slow subscriber must never stall the control
path. A PUB socket with no subscriber simply discards.

Per-topic rate limits (messages per clock second, 0 = unlimited) are token buckets holding at most
``burst`` tokens: a message goes out at once while a token is left (so the two odometry updates that a
pair of axis reports produces back to back are not delayed), otherwise it is held as that topic's
*pending* message, replacing any older pending one (latest wins, nothing queues up), and
:meth:`Publisher.run` sends it as soon as the next token is due. So a burst of ten reports becomes
``burst`` messages at once plus one carrying the newest value, the average never exceeds the rate, and the
last state before a pause is always delivered. ``seq`` counts messages actually handed to the socket.

``LINGER`` is set small so that closing the daemon does not hang on an unreachable subscriber.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Mapping
from typing import Any

import zmq

from b14d.wire import TopicEncoder
from b14d.zmqsock import bind_with_options
from drivers.clock import Clock

__all__ = ["Publisher"]

log = logging.getLogger(__name__)

_EPS = 1e-9  # a token that is due "now" must not be missed by floating-point round-off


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
        burst: int = 2,
    ) -> None:
        self._context = context
        self._requested = endpoint
        self._clock = clock
        if burst < 1:
            raise ValueError(f"burst must be >= 1, got {burst}")
        self._rate_hz = {t: float(r) for t, r in (rates_hz or {}).items() if r > 0 and math.isfinite(r)}
        self._burst = float(burst)
        self._tokens: dict[str, float] = {}
        self._refilled_s: dict[str, float] = {}
        self._linger_ms = linger_ms
        self._sndhwm = sndhwm
        self._socket: zmq.Socket[bytes] | None = None
        self._encoder = TopicEncoder()
        self._pending: dict[str, tuple[dict[str, Any], float]] = {}
        self._wake = asyncio.Event()
        self.endpoint = endpoint
        self.sent: dict[str, int] = {}
        self.dropped = 0
        self.coalesced = 0

    def bind(self) -> str:
        """Bind the socket; returns the actual endpoint (port 0 / ``*`` resolved). Raises ``zmq.ZMQError``."""
        sock: zmq.Socket[bytes] = self._context.socket(zmq.PUB)
        self.endpoint = bind_with_options(
            sock, self._requested, {zmq.LINGER: self._linger_ms, zmq.SNDHWM: self._sndhwm}
        )
        self._socket = sock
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
        now = self._clock.now_s()
        stamp = now if stamp_s is None else stamp_s
        if topic in self._rate_hz:
            if topic in self._pending or self._refill(topic, now) < 1.0 - _EPS:
                if topic in self._pending:
                    self.coalesced += 1
                self._pending[topic] = (dict(payload), stamp)
                self._wake.set()
                return
            self._tokens[topic] -= 1.0
        self._send(topic, payload, stamp)

    def _refill(self, topic: str, now_s: float) -> float:
        """The topic's tokens at ``now_s`` (a new topic starts with a full bucket)."""
        last = self._refilled_s.get(topic)
        tokens = self._burst if last is None else min(
            self._burst, self._tokens[topic] + (now_s - last) * self._rate_hz[topic])
        self._tokens[topic] = tokens
        self._refilled_s[topic] = now_s
        return tokens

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
        """Send each pending rate-limited message as soon as its topic's next token is due. Runs until cancelled."""
        while True:
            if not self._pending:
                self._wake.clear()
                await self._wake.wait()
                continue
            now = self._clock.now_s()
            # When each pending topic's next token is due.
            deadline, topic = min(
                (now + max(0.0, 1.0 - _EPS - self._refill(t, now)) / self._rate_hz[t], t) for t in self._pending)
            if deadline > now:
                self._wake.clear()
                # Sleep on the clock, waking early if a new topic becomes pending (its deadline may be sooner).
                # asyncio.wait, not wait_for: Python 3.11's wait_for can swallow a cancellation that arrives
                # as the inner wait completes, which would leave this task running after shutdown.
                sleeper = asyncio.ensure_future(self._clock.sleep_until(deadline))
                waker = asyncio.ensure_future(self._wake.wait())
                try:
                    await asyncio.wait((sleeper, waker), return_when=asyncio.FIRST_COMPLETED)
                finally:
                    sleeper.cancel()
                    waker.cancel()
                continue
            payload, stamp = self._pending.pop(topic)
            self._tokens[topic] = max(0.0, self._tokens[topic] - 1.0)
            self._send(topic, payload, stamp)
