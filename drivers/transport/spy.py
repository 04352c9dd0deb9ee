"""``spy+URL``: wraps any transport and logs every byte read and written, in hex, at DEBUG.

Logger ``drivers.transport.spy``; the hex is formatted only when DEBUG is enabled for it, so a spy
costs nothing when its logger is quiet. Errors pass through unchanged.
"""

from __future__ import annotations

import logging

from drivers.transport import SPY_PREFIX, Transport

logger = logging.getLogger(__name__)


class SpyTransport:
    """A transport that logs the traffic of ``inner``; its URL is ``spy+`` + the inner URL."""

    def __init__(self, inner: Transport) -> None:
        self.inner = inner
        self.url = SPY_PREFIX + inner.url

    async def open(self) -> None:
        logger.debug("%s: open", self.inner.url)
        await self.inner.open()

    async def read(self) -> bytes:
        data = await self.inner.read()
        if logger.isEnabledFor(logging.DEBUG):
            logger.debug("%s rx %d: %s", self.inner.url, len(data), data.hex(" "))
        return data

    async def write(self, data: bytes) -> None:
        if logger.isEnabledFor(logging.DEBUG):
            logger.debug("%s tx %d: %s", self.inner.url, len(data), bytes(data).hex(" "))
        await self.inner.write(data)

    async def aclose(self) -> None:
        logger.debug("%s: close", self.inner.url)
        await self.inner.aclose()

    def __getattr__(self, name: str) -> object:
        # Backend extras (a simulator's ``robot``, byte counters) stay reachable through the spy.
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)
