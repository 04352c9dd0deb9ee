"""Self-supervised collection end to end: the sample payload, the event sink, the file's crash safety, the remote
collector's dedup across a daemon restart, and labels against the simulator's ground truth (in-process and pty)."""

from __future__ import annotations

import asyncio
import errno
import math
import signal
import subprocess
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zmq
import zmq.asyncio

from b14d.collection import (
    CollectionSink,
    check_sample_unlimited,
    install,
    sample_from_payload,
    sample_from_snapshot,
    sample_payload,
)
from b14d.commands.collect import RemoteCollector, collect_remote, collect_standalone
from b14d.config import parse_config
from b14d.dataset import COLUMNS, DatasetWriter, Sample, read_dataset, validate
from b14d.publisher import Publisher
from b14d.runtime import Daemon
from b14d.wire import decode, encode, topic_prefix
from behaviors.wander_collect import Discarded, LabelledSnapshot, RunCompleted, WanderCollectParams
from drivers.clock import ScaledClock
from drivers.geometry import ring_bearings_rad
from drivers.types import Odometry

REPO = Path(__file__).resolve().parent.parent
B14D = [sys.executable, "-m", "b14d.cli"]


def snapshot(run_key: str, index: int, *, d: float = 1.0, vsonar: bool = True, ir: int = 4) -> LabelledSnapshot:
    ring = tuple(0.5 + 0.1 * k + 0.001 * index for k in range(16))
    vs = tuple(0.1 * k for k in range(8)) if vsonar else None
    return LabelledSnapshot(run_key=run_key, index=index, t_s=10.0 + index, x_m=0.2 * index, y_m=-0.1,
                            theta_rad=0.3, sonar_ring_m=ring, vsonar_heights=vs, ir=ir, d_raw_m=d - 0.2 * index,
                            d_m=d - 0.2 * index + 0.02)


def run_event(run_key: str, n: int, **kw: Any) -> RunCompleted:
    return RunCompleted(run_key, tuple(snapshot(run_key, i, **kw) for i in range(n)), ir=4, travel_m=0.2 * n)


class FakePublisher:
    def __init__(self) -> None:
        self.messages: list[tuple[str, dict[str, Any], float | None]] = []

    def __call__(self, topic: str, payload: Any, stamp_s: float | None = None) -> None:
        self.messages.append((topic, dict(payload), stamp_s))


# ---------------------------------------------------------------------------------------- payload + sink


def test_sample_payload_has_the_dataset_columns_in_dataset_order_and_round_trips() -> None:
    snap = snapshot("1700000000000-3", 2)
    sample = sample_from_snapshot(snap)
    # Ring index 0 is 11.25 deg left = S4, ring 15 is 11.25 deg right = S5 (drivers.geometry).
    bearings = np.degrees(ring_bearings_rad())
    assert math.isclose(bearings[0], 11.25) and math.isclose(bearings[15], -11.25)
    assert sample.sonar_m[3] == snap.sonar_ring_m[0] and sample.sonar_m[4] == snap.sonar_ring_m[15]
    payload = sample_payload(sample, run_id=snap.run_key, index=snap.index, run_size=5)
    assert set(payload) == {"t_s", "x_m", "y_m", "theta_rad", "S", "V", "ir", "d_raw_m", "d_m", "run_id", "index",
                            "run_size"}
    assert payload["S"] == list(sample.sonar_m) and len(payload["S"]) == 16
    assert payload["V"] == list(snap.vsonar_heights or ()) and payload["ir"] == 4
    assert (payload["run_id"], payload["index"], payload["run_size"]) == ("1700000000000-3", 2, 5)
    # Through the wire format and back: the very same dataset row.
    msg = decode(encode("sample", payload, seq=7, stamp_s=sample.t_s))
    run_id, index, size, back = sample_from_payload(msg.body)
    assert (run_id, index, size) == ("1700000000000-3", 2, 5)
    assert back.to_row() == sample.to_row()
    # Without visual sonar: V is nil on the wire and empty cells in the row.
    bare = sample_from_snapshot(snapshot("1-1", 0, vsonar=False))
    bare_payload = sample_payload(bare, run_id="1-1", index=0, run_size=1)
    assert bare_payload["V"] is None
    assert sample_from_payload(decode(encode("sample", bare_payload, seq=0, stamp_s=0.0)).body)[3].to_row() == \
        bare.to_row()
    assert bare.to_row().split(",")[COLUMNS.index("V1"):COLUMNS.index("V8") + 1] == [""] * 8


