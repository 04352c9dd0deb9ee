"""``b14d tap TOPIC...``: print telemetry messages as JSON lines (the reference client of the wire format).

Each output line is one message: ``{"topic": ..., "v": 1, "seq": ..., "stamp_s": ..., ...payload}``.
``*`` subscribes to every topic. Bytes fields are replaced by ``{"bytes": LENGTH}`` unless ``--base64``
is given, in which case they are base64 strings. ``--count N`` exits after N messages, ``--timeout S``
exits with status 1 when no message arrives for S seconds. Exit status: 0 normally or on Ctrl-C,
1 on a timeout, 2 on a bad endpoint.
"""

from __future__ import annotations

import argparse
import base64
import json
import math
import sys
import time
from typing import Any

import zmq

from b14d.wire import WireError, decode, topic_prefix

DEFAULT_CONNECT = "tcp://127.0.0.1:5555"


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("tap", help="print telemetry messages as JSON lines",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("topics", nargs="+", metavar="TOPIC", help="topics to print (odom, sonar, status, ...; * = all)")
    p.add_argument("--connect", default=DEFAULT_CONNECT, metavar="ENDPOINT",
                   help=f"the daemon's PUB endpoint (default {DEFAULT_CONNECT})")
    p.add_argument("--count", type=int, default=0, metavar="N", help="exit after N messages (default: never)")
    p.add_argument("--timeout", type=float, default=0.0, metavar="S",
                   help="exit with status 1 if no message arrives for S seconds (default: wait forever)")
    p.add_argument("--base64", action="store_true", help="print bytes fields as base64 instead of their length")
    p.set_defaults(func=run)


def jsonable(value: Any, *, b64: bool = False) -> Any:
    """A JSON-encodable copy of a decoded msgpack value (bytes -> base64 or ``{"bytes": n}``)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v, b64=b64) for k, v in value.items()}
    if isinstance(value, list):
        return [jsonable(v, b64=b64) for v in value]
    if isinstance(value, (bytes, bytearray, memoryview)):
        raw = bytes(value)
        return base64.b64encode(raw).decode("ascii") if b64 else {"bytes": len(raw)}
    if isinstance(value, float) and not math.isfinite(value):  # NaN and inf are not JSON
        return None
    return value


def format_message(frame: bytes, *, b64: bool = False) -> str:
    """One JSON line for a wire frame (raises :class:`b14d.wire.WireError` for a malformed one)."""
    msg = decode(frame)
    return json.dumps({"topic": msg.topic, **jsonable(msg.body, b64=b64)}, allow_nan=False)


def run(args: argparse.Namespace) -> int:
    ctx = zmq.Context()
    sock = ctx.socket(zmq.SUB)
    sock.setsockopt(zmq.LINGER, 0)
    try:
        try:
            sock.connect(args.connect)
        except zmq.ZMQError as exc:
            print(f"b14d tap: cannot connect to {args.connect!r}: {exc}", file=sys.stderr)
            return 2
        for topic in args.topics:
            try:
                sock.setsockopt(zmq.SUBSCRIBE, b"" if topic == "*" else topic_prefix(topic))
            except WireError as exc:
                print(f"b14d tap: {exc}", file=sys.stderr)
                return 2
        return _loop(sock, args)
    except KeyboardInterrupt:
        return 0
    except BrokenPipeError:  # e.g. piped into head: the reader is gone, nothing more to do
        return 0
    finally:
        sock.close(linger=0)
        ctx.term()


def _loop(sock: zmq.Socket[bytes], args: argparse.Namespace) -> int:
    printed = 0
    last_s = time.monotonic()
    while args.count <= 0 or printed < args.count:
        if not sock.poll(200):
            if args.timeout > 0 and time.monotonic() - last_s > args.timeout:
                print(f"b14d tap: no message for {args.timeout} s from {args.connect}", file=sys.stderr)
                return 1
            continue
        frame = sock.recv()
        last_s = time.monotonic()
        try:
            line = format_message(frame, b64=args.base64)
        except WireError as exc:
            print(f"b14d tap: skipping a malformed message: {exc}", file=sys.stderr)
            continue
        print(line, flush=True)
        printed += 1
    return 0
