"""Binding a ZeroMQ socket with its options set first, and learning the endpoint it actually bound.

Shared by the telemetry PUB (:mod:`b14d.publisher`) and the command ROUTER (:mod:`b14d.rpc`): both set
their options before ``bind`` (ZeroMQ applies most of them only to connections made afterwards), both
close the socket at once if the bind fails (so a refused endpoint leaks nothing and does not linger), and
both report the resolved endpoint (``tcp://*:0`` becomes the real port).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, TypeVar

import zmq

__all__ = ["bind_with_options"]

S = TypeVar("S", bound="zmq.Socket[Any]")


def bind_with_options(sock: S, endpoint: str, options: Mapping[int, int]) -> str:
    """Set ``options`` (``zmq.LINGER`` ... -> int value) on ``sock``, bind it to ``endpoint``, return the
    endpoint actually bound (``LAST_ENDPOINT``; ``endpoint`` itself if ZeroMQ reports none).

    On ``zmq.ZMQError`` (bad option, endpoint in use or malformed) the socket is closed with linger 0 and
    the error re-raised; the caller must not use ``sock`` afterwards.
    """
    try:
        for option, value in options.items():
            sock.setsockopt(option, value)
        sock.bind(endpoint)
    except zmq.ZMQError:
        sock.close(linger=0)
        raise
    last = sock.getsockopt(zmq.LAST_ENDPOINT)
    return last.decode() if isinstance(last, bytes) and last else endpoint