def test_sink_appends_each_run_durably_publishes_every_sample_and_counts(tmp_path: Path) -> None:
    pub = FakePublisher()
    path = tmp_path / "d.csv"
    with DatasetWriter(path) as writer:
        sink = CollectionSink(writer, pub)
        sink(run_event("5-1", 3))
        sink(Discarded("5-2", "bump", 2))
        sink(Discarded("5-3", "short", 0))
        sink(run_event("5-4", 2, d=2.0, ir=6))
        assert len(read_dataset(path)) == 5  # on disk after each run, before closing
        sink(run_event("5-1", 3))  # the same run again: nothing new in the file
    status_msgs = [m[1] for m in pub.messages if m[0] == "collection"]
    assert [m["rows_written"] for m in status_msgs] == [3, 5, 5]  # status after every run
    pub.messages = [m for m in pub.messages if m[0] != "collection"]
    assert [(m[0], m[1]["run_id"], m[1]["index"]) for m in pub.messages[:5]] == [
        ("sample", "5-1", 0), ("sample", "5-1", 1), ("sample", "5-1", 2), ("sample", "5-4", 0), ("sample", "5-4", 1)]
    assert all(m[1]["run_size"] == (3 if m[1]["run_id"] == "5-1" else 2) for m in pub.messages)
    assert pub.messages[0][2] == 10.0  # stamped with the snapshot time
    st = sink.status()
    assert st["state"] == "collecting" and st["runs"] == 3 and st["samples"] == 8
    assert st["rows_written"] == 5 and st["duplicates"] == 3
    assert st["discards"] == {"bump": 1, "short": 1}
    assert validate(path) == []
    rows = path.read_text().splitlines()[1:]
    assert rows[3] == sample_from_snapshot(snapshot("5-4", 0, d=2.0, ir=6)).to_row()


class _FullDisk(DatasetWriter):
    full = False

    def append_run(self, samples: Iterable[Sample]) -> int:
        if self.full:
            raise OSError(errno.ENOSPC, "No space left on device")
        return super().append_run(samples)


def test_write_error_pauses_collection_reports_it_and_resumes(tmp_path: Path,
                                                              caplog: pytest.LogCaptureFixture) -> None:
    pub = FakePublisher()
    paused: list[str] = []
    with _FullDisk(tmp_path / "d.csv") as writer:
        assert isinstance(writer, _FullDisk)
        sink = CollectionSink(writer, pub, on_pause=paused.append)
        sink(run_event("1-1", 2))
        assert sink.status()["rows_written"] == 2
        writer.full = True
        with caplog.at_level("ERROR"):
            sink(run_event("1-2", 3))
        st = sink.status()
        assert st["state"] == "paused" and "disk full" in st["last_error"] and "d.csv" in st["last_error"]
        assert "collection paused" in caplog.text and "disk full" in caplog.text
        samples_sent = [m for m in pub.messages if m[0] == "sample"]
        assert len(paused) == 1 and len(samples_sent) == 2  # the failed run is not on the wire either
        assert pub.messages[-1][0] == "collection" and pub.messages[-1][1]["state"] == "paused"
        sink(run_event("1-3", 2))  # while paused: dropped, counted
        assert sink.status()["discards"] == {"write_error": 1, "paused": 1}
        writer.full = False
        sink.resume()
        sink(run_event("1-4", 2, d=3.0))
        assert sink.status()["state"] == "collecting" and sink.status()["rows_written"] == 4
    assert len(read_dataset(tmp_path / "d.csv")) == 4


def test_limit_truncates_the_run_that_reaches_it(tmp_path: Path) -> None:
    done: list[bool] = []
    with DatasetWriter(tmp_path / "d.csv") as writer:
        sink = CollectionSink(writer, FakePublisher(), limit=4, on_limit=lambda: done.append(True))
        sink(run_event("1-1", 3))
        sink(run_event("1-2", 3, d=2.0))
        sink(run_event("1-3", 3, d=3.0))
    assert len(read_dataset(tmp_path / "d.csv")) == 4 and done == [True]
    assert sink.status()["state"] == "done" and sink.discards["over_limit"] == 2


