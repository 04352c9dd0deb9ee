"""Self-supervised collection inside the daemon: labelled runs -> the dataset file and the ``sample`` topic.

:class:`CollectionSink` is a :class:`b14d.runtime.Daemon` event sink (``daemon.add_event_sink(sink)``). For
every :class:`behaviors.wander_collect.RunCompleted` it

1. converts the run's labelled snapshots to dataset :class:`b14d.dataset.Sample` rows (sonar from ring order
   to S1..S16 with :meth:`Sample.from_ring`);
2. appends them to the dataset CSV with :meth:`DatasetWriter.append_run` (one durable write + ``fsync`` per
   run, deduplicated), when the sink has a writer;
3. publishes every sample on topic ``sample`` (payload: :func:`sample_payload`), in run order.

It counts samples, runs and discards by reason (from :class:`Discarded` events and the write path) for
:meth:`CollectionSink.status`, which is also published on topic ``collection`` after every run, write error
and resume (keys: ``state, file, samples, runs, rows_written, duplicates, published, discards, last_error``)
and answered by the RPC command ``collection`` (see :func:`install`).

Write failures (a full disk, an I/O error, a file another writer locked) never take the daemon down: the error
is logged once with the file name and the reason, :meth:`status` shows it (``state: "paused"``,
``last_error``), the run is counted as discarded (``write_error``), nothing of it is published (a sample on the
wire is always in the file), and collection *pauses*: the ``on_pause`` callback runs (the daemon wiring
switches the robot to ``idle``) and later runs are dropped (``paused``) until :meth:`CollectionSink.resume`.

Run ids: ``run_id`` on the wire is the behaviour's run key ``"<session>-<n>"``. :func:`new_session_id` gives a
session number unique across daemon starts (milliseconds since the epoch), to be passed as
``WanderCollectParams.session``, so remote collectors can deduplicate on ``(run_id, index)`` across restarts.

The topic ``sample`` is never rate-limited or conflated: :class:`b14d.publisher.Publisher` limits only the
topics listed in ``[zmq]`` rates (``ZmqSection.rates_hz``), and ``sample`` is not one of them
(:func:`check_sample_unlimited` verifies it at start-up).

The behaviour runs under :class:`WithObservationHook`, so the standalone collector can attach a visual
sonar rendered on demand at snapshot time instead of at a frame rate.
"""

from __future__ import annotations

import errno
import logging
import math
import time
from collections import Counter
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

from b14d.dataset import DatasetError, DatasetWriter, Sample
from behaviors.base import Behavior as BehaviorsBehavior
from behaviors.base import BehaviorOutput
from behaviors.wander_collect import Discarded, LabelledSnapshot, RunCompleted
from drivers.types import Observation

if TYPE_CHECKING:
    from b14d.rpc import Request
    from b14d.runtime import Daemon
    from behaviors.wander_collect import WanderCollect, WanderCollectParams

__all__ = [
    "SAMPLE_TOPIC",
    "STATUS_TOPIC",
    "CollectionSink",
    "WithObservationHook",
    "check_sample_unlimited",
    "install",
    "new_session_id",
    "sample_from_snapshot",
    "sample_payload",
]

log = logging.getLogger(__name__)

SAMPLE_TOPIC = "sample"
STATUS_TOPIC = "collection"  # the sink's status() after every run, write error and resume

Publish = Callable[[str, Mapping[str, Any], "float | None"], None]


def new_session_id() -> int:
    """A session number for run keys, unique across daemon starts: milliseconds since the Unix epoch."""
    return time.time_ns() // 1_000_000


def sample_from_snapshot(snap: LabelledSnapshot) -> Sample:
    """The dataset row of one labelled snapshot (ring-ordered sonar -> S1..S16; no visual sonar -> NaN)."""
    return Sample.from_ring(
        t_s=snap.t_s, x_m=snap.x_m, y_m=snap.y_m, theta_rad=snap.theta_rad,
        sonar_ring_m=snap.sonar_ring_m, vsonar=snap.vsonar_heights,
        ir=snap.ir, d_raw_m=snap.d_raw_m, d_m=snap.d_m,
    )


def _float_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def sample_payload(sample: Sample, *, run_id: str, index: int, run_size: int) -> dict[str, Any]:
    """The ``sample`` topic payload (wire contract; ``v``/``seq``/``stamp_s`` are added by the publisher).

    Keys: the dataset columns ``t_s, x_m, y_m, theta_rad`` (floats), ``S`` (16 floats, S1..S16, metres; a
    missing reading is nil), ``V`` (8 floats in [0, 1], V1..V8, or nil when the snapshot had no visual sonar),
    ``ir`` (1..8 or nil), ``d_raw_m, d_m`` (floats); plus ``run_id`` (str, unique across daemon sessions),
    ``index`` (0-based position in the run) and ``run_size`` (samples in that run, so a collector knows when
    it has the whole run). :func:`sample_from_payload` is the inverse.
    """
    vs = sample.vsonar
    visual: list[float] | None = None
    if not all(math.isnan(v) for v in vs):
        visual = [float(v) for v in vs]  # a partially missing visual sonar keeps NaN cells (msgpack float)
    return {
        "t_s": sample.t_s,
        "x_m": sample.x_m,
        "y_m": sample.y_m,
        "theta_rad": sample.theta_rad,
        "S": [_float_or_none(v) for v in sample.sonar_m],
        "V": visual,
        "ir": sample.ir,
        "d_raw_m": sample.d_raw_m,
        "d_m": sample.d_m,
        "run_id": run_id,
        "index": int(index),
        "run_size": int(run_size),
    }


