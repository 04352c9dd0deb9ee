"""The ZeroMQ wire format: a public contract (documented in the README; schema version :data:`SCHEMA_VERSION`).

Every message on the telemetry PUB socket is ONE frame::

    <topic ASCII> b" " <msgpack map>

Single frames so that a client may use ``ZMQ_CONFLATE`` (which does not support multi-part messages).
Subscribe to ``b"odom "`` (topic plus the space) to match one topic exactly: PUB/SUB matches byte prefixes.
Every map has ``v`` (schema version, int), ``seq`` (per-topic counter from 0, +1 per message sent on that
topic by this daemon process: a gap means dropped messages, a reset means a restart) and ``stamp_s``
(float, the daemon clock's seconds: monotonic, simulated time under the simulator). Floats are float64,
arrays are msgpack arrays (not numpy), bytes fields are msgpack ``bin``. Keys are added, never renamed or
re-typed, within one schema version; clients must ignore keys they do not know.

Topics (payload keys besides ``v``, ``seq``, ``stamp_s``):

========  ======================================================================================
odom      ``x_m, y_m, theta_rad, v_mps, w_radps`` (odometry frame, pose integrated from the wheels)
sonar     ``ranges_m``: 16 floats in ring order, ``max_range_m`` where no echo; ``max_range_m``
ir        ``values``: 16 ints in ring order (larger = nearer, 0 = nothing)
bump      ``panels``: list of bools (panel 0 front, 1 rear); ``any``: bool
status    ``state`` (base link: connecting / running / disconnected), ``battery_v`` (float or nil),
          ``frames_ok``, ``bad_frames``, ``bad_checksum``, ``bad_length``, ``missing_end``, ``uptime_s``,
          ``behavior``, ``camera`` (nil without a camera, else a map with at least ``state``), ``stats``
vsonar    ``heights``: 8 floats in [0, 1] left to right (1 = no edge), ``ranges_m``: 8 floats
image     ``format`` ("jpeg"), ``width``, ``height``, ``data`` (bytes): a downscaled camera frame (optional)
range     ``ranges_m``: 16 floats, ``bearings_rad``, ``source``: the ARTMAP virtual sensors (b14d.mapper)
sample    a labelled training sample: dataset columns + ``run_id``, ``index``, ``run_size`` (b14d.collection)
collection  the collector's counters (b14d.collection)
grid      ``resolution_m, origin_m, width, height, encoding, data``, ``source`` (b14d.mapper)
========  ======================================================================================

This module is sans-IO: it builds and parses frames; :mod:`b14d.publisher` owns the socket.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from drivers.types import BumpState, IrScan, Odometry, SonarScan, VisualSonar

__all__ = [
    "SCHEMA_VERSION",
    "TOPICS",
    "Message",
    "TopicEncoder",
    "WireError",
    "bump_payload",
    "decode",
    "encode",
    "finite_or_none",
    "ir_payload",
    "odom_payload",
    "packb",
    "payload_for",
    "sonar_payload",
    "topic_prefix",
    "unpackb",
    "vsonar_payload",
]

SCHEMA_VERSION = 1
TOPICS: tuple[str, ...] = ("odom", "sonar", "ir", "bump", "status", "vsonar", "image", "range", "sample",
                           "collection", "grid")
_RESERVED = frozenset({"v", "seq", "stamp_s"})


class WireError(ValueError):
    """A frame or payload that does not follow the wire format (the message says how)."""


@dataclass(frozen=True, slots=True)
class Message:
    """One decoded PUB message: its topic and the whole map (``v``, ``seq``, ``stamp_s`` included)."""

    topic: str
    body: dict[str, Any]

    @property
    def seq(self) -> int:
        return int(self.body["seq"])

    @property
    def stamp_s(self) -> float:
        return float(self.body["stamp_s"])


def _to_msgpack(obj: Any) -> Any:
    """``default`` hook: numpy scalars and arrays become plain msgpack values; anything else is an error."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, (tuple, frozenset, set)):
        return list(obj)
    raise TypeError(f"cannot encode {type(obj).__name__} on the wire")


def packb(obj: Any) -> bytes:
    """msgpack-encode ``obj`` (numpy values converted, bytes as ``bin``, str as ``str``)."""
    try:
        out: bytes = msgpack.packb(obj, use_bin_type=True, default=_to_msgpack)
    except (TypeError, ValueError, OverflowError) as exc:
        raise WireError(f"cannot encode payload: {exc}") from exc
    return out


def unpackb(data: bytes, *, max_bytes: int | None = None) -> Any:
    """msgpack-decode one complete object; raises :class:`WireError` on anything malformed or trailing."""
    if max_bytes is not None and len(data) > max_bytes:
        raise WireError(f"message of {len(data)} bytes exceeds the limit of {max_bytes}")
    try:
        return msgpack.unpackb(data, raw=False, strict_map_key=True, use_list=True)
    except (msgpack.ExtraData, msgpack.FormatError, msgpack.StackError, ValueError, TypeError) as exc:
        raise WireError(f"not a msgpack object: {exc}") from exc