def _run(coro: Any) -> Any:
    return asyncio.run(coro)


def test_sample_topic_is_never_rate_limited_nor_conflated(tmp_path: Path) -> None:
    cfg = parse_config({})
    rates = cfg.zmq.rates_hz()
    check_sample_unlimited(rates)
    with pytest.raises(ValueError, match="must not be rate-limited"):
        check_sample_unlimited({**rates, "sample": 10.0})

    async def body() -> list[int]:
        ctx = zmq.asyncio.Context()
        endpoint = f"ipc://{tmp_path}/pub"
        publisher = Publisher(ctx, endpoint, ScaledClock(1.0), rates_hz=rates)
        publisher.bind()
        sub = ctx.socket(zmq.SUB)
        sub.setsockopt(zmq.LINGER, 0)
        sub.setsockopt(zmq.SUBSCRIBE, topic_prefix("sample"))
        sub.connect(endpoint)
        try:
            payload = sample_payload(sample_from_snapshot(snapshot("1-1", 0)), run_id="1-1", index=0, run_size=1)
            while not await sub.poll(50):  # the subscription settles (slow joiner)
                publisher.publish("sample", {**payload, "index": -1})
            while await sub.poll(50):
                await sub.recv()
            for i in range(200):  # one burst, faster than any rate limit would allow
                publisher.publish("sample", {**payload, "index": i}, 1.0)
            got: list[int] = []
            while len(got) < 200 and await sub.poll(2000):
                got.append(decode(await sub.recv()).body["index"])
            return got
        finally:
            sub.close(0)
            publisher.close()
            ctx.term()

    assert _run(body()) == list(range(200))


def test_install_wires_behaviour_sink_and_collection_command(tmp_path: Path) -> None:
    cfg = parse_config({"zmq": {"pub": f"ipc://{tmp_path}/pub", "rpc": f"ipc://{tmp_path}/rpc"}})
    daemon = Daemon(cfg, clock=ScaledClock(1.0))
    with DatasetWriter(tmp_path / "d.csv") as writer:
        sink, wander = install(daemon, writer, WanderCollectParams(seed=4))
        assert "wander_collect" in daemon.behaviors and "collection" in daemon.registry.names()
        assert wander.params.session > 1_600_000_000_000  # unique per daemon start (ms since the epoch)
        out = daemon.behaviors["wander_collect"].step(_observation())
        assert out.command is not None and isinstance(out.events, tuple)
    assert sink.status()["state"] == "collecting"
    assert daemon.status()["collection"] == sink.status()  # collection shows in the daemon's status


def _observation() -> Any:
    from drivers.types import Observation

    return Observation(stamp_s=0.0, odom=Odometry(0.0, 0.0, 0.0, 0.0, 0.0, 0.0))


# ---------------------------------------------------------------------------------------- the CLI


def test_collect_without_connect_or_samples_is_a_usage_error(tmp_path: Path) -> None:
    proc = subprocess.run([*B14D, "collect", "--out", str(tmp_path / "d.csv")], check=False, capture_output=True,
                          text=True, cwd=REPO, timeout=60)
    assert proc.returncode == 2
    assert "--connect" in proc.stderr and "--samples" in proc.stderr
    assert not (tmp_path / "d.csv").exists()


def test_standalone_collect_writes_dataset_and_summary(tmp_path: Path) -> None:
    out = tmp_path / "d.csv"
    proc = subprocess.run([*B14D, "-q", "collect", "--samples", "40", "--out", str(out), "--seed", "2"],
                          check=False, capture_output=True, text=True, cwd=REPO, timeout=90)
    assert proc.returncode == 0, proc.stderr
    assert validate(out) == []
    ds = read_dataset(out)
    assert len(ds) == 40
    assert np.isfinite(ds.V).all() and (ds.V >= 0).all() and (ds.V <= 1).all()  # visual sonar on every sample
    assert np.isfinite(ds.S).all() and (ds.ir >= 1).all()
    assert "samples: 40" in proc.stdout and "runs:" in proc.stdout
    for suffix in ("_summary.json", "_distances.png", "_impact_angles.png"):
        assert (tmp_path / f"d{suffix}").stat().st_size > 0
    assert "samples" in proc.stderr and "/min" in proc.stderr  # the progress bar


