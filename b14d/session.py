"""Session recording: what a daemon saw and published, into MCAP (``b14d run --record``, ``--foxglove``).

:class:`SessionRecorder` wraps :class:`b14d.recorder.Recorder` (which writes each map on ``b14d/<topic>`` as
msgpack plus Foxglove viewer channels, and can serve them live over Foxglove's WebSocket). It records:

* every driver value the daemon's observers see — ``odom``, ``sonar``, ``ir``, ``bump``, ``vsonar`` — *before*
  the PUB socket's rate limits, in arrival order, so ``b14d map FILE.mcap`` replays exactly the stream the
  live mapper integrated. Recorded ``sonar`` maps add ``stamps_s`` (per-reading times, nil = never read), the
  key the mapper's "fresh readings only" rule needs;
* every other message the daemon publishes (``status``, ``sample``, the mapper's ``range`` and ``grid``), seen
  by a publish observer before the PUB rate limits, and what components hand to :meth:`record` directly
  (the mapper's ``map_params``, which is not published).

Each recorded map is a wire map (``v``, ``seq`` per topic, ``stamp_s`` + payload). Log times are the stamps,
nudged to be strictly increasing so that reading in log-time order gives back the arrival order exactly.
Recording errors (a full disk) are logged once and recording stops; the daemon goes on.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from b14d.mapper import sonar_record_payload
from b14d.wire import SCHEMA_VERSION, bump_payload, ir_payload, odom_payload, vsonar_payload
from drivers.types import BumpState, IrScan, Odometry, SonarScan, VisualSonar

__all__ = ["DRIVER_TOPICS", "RECORDED_TOPICS", "SessionRecorder"]

log = logging.getLogger(__name__)

# Recorded from the driver values themselves (every one, with per-reading sonar stamps), not from the PUB path.
DRIVER_TOPICS = frozenset({"odom", "sonar", "ir", "bump", "vsonar"})
RECORDED_TOPICS: tuple[str, ...] = (
    "odom", "sonar", "ir", "bump", "vsonar", "range", "grid", "status", "sample", "map_params",
)


class SessionRecorder:
    """Records a session (module docstring). ``path`` None: nothing written (``foxglove_port`` only).

    Raises ``OSError`` when the file cannot be created, and whatever foxglove raises when the port is taken.
    """

    def __init__(self, path: str | Path | None, *, foxglove_port: int | None = None,
                 foxglove_host: str = "127.0.0.1", topics: tuple[str, ...] = RECORDED_TOPICS) -> None:
        from b14d.recorder import Recorder

        self.path = Path(path) if path is not None else None
        self.topics = frozenset(topics)
        self._recorder: Recorder | None = Recorder(path, foxglove_port=foxglove_port, foxglove_host=foxglove_host)
        self._seq: dict[str, int] = {}
        self._last_ns = -1
        self.messages = 0
        self.failed: str | None = None

    @property
    def foxglove_port(self) -> int | None:
        return self._recorder.foxglove_port if self._recorder is not None else None

    def attach(self, daemon: Any) -> None:
        """Record the daemon's driver values (an observer) and everything else it publishes (a publish
        observer: ``status``, ``sample``, ``range``, ``grid``, ...). Call :meth:`close` after its ``run()``."""
        daemon.add_observer(self.observe)
        daemon.add_publish_observer(self.on_publish)

    def on_publish(self, topic: str, payload: Mapping[str, Any], stamp_s: float) -> None:
        """Publish observer: messages other than the driver values (those come from :meth:`observe`)."""
        if topic not in DRIVER_TOPICS:
            self.record(topic, payload, stamp_s)

    def observe(self, value: object) -> None:
        """Daemon observer: driver values become recorded maps."""
        if isinstance(value, Odometry):
            self.record("odom", odom_payload(value), value.stamp_s)
        elif isinstance(value, SonarScan):
            self.record("sonar", sonar_record_payload(value), value.stamp_s)
        elif isinstance(value, IrScan):
            self.record("ir", ir_payload(value), value.stamp_s)
        elif isinstance(value, BumpState):
            self.record("bump", bump_payload(value), value.stamp_s)
        elif isinstance(value, VisualSonar):
            self.record("vsonar", vsonar_payload(value), value.stamp_s)

    def record(self, topic: str, payload: Mapping[str, Any], stamp_s: float | None = None) -> None:
        """Record one payload on ``topic`` (ignored when the topic is not recorded or recording stopped)."""
        if self._recorder is None or topic not in self.topics:
            return
        stamp = float(stamp_s) if stamp_s is not None and math.isfinite(stamp_s) else 0.0
        log_ns = max(round(stamp * 1e9), self._last_ns + 1, 0)
        self._last_ns = log_ns
        seq = self._seq.get(topic, 0)
        self._seq[topic] = seq + 1
        body = {**payload, "v": SCHEMA_VERSION, "seq": seq, "stamp_s": stamp}
        try:
            self._recorder.record(topic, body, log_ns / 1e9)
        except OSError as exc:
            self.failed = f"{type(exc).__name__}: {exc}"
            log.error("recording to %s failed (%s); recording stopped", self.path, self.failed)
            self._close_quietly()
            return
        self.messages += 1

    def _close_quietly(self) -> None:
        recorder, self._recorder = self._recorder, None
        if recorder is not None:
            try:
                recorder.close()
            except OSError as exc:
                log.error("closing the recording %s failed: %s", self.path, exc)

    def close(self) -> None:
        """Finish the file and stop the WebSocket server (idempotent)."""
        self._close_quietly()


def session_from_config(cfg: Any) -> SessionRecorder | None:
    """The recorder ``[record]`` asks for (``None``: neither a file nor the Foxglove WebSocket).

    Raises ``b14d.config.ConfigError`` naming ``record.path`` (file cannot be created) or
    ``record.foxglove_port`` (the port does not bind).
    """
    from b14d.config import ConfigError

    rec = cfg.record
    if not rec.path and not rec.foxglove_port:
        return None
    try:
        return SessionRecorder(rec.path or None, foxglove_port=rec.foxglove_port or None,
                               foxglove_host=rec.foxglove_host)
    except OSError as exc:
        raise ConfigError([("record.path", f"cannot record into {rec.path!r}: {exc}")]) from exc
    except RuntimeError as exc:  # foxglove's server errors (e.g. "Failed to bind port")
        raise ConfigError([("record.foxglove_port", f"{rec.foxglove_host}:{rec.foxglove_port}: {exc}")]) from exc
