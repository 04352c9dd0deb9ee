"""Session recordings in MCAP, and the live Foxglove WebSocket.

Why foxglove-sdk (its Rust core writes the MCAP) rather than the plain ``mcap`` writer: the same
channels that go into the file can be served live to the Foxglove app over its WebSocket
(``b14d run --foxglove``), and the well-known Foxglove schemas make the file open with working 3-D
and plot panels without any b14d-specific plug-in. The ``mcap`` package is used to *read* files back.

Every recorded message goes on two channels:

- ``b14d/<topic>`` — the exact wire map (msgpack, ``message_encoding="msgpack"``), so
  ``b14d map FILE.mcap`` replays the very messages the live mapper saw;
- a viewer channel with a Foxglove schema where one fits: ``/sonar`` and ``/range`` as
  ``foxglove.LaserScan``, ``/tf`` as ``foxglove.FrameTransform`` (world → base_link from odometry),
  ``/grid`` as ``foxglove.Grid`` (int8 occupancy in [-100, 100]).

Each :class:`Recorder` uses its own ``foxglove.Context``, so two daemons in one process do not share
channels.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import foxglove
import msgpack
from foxglove import channels as fchannels
from foxglove import messages as fmsg

log = logging.getLogger(__name__)

RAW_PREFIX = "b14d/"
RAW_ENCODING = "msgpack"


def _stamp(stamp_s: float) -> fmsg.Timestamp:
    sec = math.floor(stamp_s)
    return fmsg.Timestamp(sec, round((stamp_s - sec) * 1e9) % 1_000_000_000)


def _yaw_quaternion(theta_rad: float) -> fmsg.Quaternion:
    return fmsg.Quaternion(x=0.0, y=0.0, z=math.sin(theta_rad / 2), w=math.cos(theta_rad / 2))


class _ViewerChannels:
    """Foxglove well-known-schema channels for the topics that have a natural schema."""

    def __init__(self, context: foxglove.Context) -> None:
        self.tf = fchannels.FrameTransformChannel("/tf", context=context)
        self.sonar = fchannels.LaserScanChannel("/sonar", context=context)
        self.range = fchannels.LaserScanChannel("/range", context=context)
        self.grid = fchannels.GridChannel("/grid", context=context)

    def log(self, topic: str, msg: Mapping[str, Any], log_time_ns: int) -> None:
        stamp = _stamp(float(msg.get("stamp_s", 0.0)))
        if topic == "odom":
            self.tf.log(fmsg.FrameTransform(
                timestamp=stamp, parent_frame_id="world", child_frame_id="base_link",
                translation=fmsg.Vector3(x=float(msg["x_m"]), y=float(msg["y_m"]), z=0.0),
                rotation=_yaw_quaternion(float(msg["theta_rad"])),
            ), log_time=log_time_ns)
        elif topic in ("sonar", "range"):
            ranges = [float(r) for r in msg["ranges_m"]]
            start = math.radians(11.25) if topic == "sonar" else 0.0
            channel = self.sonar if topic == "sonar" else self.range
            channel.log(fmsg.LaserScan(
                timestamp=stamp, frame_id="base_link", pose=fmsg.Pose(
                    position=fmsg.Vector3(x=0.0, y=0.0, z=0.0), orientation=_yaw_quaternion(0.0)),
                start_angle=start, end_angle=start + math.radians(22.5) * (len(ranges) - 1), ranges=ranges,
            ), log_time=log_time_ns)
        elif topic == "grid":
            ox, oy, oth = (float(v) for v in msg["origin_m"])
            width = int(msg["width"])
            self.grid.log(fmsg.Grid(
                timestamp=stamp, frame_id="world",
                pose=fmsg.Pose(position=fmsg.Vector3(x=ox, y=oy, z=0.0), orientation=_yaw_quaternion(oth)),
                column_count=width,
                cell_size=fmsg.Vector2(x=float(msg["resolution_m"]), y=float(msg["resolution_m"])),
                row_stride=width, cell_stride=1,
                fields=[fmsg.PackedElementField(name="occupancy", offset=0,
                                                type=fmsg.PackedElementFieldNumericType.Int8)],
                data=bytes(msg["data"]),
            ), log_time=log_time_ns)


class Recorder:
    """Writes wire messages to an MCAP file (and optionally serves them to the Foxglove app).

    ``record()`` is cheap enough for the control path (the Rust writer buffers); call :meth:`close`
    (idempotent) to finish the file — an unclosed file is still readable up to its last chunk.
    Raises ``OSError`` subclasses (e.g. a full disk) from ``record``/``close``; the runtime reports
    them and stops recording rather than crashing.
    """

    def __init__(self, path: str | Path | None, *, foxglove_port: int | None = None,
                 foxglove_host: str = "127.0.0.1") -> None:
        self._context = foxglove.Context()
        self._raw: dict[str, foxglove.Channel] = {}
        self._viewer = _ViewerChannels(self._context)
        self._writer: foxglove.MCAPWriter | None = None
        self._server: Any = None
        self.path = Path(path) if path is not None else None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = foxglove.open_mcap(self.path, allow_overwrite=True, context=self._context)
        if foxglove_port is not None:
            self._server = foxglove.start_server(name="b14d", host=foxglove_host, port=foxglove_port,
                                                 context=self._context)
            log.info("Foxglove WebSocket on ws://%s:%d", foxglove_host, self._server.port)
        self.messages = 0

    @property
    def foxglove_port(self) -> int | None:
        return None if self._server is None else int(self._server.port)

    def record(self, topic: str, msg: Mapping[str, Any], stamp_s: float | None = None) -> None:
        """Record one wire map under ``topic`` (``stamp_s`` defaults to the map's own)."""
        stamp = float(msg.get("stamp_s", 0.0)) if stamp_s is None else stamp_s
        log_time_ns = max(0, round(stamp * 1e9))
        channel = self._raw.get(topic)
        if channel is None:
            # No schema language for msgpack maps: the schema record names the b14d wire version.
            schema = foxglove.Schema(name=f"b14d.{topic}.v1", encoding="", data=b"")
            channel = foxglove.Channel(RAW_PREFIX + topic, schema=schema, message_encoding=RAW_ENCODING,
                                       context=self._context)
            self._raw[topic] = channel
        channel.log(msgpack.packb(dict(msg), use_bin_type=True), log_time=log_time_ns)
        self._viewer.log(topic, msg, log_time_ns)
        self.messages += 1

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        if self._server is not None:
            self._server.stop()
            self._server = None


def iter_recording(path: str | Path, topics: set[str] | None = None) -> Iterator[tuple[str, dict[str, Any]]]:
    """Yield ``(topic, wire map)`` from a b14d MCAP file in log-time order.

    Raises ``ValueError`` naming the file if it is not an MCAP file b14d can read.
    """
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    p = Path(path)
    try:
        with p.open("rb") as f:
            reader = make_reader(f)
            wanted = None if topics is None else [RAW_PREFIX + t for t in topics]
            for _schema, channel, message in reader.iter_messages(topics=wanted, log_time_order=True):
                if not channel.topic.startswith(RAW_PREFIX) or channel.message_encoding != RAW_ENCODING:
                    continue
                yield channel.topic[len(RAW_PREFIX):], msgpack.unpackb(message.data, raw=False)
    except (McapError, msgpack.UnpackException, EOFError) as exc:
        raise ValueError(f"{p}: not a readable b14d MCAP recording ({exc})") from exc