# ---------------------------------------------------------------------------------------- crash safety


def _rows(path: Path) -> int:
    try:
        return max(0, path.read_bytes().count(b"\n") - 1)
    except FileNotFoundError:
        return 0


def test_sigkill_mid_collection_leaves_a_valid_file_and_a_rerun_only_appends(tmp_path: Path) -> None:
    out = tmp_path / "d.csv"
    proc = subprocess.Popen([*B14D, "-q", "collect", "--samples", "100000", "--out", str(out), "--seed", "3",
                             "--camera", ""], cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while _rows(out) < 30:
            assert proc.poll() is None, "collector exited early"
            assert time.monotonic() < deadline, "no rows within 60 s"
            time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    problems = validate(out)
    # The only damage SIGKILL can do is inside one write() call: a partial last line (the next writer truncates it).
    assert all("does not end with a newline" in p or p.endswith("partial write from a crash; opening the file with "
                                                                "DatasetWriter truncates it)") for p in problems)
    before = out.read_bytes()
    complete = before[:before.rfind(b"\n") + 1]
    n_before = complete.count(b"\n") - 1
    assert n_before >= 30
    proc2 = subprocess.run([*B14D, "-q", "collect", "--samples", "20", "--out", str(out), "--seed", "3",
                            "--camera", ""], check=False, capture_output=True, text=True, cwd=REPO,
                           timeout=90)
    assert proc2.returncode == 0, proc2.stderr
    assert validate(out) == []  # no partial line, no duplicate (the same seed regenerates the same rows first)
    after = out.read_bytes()
    assert after.startswith(complete)  # rows only grew
    assert after.count(b"\n") - 1 == n_before + 20


def test_ctrl_c_stops_keeps_completed_runs_writes_the_summary_and_exits_130(tmp_path: Path) -> None:
    out = tmp_path / "d.csv"
    proc = subprocess.Popen([*B14D, "-q", "collect", "--samples", "100000", "--out", str(out), "--camera", ""],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while _rows(out) < 10:
            assert proc.poll() is None, "collector exited early"
            assert time.monotonic() < deadline, "no rows within 60 s"
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    assert validate(out) == []
    n = _rows(out)
    assert n >= 10 and f"samples: {n}" in stdout
    assert (tmp_path / "d_summary.json").is_file() and "interrupted" in stderr


# ---------------------------------------------------------------------------------------- remote collector


def _payloads(run_id: str, n: int, d: float) -> list[dict[str, Any]]:
    return [sample_payload(sample_from_snapshot(snapshot(run_id, i, d=d)), run_id=run_id, index=i, run_size=n)
            for i in range(n)]


def test_remote_collector_groups_runs_and_deduplicates(tmp_path: Path) -> None:
    with DatasetWriter(tmp_path / "d.csv") as writer:
        coll = RemoteCollector(writer, idle_flush_s=1.0)
        run_a = _payloads("1-1", 3, 1.0)
        coll.add(run_a[0], 0.0)
        coll.add(run_a[2], 0.1)
        assert coll.stats.rows_written == 0 and coll.pending == 2  # waiting for the whole run
        coll.add(run_a[1], 0.2)
        assert coll.stats.rows_written == 3 and coll.stats.runs_written == 1
        coll.add(run_a[1], 0.3)  # a repeat
        run_b = _payloads("1-2", 4, 2.0)
        coll.add(run_b[0], 0.4)
        coll.flush_due(1.0)
        assert coll.stats.rows_written == 3
        coll.flush_due(1.5)  # a second without news: the partial run is written as it is
        assert coll.stats.rows_written == 4
        coll.add({"run_id": "x"}, 1.6)
        assert coll.stats.bad == 1 and coll.stats.duplicates == 1
    rows = (tmp_path / "d.csv").read_text().splitlines()[1:]
    assert rows == [sample_from_snapshot(snapshot("1-1", i, d=1.0)).to_row() for i in range(3)] + \
        [sample_from_snapshot(snapshot("1-2", 0, d=2.0)).to_row()]


def test_remote_collector_keeps_one_copy_across_a_daemon_restart(tmp_path: Path) -> None:
    endpoint = f"ipc://{tmp_path}/pub"
    out = tmp_path / "remote.csv"
    first = _payloads("100-1", 5, 1.0) + _payloads("100-2", 3, 2.0)
    # The restarted daemon republishes run 100-2 (overlap) and then new runs of its own session.
    second = _payloads("100-2", 3, 2.0) + _payloads("200-1", 4, 3.0)
    unique = 5 + 3 + 4

    async def daemon_like(payloads: list[dict[str, Any]], until_rows: int) -> None:
        ctx = zmq.asyncio.Context()
        publisher = Publisher(ctx, endpoint, ScaledClock(1.0))
        publisher.bind()
        try:
            deadline = time.monotonic() + 20
            while _rows(out) < until_rows:  # resend until the collector has it (slow joiner, reconnect)
                assert time.monotonic() < deadline, f"collector has {_rows(out)} rows, expected {until_rows}"
                for p in payloads:
                    publisher.publish("sample", p, p["t_s"])
                await asyncio.sleep(0.1)
        finally:
            publisher.close()
            ctx.term()

    async def body() -> Any:
        stop = asyncio.Event()
        collector = asyncio.create_task(collect_remote(endpoint, out, samples=unique, stop=stop, poll_s=0.05))
        await daemon_like(first, 8)
        await daemon_like(second, unique)
        return await asyncio.wait_for(collector, 10)

    stats = _run(body())
    assert validate(out) == []
    assert _rows(out) == unique and stats.rows_written == unique
    assert stats.duplicates > 0  # resent and overlapping samples arrived and were dropped
    expected = {p["t_s"] for p in first + second}
    assert set(read_dataset(out).t_s.tolist()) == expected


# ---------------------------------------------------------------------------------------- ground truth


def test_labels_match_the_simulators_ground_truth(tmp_path: Path) -> None:
    """In-process (lock-step) collection; the simulator's true distance ahead is recorded at every odometry
    report, keyed by the odometry pose, so each sample finds the truth at the instant of its snapshot."""
    from drivers.sim import lockstep

    truth: dict[tuple[float, float], tuple[float, float, float]] = {}

    def observe(daemon: Daemon, value: object) -> None:
        if isinstance(value, Odometry):
            robot = daemon.transport.robot
            x, y, _ = robot.true_pose()
            truth[(value.x_m, value.y_m)] = (robot.true_distance_ahead(), x, y)

    out = tmp_path / "d.csv"
    result = lockstep.run(collect_standalone(out, 300, seed=5, camera="", observer=observe, install_signals=False))
    assert result.sink.rows_written == 300 and validate(out) == []
    ds = read_dataset(out)
    matched = [(i, truth[(float(ds.pose[i, 0]), float(ds.pose[i, 1]))]) for i in range(len(ds))
               if (float(ds.pose[i, 0]), float(ds.pose[i, 1])) in truth]
    assert len(matched) >= 290
    idx = np.array([i for i, _ in matched])
    true_ahead = np.array([t[0] for _, t in matched])
    true_xy = np.array([(t[1], t[2]) for _, t in matched])
    err_raw = ds.d_raw_m[idx] - true_ahead
    central = np.isin(ds.ir[idx], (4, 5))
    assert central.sum() >= 60
    # Central IR (wall nearly square ahead): the raw label is the distance ahead. The tolerance (5 cm) covers
    # the IR's noise and its 100 ms reporting at 0.3 m/s (3 cm of travel), and odometry drift over one run.
    assert np.median(np.abs(err_raw[central])) < 0.05
    # Every impact angle, with the section 5.1 correction (measured: median 4-5 cm over seeds): the tangent
    # model is a one-parameter fit of a geometry that also depends on the wall's offset, so oblique impacts
    # (I1, I8) keep errors of 10-20 cm; the old uncalibrated defaults (offset 10 cm) gave ~13 cm here.
    err_d = ds.d_m[idx] - true_ahead
    assert np.median(np.abs(err_d)) < 0.08
    # Odometry alone: between consecutive snapshots of a run the label shrinks by the distance travelled.
    pairs = [(a, b) for a, b in zip(range(len(idx) - 1), range(1, len(idx)), strict=True)
             if idx[b] == idx[a] + 1 and ds.ir[idx[a]] == ds.ir[idx[b]] and 0.1 < ds.d_raw_m[idx[a]] -
             ds.d_raw_m[idx[b]] < 0.4]
    assert len(pairs) >= 100
    label_step = np.array([ds.d_raw_m[idx[a]] - ds.d_raw_m[idx[b]] for a, b in pairs])
    true_step = np.array([math.dist(true_xy[a], true_xy[b]) for a, b in pairs])
    # Wheel-encoder noise over 20 cm: a few millimetres.
    assert np.median(np.abs(label_step - true_step)) < 0.01


@pytest.mark.timeout(120)
def test_collect_over_the_pty_path_with_a_remote_collector(tmp_path: Path) -> None:
    """`b14d sim --pty` in a subprocess, the daemon on pty://, a remote collector on its PUB socket."""
    from hil import sim_pty

    speed = 20.0
    local = tmp_path / "robot.csv"
    remote = tmp_path / "remote.csv"
    n = 80

    async def body(url: str) -> Any:
        cfg = parse_config({"base": {"url": url}, "zmq": {"pub": f"ipc://{tmp_path}/pub",
                                                          "rpc": f"ipc://{tmp_path}/rpc"},
                            "behavior": {"initial": "wander_collect"}})
        daemon = Daemon(cfg)
        assert daemon.clock.speed == speed
        with DatasetWriter(local) as writer:
            sink, wander = install(daemon, writer, WanderCollectParams(seed=6), limit=n,
                                   on_limit=daemon.request_stop)
            stop = asyncio.Event()
            collector = asyncio.create_task(collect_remote(cfg.zmq.pub, remote, stop=stop, poll_s=0.05))
            await asyncio.sleep(0.3)  # the subscription is up before the first run completes
            await asyncio.wait_for(daemon.run(), 100)
            await asyncio.sleep(0.3)
            stop.set()
            stats = await asyncio.wait_for(collector, 10)
        return sink, wander, stats

    with sim_pty(speed=speed, seed=6) as sim:
        sink, _wander, stats = asyncio.run(body(sim.url))
    assert sink.rows_written == n and sink.last_error is None
    assert validate(local) == [] and validate(remote) == []
    assert local.read_text() == remote.read_text()  # the remote copy is the same file
    ds = read_dataset(local)
    assert len(ds) == n and stats.rows_written == n
    offset = WanderCollectParams().ir_offset_m
    assert (ds.d_raw_m >= offset - 1e-9).all() and (ds.d_m >= ds.d_raw_m).all()
    assert (ds.d_raw_m < 4.5).all()  # bu-lab is at most 3.5 m long
    assert np.isfinite(ds.S).all() and ((ds.ir >= 1) & (ds.ir <= 8)).all()
    # Sonar agrees with the labels: the central sonars see the wall the robot later reached (nearer than
    # the label + the ring radius + a margin for beam width) for most samples.
    central = np.minimum(ds.S[:, 3], ds.S[:, 4])
    assert np.mean(central < ds.d_m + 0.5) > 0.7


def test_b14d_run_collects_into_the_configured_dataset(tmp_path: Path) -> None:
    """``b14d run`` with ``[collect] dataset`` and ``behavior.initial = "wander_collect"`` appends labelled
    runs to the CSV; SIGTERM stops it cleanly with every completed run in a valid file."""
    import signal
    import subprocess
    import sys
    import time

    from b14d.dataset import validate

    csv_path = tmp_path / "robot.csv"
    cfg = tmp_path / "b14d.toml"
    cfg.write_text(
        f'[base]\nurl = "sim://bu-lab?speed=20&seed=3"\nhandshake_timeout_s = 60.0\n'
        f'[zmq]\npub = "ipc://{tmp_path}/pub"\nrpc = "ipc://{tmp_path}/rpc"\n'
        f'[behavior]\ninitial = "wander_collect"\n[collect]\ndataset = "{csv_path}"\n'
    )
    log = tmp_path / "stderr.txt"
    with log.open("wb") as err:
        proc = subprocess.Popen([sys.executable, "-m", "b14d.cli", "-q", "run", "--config", str(cfg)],
                                stdout=subprocess.DEVNULL, stderr=err)
    try:
        deadline = time.monotonic() + 90.0
        while time.monotonic() < deadline and proc.poll() is None:
            if csv_path.exists() and csv_path.read_text().count("\n") >= 3:  # header + a run
                break
            time.sleep(0.5)
        assert proc.poll() is None, log.read_text()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0, log.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert validate(csv_path) == []
    assert csv_path.read_text().count("\n") >= 3