def sample_from_payload(body: Mapping[str, Any]) -> tuple[str, int, int, Sample]:
    """``(run_id, index, run_size, sample)`` from a ``sample`` payload; :class:`DatasetError` if malformed."""
    try:
        run_id = body["run_id"]
        index = body["index"]
        run_size = body.get("run_size", 0)
        if not isinstance(run_id, str) or not isinstance(index, int) or not isinstance(run_size, int):
            raise DatasetError(f"sample payload: run_id must be a string and index/run_size integers, got "
                               f"{run_id!r}, {index!r}, {run_size!r}")
        sonar = [math.nan if v is None else v for v in body["S"]]
        visual = [math.nan] * 8 if body["V"] is None else body["V"]
        sample = Sample(body["t_s"], body["x_m"], body["y_m"], body["theta_rad"], tuple(sonar), tuple(visual),
                        body["ir"], body["d_raw_m"], body["d_m"])
    except KeyError as exc:
        raise DatasetError(f"sample payload lacks {exc.args[0]!r}") from None
    except TypeError as exc:
        raise DatasetError(f"sample payload has a mistyped field: {exc}") from None
    return run_id, index, run_size, sample


def check_sample_unlimited(rates_hz: Mapping[str, float]) -> None:
    """Raise ``ValueError`` if a publisher rate table would rate-limit (and so conflate) ``sample``."""
    rate = rates_hz.get(SAMPLE_TOPIC, 0.0)
    if rate and rate > 0:
        raise ValueError(f"topic {SAMPLE_TOPIC!r} must not be rate-limited (got {rate} Hz): samples would be "
                         "conflated and lost")