_TOPIC_RE = re.compile(r"^[A-Za-z0-9_./-]+$")


def _check_topic(topic: str) -> bytes:
    if not _TOPIC_RE.match(topic):
        raise WireError(f"bad topic {topic!r}: must be non-empty ASCII letters, digits or _ . / -")
    return topic.encode("ascii")


def topic_prefix(topic: str) -> bytes:
    """The subscription prefix matching exactly ``topic`` (``b"odom "``)."""
    return _check_topic(topic) + b" "


def encode(topic: str, payload: Mapping[str, Any], *, seq: int, stamp_s: float) -> bytes:
    """One wire frame for ``payload`` on ``topic``; ``payload`` must not set ``v``/``seq``/``stamp_s``."""
    clash = _RESERVED.intersection(payload)
    if clash:
        raise WireError(f"payload must not set reserved keys {sorted(clash)}")
    body = {"v": SCHEMA_VERSION, "seq": int(seq), "stamp_s": float(stamp_s), **payload}
    return topic_prefix(topic) + packb(body)


def decode(frame: bytes) -> Message:
    """Parse one wire frame; raises :class:`WireError` naming what is wrong."""
    space = frame.find(b" ")
    if space <= 0:
        raise WireError("frame has no '<topic> ' prefix")
    try:
        topic = frame[:space].decode("ascii")
    except UnicodeDecodeError as exc:
        raise WireError("topic is not ASCII") from exc
    body = unpackb(frame[space + 1:])
    if not isinstance(body, dict):
        raise WireError(f"payload of {topic!r} is a {type(body).__name__}, not a map")
    for key in ("v", "seq", "stamp_s"):
        if key not in body:
            raise WireError(f"payload of {topic!r} lacks {key!r}")
    if body["v"] != SCHEMA_VERSION:
        raise WireError(f"{topic!r}: schema version {body['v']!r}, this client speaks {SCHEMA_VERSION}")
    return Message(topic, body)


class TopicEncoder:
    """Encodes frames and keeps the per-topic ``seq`` counters of one publisher (no global state)."""

    def __init__(self) -> None:
        self._seq: dict[str, int] = {}

    def encode(self, topic: str, payload: Mapping[str, Any], stamp_s: float) -> bytes:
        """The next frame on ``topic`` (increments that topic's ``seq`` only if encoding succeeds)."""
        seq = self._seq.get(topic, 0)
        frame = encode(topic, payload, seq=seq, stamp_s=stamp_s)
        self._seq[topic] = seq + 1
        return frame

    def next_seq(self, topic: str) -> int:
        """The ``seq`` the next message on ``topic`` will carry."""
        return self._seq.get(topic, 0)


# ------------------------------------------------------------------------------- payloads from driver values


def _floats(values: Any) -> list[float]:
    return [float(x) for x in np.asarray(values, dtype=np.float64).ravel()]


def odom_payload(odom: Odometry) -> dict[str, Any]:
    return {"x_m": float(odom.x_m), "y_m": float(odom.y_m), "theta_rad": float(odom.theta_rad),
            "v_mps": float(odom.v_mps), "w_radps": float(odom.w_radps)}


def sonar_payload(scan: SonarScan) -> dict[str, Any]:
    ranges = np.asarray(scan.ranges_m, dtype=np.float64)
    # Never put NaN/inf on the wire: "no echo" is the maximum range by contract.
    ranges = np.where(np.isfinite(ranges), ranges, scan.max_range_m)
    return {"ranges_m": _floats(ranges), "max_range_m": float(scan.max_range_m)}


def ir_payload(scan: IrScan) -> dict[str, Any]:
    return {"values": [int(x) for x in np.asarray(scan.values).ravel()]}


def bump_payload(bump: BumpState) -> dict[str, Any]:
    return {"panels": [bool(p) for p in bump.panels], "any": bool(bump.any)}


def vsonar_payload(vs: VisualSonar) -> dict[str, Any]:
    return {"heights": _floats(vs.heights), "ranges_m": _floats(vs.ranges_m)}


def payload_for(value: object) -> tuple[str, dict[str, Any], float] | None:
    """``(topic, payload, stamp_s)`` for a driver value that has a topic, else ``None``."""
    if isinstance(value, Odometry):
        return "odom", odom_payload(value), value.stamp_s
    if isinstance(value, SonarScan):
        return "sonar", sonar_payload(value), value.stamp_s
    if isinstance(value, IrScan):
        return "ir", ir_payload(value), value.stamp_s
    if isinstance(value, BumpState):
        return "bump", bump_payload(value), value.stamp_s
    if isinstance(value, VisualSonar):
        return "vsonar", vsonar_payload(value), value.stamp_s
    return None


def finite_or_none(value: float | None) -> float | None:
    """``value`` if it is a finite number, else ``None`` (nil on the wire)."""
    if value is None or not math.isfinite(value):
        return None
    return float(value)
