"""``b14d collect``: self-supervised data collection into the dataset CSV (paper 000 section 2). Two forms:

Remote (another machine, a running daemon)::

    b14d collect --connect tcp://ROBOT:5555 --out FILE.csv [--samples N]

subscribes to the daemon's ``sample`` topic and appends the samples to FILE.csv, one durable write per run
(a run is written when all its ``run_size`` samples arrived, when another run starts, or after a second of
silence; every sample carries its own label, so an incomplete run is still valid data). It survives daemon
restarts (ZeroMQ reconnects by itself; samples already received are skipped on their ``run_id`` + ``index``,
and rows already in the file on their exact text) and collector restarts (row-text dedup). It runs until
SIGINT/SIGTERM (exit 0) or until ``--samples N`` new rows were written (exit 0), printing progress on stderr.

Standalone (no robot: the simulator, in this process)::

    b14d collect --samples N --out FILE.csv [--world W] [--speed X] [--seed S] [--camera URL]

starts a daemon on ``sim://W?speed=X&seed=S`` (``--speed max``, the default, is lock-step: as fast as the host
allows) with the ``wander_collect`` behaviour (turning at 1.5 rad/s: see ``STANDALONE_BASE``), ZeroMQ sockets on
``ipc://`` endpoints in a temporary directory, and visual sonar from the simulated camera (``--camera sim://...``;
``--camera ''`` = sonar only). The camera renders *on demand*, only when the behaviour takes a snapshot (the
simulator knows the true pose at that instant), instead of at a frame rate: the same images, a fraction of the
work. A progress bar on stderr shows samples, runs, samples/min and the ETA. It stops when N *new* rows have been
appended (the run that crosses N is truncated to exactly N; rows already in the file, e.g. regenerated after a
restart with the same seed, do not count), writes the summary next to the CSV (``NAME_summary.json``,
``NAME_distances.png``, ``NAME_impact_angles.png``, ``NAME_impact_angles_sectors.png``: samples, runs, discards by
reason, figure 3 histograms of the whole file) and exits 0. Ctrl-C (or SIGTERM) stops the robot, keeps every
completed run (the run in flight is lost), writes the summary and exits 130.

Running the standalone form again on the same file appends (resume). With neither ``--connect`` nor
``--samples`` it is a usage error (exit 2).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import logging
import math
import signal
import sys
import tempfile
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

from b14d.collection import SAMPLE_TOPIC, CollectionSink, install, sample_from_payload
from b14d.dataset import DatasetError, DatasetWriter, Sample
from behaviors.wander_collect import WanderCollectParams
from drivers.types import Observation, VisualSonar

log = logging.getLogger(__name__)

EXIT_INTERRUPTED = 130
# The standalone simulator's collection profile (measured, benchmarks/bench_collect.py: ~1.4x faster than the
# daemon defaults, labels unchanged within their noise, tests/test_collect.py): turns at 1.5 rad/s instead of
# the conservative 1.0 of [base] (the turns are half of the collection time; 2.0 gains nothing more: the
# approach to the heading dominates), axis commands resent every 0.2 s (the simulated firmware's failsafe is
# 0.5 s; changes are still sent at once).
STANDALONE_TURN_RADPS = 1.5
STANDALONE_BASE: dict[str, Any] = {"max_w_radps": 1.5, "accel_radps2": 3.0, "command_period_s": 0.2}
STANDALONE_SIM_OPTIONS = ""  # "&latency=0.05" gains ~7% more but detects walls ~3 cm late (biased labels)
DEFAULT_CAMERA = "sim://"
RUN_IDLE_FLUSH_S = 1.0  # remote: a run with no new sample for this long (wall) is written as it is


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("collect", help="collect a labelled dataset (remote daemon or standalone simulator)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--connect", metavar="ENDPOINT", default=None,
                   help="remote form: the daemon's telemetry PUB endpoint, e.g. tcp://ROBOT:5555")
    p.add_argument("--out", metavar="FILE.csv", required=True, help="dataset CSV to create or append to")
    p.add_argument("--samples", metavar="N", type=_positive_int, default=None,
                   help="stop after N new rows (required for the standalone form)")
    g = p.add_argument_group("standalone simulator")
    g.add_argument("--world", metavar="W", default=None, help="built-in world or TOML path (default bu-lab)")
    g.add_argument("--speed", metavar="X", default=None,
                   help="real-time factor, or 'max' for lock-step as fast as possible (default max)")
    g.add_argument("--seed", metavar="S", type=int, default=None, help="seed of the simulator and the behaviour")
    g.add_argument("--camera", metavar="URL", default=None,
                   help=f"simulated camera for visual sonar (default {DEFAULT_CAMERA}; '' = no visual sonar)")
    p.set_defaults(func=run)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def _usage_error(message: str) -> int:
    print(f"b14d collect: error: {message}\n"
          "usage: b14d collect --connect tcp://ROBOT:5555 --out FILE.csv [--samples N]\n"
          "   or: b14d collect --samples N --out FILE.csv [--world W] [--speed X] [--seed S] [--camera URL]",
          file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    standalone_opts = [f"--{n}" for n in ("world", "speed", "seed", "camera") if getattr(args, n) is not None]
    if args.connect is not None:
        if standalone_opts:
            return _usage_error(f"{', '.join(standalone_opts)} only apply to the standalone form (without --connect)")
        return _run_remote(args)
    if args.samples is None:
        return _usage_error("give --connect ENDPOINT (remote daemon) or --samples N (standalone simulator)")
    return _run_standalone(args)


# ---------------------------------------------------------------------------------------------- progress


class Progress:
    """A one-line progress display on ``stream`` (redrawn in place on a terminal, a line every 10 s otherwise)."""

    def __init__(self, total: int | None, stream: IO[str] | None = None, *, min_interval_s: float = 0.25) -> None:
        self.total = total
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.min_interval_s = min_interval_s if self.tty else 10.0
        self.start_wall_s = time.monotonic()
        self._last_s = -math.inf
        self._drawn = False

    def line(self, samples: int, runs: int, extra: str = "") -> str:
        elapsed = max(1e-9, time.monotonic() - self.start_wall_s)
        rate_min = samples / elapsed * 60
        parts = []
        if self.total:
            frac = min(1.0, samples / self.total)
            width = 24
            filled = int(frac * width)
            parts.append(f"[{'#' * filled}{'.' * (width - filled)}] {samples}/{self.total} samples")
        else:
            parts.append(f"{samples} samples")
        parts.append(f"{runs} runs")
        parts.append(f"{rate_min:.0f}/min")
        if self.total and samples > 0:
            eta = max(0.0, (self.total - samples) / (samples / elapsed))
            parts.append(f"ETA {_duration(eta)}")
        if extra:
            parts.append(extra)
        return "  ".join(parts)

    def update(self, samples: int, runs: int, extra: str = "", *, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last_s < self.min_interval_s:
            return
        self._last_s = now
        text = self.line(samples, runs, extra)
        if self.tty:
            self.stream.write("\r\x1b[K" + text)
            self._drawn = True
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def finish(self) -> None:
        if self.tty and self._drawn:
            self.stream.write("\n")
            self.stream.flush()


def _duration(seconds: float) -> str:
    s = round(seconds)
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    return f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s"


# ---------------------------------------------------------------------------------------------- standalone


class _OnDemandVisualSonar(VisualSonar):
    """A :class:`VisualSonar` whose image is rendered and analysed the first time its values are read.

    The behaviour reads ``heights`` only for a snapshot, so the simulated camera renders once per sample
    instead of at a frame rate. ``stamp_s`` is the observation time; the render uses the true pose at the
    moment of reading, which is that same control step.
    """

    def __init__(self, stamp_s: float, compute: Callable[[float], VisualSonar]) -> None:
        object.__setattr__(self, "stamp_s", stamp_s)
        object.__setattr__(self, "_compute", compute)
        object.__setattr__(self, "_value", None)

    def _get(self) -> VisualSonar:
        value: VisualSonar | None = self.__dict__["_value"]
        if value is None:
            value = self.__dict__["_compute"](self.stamp_s)
            object.__setattr__(self, "_value", value)
        return value

    @property  # type: ignore[misc]
    def heights(self) -> Any:
        return self._get().heights

    @property  # type: ignore[misc]
    def ranges_m(self) -> Any:
        return self._get().ranges_m


class SimVisualSonar:
    """Observation hook: attaches an on-demand visual sonar rendered by the simulated camera ``url``."""

    def __init__(self, url: str, transport: Any, clock: Any) -> None:
        from drivers.camera import open_camera
        from drivers.sim.camera import SimCamera
        from drivers.vsonar import VisualSonarParams

        camera = open_camera(url, clock=clock, world=transport.world, pose_fn=transport.robot.true_pose)
        if not isinstance(camera, SimCamera):
            raise DatasetError(f"--camera must be a simulated camera (sim://...), got {url!r}")
        camera.start()
        self.camera = camera
        self.params = VisualSonarParams()
        self.renders = 0

    def _compute(self, stamp_s: float) -> VisualSonar:
        from drivers.vsonar import extract

        self.renders += 1
        return extract(self.camera.capture(), self.params, stamp_s=stamp_s)

    def __call__(self, obs: Observation) -> Observation:
        return dataclasses.replace(obs, vsonar=_OnDemandVisualSonar(obs.stamp_s, self._compute))

    def close(self) -> None:
        self.camera.close()


@dataclasses.dataclass
class StandaloneResult:
    sink: CollectionSink
    runs: int
    interrupted: bool
    elapsed_s: float
    renders: int


def standalone_url(world: str, speed: str, seed: int) -> str:
    return f"sim://{world}?speed={speed}&seed={seed}{STANDALONE_SIM_OPTIONS}"


def _standalone_config(url: str, tmp: str, base: Mapping[str, Any] | None = None) -> Any:
    from b14d.config import parse_config

    # Rate limits off: nobody subscribes here, and the rate-limited path of the Publisher spins without
    # advancing lock-step time (its wall timeout is 0 under the LockstepClock).
    return parse_config({
        "base": {"url": url, **(base or {})},
        "zmq": {"pub": f"ipc://{tmp}/pub", "rpc": f"ipc://{tmp}/rpc", "odom_hz": 0, "sonar_hz": 0, "ir_hz": 0,
                "bump_hz": 0, "vsonar_hz": 0},
        "behavior": {"initial": "wander_collect"},
    })


async def collect_standalone(
    out: Path,
    samples: int,
    *,
    world: str = "bu-lab",
    speed: str = "max",
    seed: int = 0,
    camera: str = DEFAULT_CAMERA,
    progress: Progress | None = None,
    observer: Callable[[Any, object], None] | None = None,
    install_signals: bool = True,
    params: WanderCollectParams | None = None,
    base: Mapping[str, Any] | None = None,
    sim_options: str | None = None,
) -> StandaloneResult:
    """Collect ``samples`` new rows into ``out`` with an in-process simulated robot (see the module docstring).

    Must run on the loop matching the clock (``drivers.sim.lockstep.run`` for ``speed="max"``). ``observer``
    (tests) is called as ``observer(daemon, value)`` for every driver value, with the daemon (ground truth:
    ``daemon.transport.robot``). ``params`` replaces the behaviour's parameters (its seed is used as given),
    ``base`` overrides ``[base]`` settings (default :data:`STANDALONE_BASE`), ``sim_options`` replaces the
    extra ``sim://`` URL options (default :data:`STANDALONE_SIM_OPTIONS`).
    """
    from b14d.runtime import Daemon
    from drivers.transport import clock_for_url, open_transport

    url = f"sim://{world}?speed={speed}&seed={seed}{STANDALONE_SIM_OPTIONS if sim_options is None else sim_options}"
    clock = clock_for_url(url)
    interrupted = False
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="b14d-collect-") as tmp, DatasetWriter(out) as writer:
        transport = open_transport(url, clock=clock)
        daemon = Daemon(_standalone_config(url, tmp, STANDALONE_BASE if base is None else base), clock=clock,
                        transport=transport)
        hook = SimVisualSonar(camera, transport, clock) if camera else None
        wparams = params if params is not None else WanderCollectParams(seed=seed, turn_radps=STANDALONE_TURN_RADPS)
        sink, wander = install(daemon, writer, wparams, obs_hook=hook, limit=samples,
                               on_limit=daemon.request_stop)
        if observer is not None:
            daemon.add_observer(lambda value: observer(daemon, value))

        if progress is not None:
            bar = progress

            async def show() -> None:
                while True:
                    bar.update(sink.rows_written, sink.runs, _discard_text(sink))
                    await clock.sleep(1.0 if math.isinf(clock.speed) else 0.25 * clock.speed)

            daemon.add_task("progress", show)

        def on_signal() -> None:
            nonlocal interrupted
            interrupted = True
            daemon.request_stop()

        loop = asyncio.get_running_loop()
        sigs = (signal.SIGINT, signal.SIGTERM) if install_signals else ()
        for sig in sigs:
            loop.add_signal_handler(sig, on_signal)
        try:
            await daemon.run()
        finally:
            for sig in sigs:
                loop.remove_signal_handler(sig)
            if hook is not None:
                hook.close()
        if progress is not None:
            progress.update(sink.rows_written, sink.runs, _discard_text(sink), force=True)
            progress.finish()
    return StandaloneResult(sink, wander.runs_completed, interrupted, time.monotonic() - t0,
                            hook.renders if hook is not None else 0)


def _discard_text(sink: CollectionSink) -> str:
    d = sink.discards
    return f"discarded {sum(d.values())}" if d else ""


def _run_standalone(args: argparse.Namespace) -> int:
    from b14d.evaluation.summary import CollectionSummary, write_summary
    from drivers.sim import lockstep

    world = args.world or "bu-lab"
    speed = args.speed or "max"
    if speed != "max":
        try:
            if not float(speed) > 0:
                raise ValueError
        except ValueError:
            return _usage_error(f"--speed must be a positive number or 'max', got {speed!r}")
    seed = 0 if args.seed is None else args.seed
    camera = DEFAULT_CAMERA if args.camera is None else args.camera
    out = Path(args.out)
    progress = Progress(args.samples)
    coro = collect_standalone(out, args.samples, world=world, speed=speed, seed=seed, camera=camera,
                              progress=progress)
    try:
        result = lockstep.run(coro) if speed == "max" else asyncio.run(coro)
    except (DatasetError, OSError) as exc:
        print(f"b14d collect: cannot collect into {out}: {exc}", file=sys.stderr)
        return 1
    except BaseExceptionGroup as exc:
        from drivers.errors import DriverError

        leaves = list(_leaves(exc))
        if not all(isinstance(leaf, DriverError) for leaf in leaves):
            raise
        for leaf in leaves:
            print(f"b14d collect: fatal: {type(leaf).__name__}: {leaf}", file=sys.stderr)
        return 1
    sink = result.sink
    summary = CollectionSummary(samples=sink.rows_written, runs=result.runs, discards=dict(sink.discards),
                                elapsed_s=result.elapsed_s)
    paths = write_summary(out, summary)
    print(summary.format())
    if sink.duplicates:
        print(f"already in the file (skipped): {sink.duplicates}")
    if sink.last_error:
        print(f"write error: {sink.last_error}", file=sys.stderr)
    print(f"dataset: {out} ({sink.writer.rows_in_file if sink.writer is not None else '?'} rows)")
    print("summary: " + ", ".join(str(p) for p in paths.values()))
    if result.interrupted:
        print("interrupted: completed runs kept", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 1 if sink.last_error else 0


def _leaves(exc: BaseException) -> list[BaseException]:
    if isinstance(exc, BaseExceptionGroup):
        return [leaf for sub in exc.exceptions for leaf in _leaves(sub)]
    return [exc]


# ---------------------------------------------------------------------------------------------- remote


@dataclasses.dataclass
class RemoteStats:
    received: int = 0          # sample messages received (duplicates included)
    duplicates: int = 0        # skipped: (run_id, index) already seen, or row already in the file
    rows_written: int = 0
    runs_written: int = 0      # durable appends (one per run, or per part of a run)
    bad: int = 0               # malformed messages (logged)


class RemoteCollector:
    """The remote form's state: buffers samples per run, appends whole runs durably, deduplicates.

    Sans-socket so it is testable: feed decoded ``sample`` payloads to :meth:`add`, call :meth:`flush_due`
    periodically and :meth:`flush_all` at the end.
    """

    def __init__(self, writer: DatasetWriter, *, idle_flush_s: float = RUN_IDLE_FLUSH_S) -> None:
        self.writer = writer
        self.idle_flush_s = idle_flush_s
        self.stats = RemoteStats()
        self._seen: set[tuple[str, int]] = set()
        self._runs: dict[str, tuple[int, dict[int, Sample], float]] = {}  # run_id -> (size, samples, last wall s)

    def add(self, body: dict[str, Any], now_s: float) -> None:
        self.stats.received += 1
        try:
            run_id, index, run_size, sample = sample_from_payload(body)
        except DatasetError as exc:
            self.stats.bad += 1
            log.warning("ignoring a malformed sample message: %s", exc)
            return
        key = (run_id, index)
        if key in self._seen:
            self.stats.duplicates += 1
            return
        self._seen.add(key)
        # Another run starting means the earlier ones are over (their remaining samples were lost).
        for other in [r for r in self._runs if r != run_id]:
            self._write(other)
        size, samples, _ = self._runs.get(run_id, (run_size, {}, now_s))
        samples[index] = sample
        self._runs[run_id] = (size, samples, now_s)
        if size and len(samples) >= size:
            self._write(run_id)

    def flush_due(self, now_s: float) -> None:
        for run_id in [r for r, (_, _, last) in self._runs.items() if now_s - last >= self.idle_flush_s]:
            self._write(run_id)

    def flush_all(self) -> None:
        for run_id in list(self._runs):
            self._write(run_id)

    @property
    def pending(self) -> int:
        return sum(len(s) for _, s, _ in self._runs.values())

    def _write(self, run_id: str) -> None:
        _, samples, _ = self._runs.pop(run_id)
        rows = [samples[i] for i in sorted(samples)]
        before = self.writer.duplicates_skipped
        written = self.writer.append_run(rows)
        self.stats.duplicates += self.writer.duplicates_skipped - before
        self.stats.rows_written += written
        if written:
            self.stats.runs_written += 1


async def collect_remote(
    endpoint: str,
    out: Path,
    *,
    samples: int | None = None,
    stop: asyncio.Event | None = None,
    progress: Progress | None = None,
    poll_s: float = 0.2,
) -> RemoteStats:
    """Subscribe to ``sample`` at ``endpoint`` and append to ``out`` until ``stop`` is set or ``samples`` new rows
    were written (see the module docstring). Write errors (``OSError``, ``DatasetError``) propagate."""
    import zmq
    import zmq.asyncio

    from b14d.wire import WireError, decode, topic_prefix

    stop = stop if stop is not None else asyncio.Event()
    ctx = zmq.asyncio.Context()
    sock = ctx.socket(zmq.SUB)
    try:
        sock.setsockopt(zmq.LINGER, 0)
        sock.setsockopt(zmq.RCVHWM, 100_000)  # a burst of runs must not be dropped on our side
        sock.setsockopt(zmq.SUBSCRIBE, topic_prefix(SAMPLE_TOPIC))
        sock.connect(endpoint)
        with DatasetWriter(out) as writer:
            coll = RemoteCollector(writer)
            while not stop.is_set():
                if samples is not None and coll.stats.rows_written >= samples:
                    break
                ready = await sock.poll(int(poll_s * 1000))
                while ready:  # drain what is queued, then flush
                    frame = await sock.recv()
                    try:
                        msg = decode(frame)
                    except WireError as exc:
                        coll.stats.bad += 1
                        log.warning("ignoring a malformed frame: %s", exc)
                    else:
                        if msg.topic == SAMPLE_TOPIC:
                            coll.add(msg.body, time.monotonic())
                    ready = await sock.poll(0)
                coll.flush_due(time.monotonic())
                if progress is not None:
                    st = coll.stats
                    progress.update(st.rows_written, st.runs_written,
                                    f"received {st.received}, duplicates {st.duplicates}")
            coll.flush_all()
            if progress is not None:
                st = coll.stats
                progress.update(st.rows_written, st.runs_written,
                                f"received {st.received}, duplicates {st.duplicates}", force=True)
                progress.finish()
            return coll.stats
    finally:
        sock.close(linger=0)
        ctx.term()


def _run_remote(args: argparse.Namespace) -> int:
    async def main() -> RemoteStats:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        try:
            return await collect_remote(args.connect, Path(args.out), samples=args.samples, stop=stop,
                                        progress=Progress(args.samples))
        finally:
            for sig in (signal.SIGINT, signal.SIGTERM):
                with contextlib.suppress(ValueError, RuntimeError):
                    loop.remove_signal_handler(sig)

    import zmq

    try:
        stats = asyncio.run(main())
    except (DatasetError, OSError) as exc:
        print(f"b14d collect: cannot write {args.out}: {exc}", file=sys.stderr)
        return 1
    except zmq.ZMQError as exc:
        print(f"b14d collect: cannot connect to {args.connect}: {exc}", file=sys.stderr)
        return 1
    print(f"written: {stats.rows_written} rows in {stats.runs_written} appends to {args.out}; "
          f"received {stats.received}, duplicates skipped {stats.duplicates}, malformed {stats.bad}")
    return 0