def _describe_write_error(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.errno == errno.ENOSPC:
        return "disk full (ENOSPC)"
    if isinstance(exc, OSError):
        return f"{exc.strerror or exc} (errno {exc.errno})"
    return str(exc)


class CollectionSink:
    """Event sink turning completed runs into durable dataset rows and ``sample`` messages (module docstring).

    ``writer``: the dataset file (``None``: publish only). ``publish``: ``Daemon.publish`` or any
    ``(topic, payload, stamp_s)`` callable (``None``: no publishing). ``on_pause``: called once when a write
    fails (the daemon wiring stops the robot). ``limit``: stop writing after this many new rows in total (the
    rest of the run that reaches it is dropped and counted as ``over_limit``); ``on_limit`` is then called once.
    """

    def __init__(
        self,
        writer: DatasetWriter | None,
        publish: Publish | None = None,
        *,
        on_pause: Callable[[str], None] | None = None,
        limit: int | None = None,
        on_limit: Callable[[], None] | None = None,
    ) -> None:
        self.writer = writer
        self._publish = publish
        self._on_pause = on_pause
        self._on_limit = on_limit
        self.limit = limit
        self.samples = 0            # samples of completed runs handed to the sink
        self.runs = 0               # completed runs handed to the sink
        self.rows_written = 0       # new rows appended to the file
        self.duplicates = 0         # rows the writer skipped as already present
        self.published = 0          # sample messages handed to the publisher
        # Discards by reason: the sink's own (write_error, paused, over_limit) plus the behaviour's, either
        # counted from Discarded events or, when ``behavior_discards`` is given (install() passes the
        # behaviour's own counter, which also has the per-turn "blocked"), taken from it.
        self.own_discards: Counter[str] = Counter()
        self.event_discards: Counter[str] = Counter()
        self.behavior_discards: Mapping[str, int] | None = None
        self.last_error: str | None = None
        self.paused = False
        self.limit_reached = False

    # ------------------------------------------------------------------ the sink

    def __call__(self, event: object) -> None:
        if isinstance(event, RunCompleted):
            self._run(event)
        elif isinstance(event, Discarded):
            self.event_discards[event.reason] += 1

    @property
    def discards(self) -> Counter[str]:
        """Every discard by reason (see ``__init__``)."""
        out = Counter(self.own_discards)
        out.update(self.event_discards if self.behavior_discards is None else self.behavior_discards)
        return out

    def _run(self, event: RunCompleted) -> None:
        if self.paused:
            self.own_discards["paused"] += 1
            return
        if self.limit_reached:
            self.own_discards["over_limit"] += 1
            return
        samples = [sample_from_snapshot(s) for s in event.samples]
        indices = [s.index for s in event.samples]
        self.runs += 1
        self.samples += len(samples)
        if self.limit is not None:
            room = max(0, self.limit - self.rows_written)
            if len(samples) > room:
                self.own_discards["over_limit"] += 1  # the run is truncated: counted once, as a run
                samples, indices = samples[:room], indices[:room]
        if self.writer is not None:
            try:
                before = self.writer.duplicates_skipped
                written = self.writer.append_run(samples)
            except (OSError, DatasetError) as exc:
                self._pause(event.run_key, exc)
                return
            self.rows_written += written
            self.duplicates += self.writer.duplicates_skipped - before
        else:
            self.rows_written += len(samples)
        if self._publish is not None:
            for sample, index in zip(samples, indices, strict=True):
                payload = sample_payload(sample, run_id=event.run_key, index=index, run_size=len(event.samples))
                self._publish(SAMPLE_TOPIC, payload, sample.t_s)
                self.published += 1
        if self.limit is not None and self.rows_written >= self.limit and not self.limit_reached:
            self.limit_reached = True
            if self._on_limit is not None:
                self._on_limit()
        self._publish_status()

    def _publish_status(self) -> None:
        if self._publish is not None:
            self._publish(STATUS_TOPIC, self.status(), None)

    def _pause(self, run_key: str, exc: BaseException) -> None:
        where = self.writer.path if self.writer is not None else "<no file>"
        reason = _describe_write_error(exc)
        self.last_error = f"{where}: cannot append run {run_key}: {reason}"
        self.own_discards["write_error"] += 1
        self.paused = True
        log.error("collection paused: %s (the run is lost; the daemon keeps running; fix the problem and resume)",
                  self.last_error)
        if self._on_pause is not None:
            self._on_pause(self.last_error)
        self._publish_status()

    def resume(self) -> None:
        """Clear a write error and accept runs again (the operator freed space / fixed the file)."""
        if self.paused:
            log.info("collection resumed after: %s", self.last_error)
            self.paused = False
            self._publish_status()

    # ------------------------------------------------------------------ reporting

    @property
    def state(self) -> str:
        """``collecting``, ``paused`` (after a write error) or ``done`` (limit reached)."""
        if self.paused:
            return "paused"
        return "done" if self.limit_reached else "collecting"

    def status(self) -> dict[str, Any]:
        """Counters for ``status``: plain ints/strings (msgpack-ready)."""
        return {
            "state": self.state,
            "file": str(self.writer.path) if self.writer is not None else None,
            "samples": self.samples,
            "runs": self.runs,
            "rows_written": self.rows_written,
            "duplicates": self.duplicates,
            "published": self.published,
            "discards": {str(k): int(v) for k, v in sorted(self.discards.items())},
            "last_error": self.last_error,
        }


class WithObservationHook:
    """Runs a behaviour on observations passed through ``obs_hook`` first (e.g. to attach a visual sonar
    rendered on demand at snapshot time), under the behaviour's own name."""

    def __init__(self, behavior: BehaviorsBehavior,
                 obs_hook: Callable[[Observation], Observation] | None = None) -> None:
        self.behavior = behavior
        self.name = behavior.name
        self._obs_hook = obs_hook

    def reset(self) -> None:
        self.behavior.reset()

    def step(self, observation: Observation) -> BehaviorOutput:
        if self._obs_hook is not None:
            observation = self._obs_hook(observation)
        return self.behavior.step(observation)


def install(
    daemon: Daemon,
    writer: DatasetWriter | None,
    params: WanderCollectParams | None = None,
    *,
    obs_hook: Callable[[Observation], Observation] | None = None,
    limit: int | None = None,
    on_limit: Callable[[], None] | None = None,
) -> tuple[CollectionSink, WanderCollect]:
    """Wire collection into ``daemon`` (before ``run``): the ``wander_collect`` behaviour (with a fresh
    :func:`new_session_id` unless ``params.session`` is set), the sink publishing on ``daemon.publish``, a write
    error switching the robot to ``idle``, and the RPC command ``collection`` (``status()`` of the sink;
    ``{"cmd": "collection", "resume": true}`` clears a write error). Raises ``ValueError`` if the daemon's
    ``[zmq]`` rates would rate-limit ``sample``.
    """
    import dataclasses

    from b14d.rpc import CommandError
    from behaviors.wander_collect import WanderCollect, WanderCollectParams

    check_sample_unlimited(daemon.config.zmq.rates_hz())
    p = params if params is not None else WanderCollectParams()
    if p.session == 0:
        p = dataclasses.replace(p, session=new_session_id())
    wander = WanderCollect(p)

    def pause(_reason: str) -> None:
        if daemon.active_behavior == wander.name:
            daemon.switch_behavior("idle")

    sink = CollectionSink(writer, daemon.publish, on_pause=pause, limit=limit, on_limit=on_limit)
    sink.behavior_discards = wander.discards
    daemon.add_behavior(WithObservationHook(wander, obs_hook))
    daemon.add_event_sink(sink)

    def command(req: Request) -> dict[str, Any]:
        if "resume" in req.args:
            if not isinstance(req.args["resume"], bool):
                raise CommandError("collection: 'resume' must be true or false")
            if req.args["resume"]:
                sink.resume()
        return sink.status()

    daemon.add_status_provider("collection", sink.status)
    daemon.registry.register("collection", command, args=("resume",),
                             help="collection counters (samples, runs, discards by reason, last write error); "
                                  "resume=true clears a write error")
    return sink, wander
