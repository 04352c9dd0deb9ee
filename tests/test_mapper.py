"""The live mapper: grid topic and commands against a running daemon, the switch to virtual sensors, replay."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
import zmq
import zmq.asyncio
from test_rpc import FakeBase, Running, arun, make_config, req_socket, request

from b14d.cli import main as cli_main
from b14d.fusion import FusionParams, OnlineFusion
from b14d.mapper import Mapper, MapperParams, ScanSelector
from b14d.recorder import iter_recording
from b14d.replay import load_scans, paint_scans, recorded_params
from b14d.runtime import Daemon
from b14d.session import SessionRecorder
from behaviors.wander_collect import LabelledSnapshot, RunCompleted
from drivers.clock import ScaledClock
from drivers.types import Odometry, SonarScan
from mapping import read_map_yaml

FAKE_POSE = (1.0, 2.0, 0.5)  # FakeBase's odometry


def _wall_scan(stamp_s: float, front_m: float = 1.0) -> SonarScan:
    ranges = np.full(16, 6.0)
    ranges[[0, 15]] = front_m  # the two sonars 11.25 deg either side of the heading
    return SonarScan(stamp_s, ranges, np.full(16, stamp_s), 6.0)


async def _recv_grid_plain(sub: zmq.asyncio.Socket, timeout_s: float = 5.0) -> dict[str, Any]:
    """A plain pyzmq + msgpack client: one frame, ``b"grid "`` then a msgpack map."""
    assert await sub.poll(int(timeout_s * 1000)), "no grid message"
    frame = await sub.recv()
    topic, _, body = frame.partition(b" ")
    assert topic == b"grid"
    msg = msgpack.unpackb(body, raw=False)
    assert isinstance(msg, dict)
    return msg


def _cell(msg: dict[str, Any], x: float, y: float) -> int:
    grid = np.frombuffer(msg["data"], dtype=np.int8).reshape(msg["height"], msg["width"])
    ox, oy, _ = msg["origin_m"]
    col = math.floor((x - ox) / msg["resolution_m"])
    row = math.floor((y - oy) / msg["resolution_m"])
    return int(grid[row, col])


@arun
async def test_grid_topic_and_commands_against_a_running_daemon(tmp_path: Path) -> None:
    clock = ScaledClock(1.0)
    base = FakeBase(clock)
    daemon = Daemon(make_config(tmp_path), clock=clock, base=base)
    mapper = Mapper(clock, daemon.publish, MapperParams(width_m=4.0, height_m=4.0, resolution_m=0.05, grid_hz=20.0))
    mapper.attach(daemon)
    ctx = zmq.asyncio.Context()
    try:
        async with Running(daemon):
            sock = req_socket(ctx, daemon.config.zmq.rpc)
            early = await request(sock, {"cmd": "grid"})
            assert not early["ok"] and "no grid yet" in early["error"]
            sub = ctx.socket(zmq.SUB)
            sub.setsockopt(zmq.LINGER, 0)
            sub.setsockopt(zmq.SUBSCRIBE, b"grid ")
            sub.connect(daemon.config.zmq.pub)
            msg: dict[str, Any] = {}
            for _ in range(40):  # the odometry arrives every 0.1 s; keep scanning until a grid is seen
                await base.queue.put(_wall_scan(clock.now_s()))
                if await sub.poll(100):
                    msg = await _recv_grid_plain(sub)
                    break
            assert msg, "no grid message arrived"
            keys = {"v", "seq", "stamp_s", "resolution_m", "origin_m", "width", "height", "encoding", "data"}
            assert keys <= set(msg)
            assert msg["v"] == 1 and msg["encoding"] == "int8" and msg["resolution_m"] == 0.05
            assert (msg["width"], msg["height"]) == (80, 80) and len(msg["origin_m"]) == 3
            assert isinstance(msg["data"], bytes) and len(msg["data"]) == 80 * 80
            x, y, th = FAKE_POSE
            wall_d = 1.0 + 0.18
            assert _cell(msg, x + wall_d * math.cos(th), y + wall_d * math.sin(th)) > 0  # the wall
            assert _cell(msg, x + 0.6 * math.cos(th), y + 0.6 * math.sin(th)) < 0  # free before it
            assert int(np.frombuffer(msg["data"], dtype=np.int8).min()) >= -100 and msg["source"] == "sonar"

            reply = await request(sock, {"cmd": "grid"})
            assert reply["ok"] and reply["width"] == 80 and len(reply["data"]) == 80 * 80

            out = tmp_path / "maps" / "live"
            saved = await request(sock, {"cmd": "save_map", "path": str(out)})
            assert saved["ok"], saved
            for suffix in (".pgm", ".yaml", ".png"):
                assert out.with_suffix(suffix).is_file()
            assert read_map_yaml(out.with_suffix(".yaml")).trinary.shape == (80, 80)

            blocker = tmp_path / "a_file"
            blocker.write_text("x")
            bad = await request(sock, {"cmd": "save_map", "path": str(blocker / "map")})
            assert not bad["ok"] and "cannot write" in bad["error"] and "a_file" in bad["error"]
            missing = await request(sock, {"cmd": "save_map"})
            assert not missing["ok"] and "path" in missing["error"]
            sub.close()
            sock.close()
    finally:
        ctx.destroy(linger=0)


def test_selector_integrates_only_fresh_readings_after_motion_or_time() -> None:
    sel = ScanSelector(MapperParams(min_travel_m=0.1, min_turn_rad=0.2, period_s=1.0))
    assert sel.sonar(0.0, np.full(16, 2.0), np.zeros(16)) is None  # no pose yet
    sel.odom(0.0, 0.0, 0.0)
    first = sel.sonar(0.1, np.full(16, 2.0), np.full(16, 0.1))
    assert first is not None and first.fresh.all()
    stamps = np.full(16, 0.1)
    stamps[[2, 10]] = 0.2
    assert sel.sonar(0.2, np.full(16, 2.0), stamps) is None  # fresh, but neither moved nor waited
    sel.odom(0.15, 0.0, 0.0)
    stamps[[3, 11]] = 0.3
    second = sel.sonar(0.3, np.full(16, 2.0), stamps)
    assert second is not None and sorted(np.flatnonzero(second.fresh)) == [2, 3, 10, 11]
    assert sel.sonar(0.35, np.full(16, 2.0), stamps) is None  # nothing newer than the last integration
    stamps[5] = 1.4
    third = sel.sonar(1.4, np.full(16, 2.0), stamps)  # 1.1 s later: the period forces it
    assert third is not None and list(np.flatnonzero(third.fresh)) == [5]


def _runs(n_runs: int, per_run: int) -> list[RunCompleted]:
    """Straight runs at a wall: the two front sonars see it, the label is the distance to it."""
    rng = np.random.default_rng(0)
    runs = []
    for r in range(n_runs):
        snaps = []
        for i in range(per_run):
            d = float(rng.uniform(0.2, 3.0))
            ring = np.full(16, 6.0)
            ring[[0, 15, 1, 14]] = d + 0.05
            snaps.append(LabelledSnapshot(f"0-{r}", i, float(i), 0.0, 0.0, 0.0, tuple(ring), None, 4, d, d))
        runs.append(RunCompleted(f"0-{r}", tuple(snaps), 4, 1.0))
    return runs


@arun
async def test_switches_to_virtual_sensors_after_min_samples() -> None:
    clock = ScaledClock(1.0)
    published: list[tuple[str, dict[str, Any]]] = []
    recorded: list[str] = []

    def publish(topic: str, payload: Any, stamp_s: float | None = None) -> None:
        published.append((topic, dict(payload)))

    fusion = OnlineFusion(FusionParams(min_samples=30, n_voters=2))
    mapper = Mapper(clock, publish, MapperParams(width_m=4.0, height_m=4.0, resolution_m=0.1, grid_hz=0.0),
                    fusion=fusion, record=lambda topic, payload, stamp: recorded.append(topic))
    task = asyncio.create_task(mapper.run())
    try:
        t = 0.0
        for k in range(6):
            t += 0.5
            mapper.observe(Odometry(t, 0.1 * k, 0.0, 0.0, 0.0, 0.0))
            mapper.observe(_wall_scan(t, 1.5 - 0.1 * k))
        for _ in range(100):
            await asyncio.sleep(0.01)
            if mapper.selector.count and mapper.latest_payload() is not None:
                break
        assert mapper.source == "sonar" and not [p for p in published if p[0] == "range"]
        for run in _runs(2, 10):  # 20 samples: not enough yet
            mapper.on_event(run)
        mapper.on_event(object())  # anything else is ignored
        await asyncio.sleep(0.3)
        assert fusion.samples_learnt == 20 and mapper.source == "sonar"
        mapper.on_event(_runs(1, 15)[0])  # 35 >= 30
        for _ in range(300):
            await asyncio.sleep(0.01)
            if mapper.source == "artmap":
                break
        assert mapper.source == "artmap"
        # The fused grid was back-filled from the scans seen before the switch.
        assert mapper.painter is not None and mapper.painter.fused is not None
        assert mapper.painter.fused_integrations == mapper.painter.integrations == 6
        mapper.observe(Odometry(t + 1.0, 0.8, 0.0, 0.0, 0.0, 0.0))
        mapper.observe(_wall_scan(t + 1.0, 0.9))
        for _ in range(300):
            await asyncio.sleep(0.01)
            if any(p[0] == "range" for p in published):
                break
        ranges = [p[1] for p in published if p[0] == "range"]
        assert ranges and len(ranges[-1]["ranges_m"]) == 16 and len(ranges[-1]["bearings_rad"]) == 16
        assert ranges[-1]["source"] == "artmap" and all(0.0 <= r < 4.0 for r in ranges[-1]["ranges_m"])
        grids = [p[1] for p in published if p[0] == "grid"]
        assert grids[-1]["source"] == "artmap"
        assert recorded == ["map_params"]  # grid and range reach a recorder through the daemon's publish path
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)


def _sim_available() -> bool:
    import importlib.util

    return all(importlib.util.find_spec(m) is not None for m in ("drivers.base", "drivers.sim.inprocess"))


@pytest.mark.skipif(not _sim_available(), reason="base driver or simulator not built yet")
@arun
async def test_replay_of_a_recording_gives_the_live_grid(tmp_path: Path) -> None:
    cfg = make_config(tmp_path, base={"url": "sim://bu-lab?speed=10&seed=5"})
    daemon = Daemon(cfg)
    rec_path = tmp_path / "session.mcap"
    session = SessionRecorder(rec_path)
    session.attach(daemon)  # registered before the mapper: it sees every value first
    params = MapperParams(width_m=5.0, height_m=4.0, resolution_m=0.05, grid_hz=5.0, drift_radpm=-0.03)
    mapper = Mapper(daemon.clock, daemon.publish, params, record=session.record)
    mapper.attach(daemon)
    ctx = zmq.asyncio.Context()
    try:
        async with Running(daemon):
            await asyncio.wait_for(daemon.ready.wait(), 20)
            sock = req_socket(ctx, cfg.zmq.rpc)
            reply = await request(sock, {"cmd": "velocity", "v_mps": 0.3, "w_radps": 0.4, "ttl_s": 4.0})
            assert reply["ok"]
            await daemon.clock.sleep(5.0)
            sock.close()
    finally:
        ctx.destroy(linger=0)
        session.close()
    assert mapper.painter is not None and mapper.painter.integrations > 10
    live = mapper.painter.raw.to_int8()

    replay_params = recorded_params(rec_path)
    assert replay_params is not None and replay_params.origin_m == mapper.painter.origin_m
    scans = load_scans(rec_path, replay_params)
    assert len(scans) == mapper.painter.integrations
    assert np.array_equal(paint_scans(scans, replay_params).raw.to_int8(), live)  # every cell, exactly

    # A grid message recorded mid-run equals the replay of the scans integrated by then.
    grids = [m for t, m in iter_recording(rec_path, {"grid"})]
    assert grids
    mid = grids[len(grids) // 2]
    partial = paint_scans(scans, replay_params, limit=mid["integrations"]).raw
    assert partial.to_int8().tobytes() == mid["data"]

    out = tmp_path / "rebuilt"
    assert cli_main(["map", str(rec_path), "--out", str(out)]) == 0
    rebuilt = read_map_yaml(out / "map.yaml")
    assert np.array_equal(rebuilt.trinary, mapper.painter.raw.trinary())
    assert (out / "map.png").is_file()


def test_run_record_and_foxglove_options(tmp_path: Path) -> None:
    from b14d.cli import build_parser
    from b14d.commands.run import _load

    args = build_parser().parse_args(["run", "--record", str(tmp_path / "s.mcap"), "--foxglove"])
    cfg = _load(args)
    assert cfg.record.path == str(tmp_path / "s.mcap") and cfg.record.foxglove_port == 8765
    assert cfg.record.foxglove_host == "127.0.0.1" and cfg.mapping.enabled  # recording turns the grid on
    plain = _load(build_parser().parse_args(["run"]))
    assert plain.record.path == "" and plain.record.foxglove_port == 0 and not plain.mapping.enabled


def test_unwritable_recording_and_bad_model_are_config_errors(tmp_path: Path) -> None:
    from b14d.config import ConfigError, parse_config
    from b14d.mapper import install_mapper
    from b14d.session import session_from_config

    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    with pytest.raises(ConfigError) as info:
        session_from_config(parse_config({"record": {"path": str(blocker / "s.mcap")}}))
    assert info.value.key == "record.path" and "a_file" in str(info.value)
    cfg = make_config(tmp_path, fusion={"model": str(tmp_path / "missing.npz")})
    daemon = Daemon(cfg, clock=ScaledClock(1.0), base=FakeBase(ScaledClock(1.0)))
    with pytest.raises(ConfigError) as info:
        install_mapper(daemon, cfg)
    assert info.value.key == "fusion.model" and "missing.npz" in str(info.value)
    assert install_mapper(daemon, make_config(tmp_path)) is None  # mapping off by default


def _trained_sensors() -> Any:
    rng = np.random.default_rng(3)
    fusion = OnlineFusion(FusionParams(min_samples=1, n_voters=3))
    d = rng.uniform(0.3, 2.5, 400)
    fusion.learn(d[:, None] + rng.normal(0, 0.02, (400, 8)), d)
    return fusion.sensors


def test_fused_grid_uses_the_narrow_virtual_model_and_the_confidence_gate() -> None:
    from b14d.mapper import Scan

    sensors = _trained_sensors()
    scan = Scan(0, 0.0, (0.0, 0.0, 0.0), np.full(16, 1.0), np.ones(16, dtype=np.bool_))
    geometry = {"width_m": 4.0, "height_m": 4.0, "origin_m": (-2.0, -2.0)}
    painted = paint_scans([scan], MapperParams(**geometry), sensors=sensors)
    assert painted.fused is not None
    model = painted.fused.model
    assert model.beam_half_width_rad == pytest.approx(0.10)
    assert model.occupied_radial_sigma_m == pytest.approx(0.03)
    # the ring sees a wall 1 m away all round: every virtual reading is confident, the gate changes nothing
    gated = paint_scans([scan], MapperParams(virtual_max_sigma_m=0.2, **geometry), sensors=sensors)
    assert gated.fused is not None
    assert np.array_equal(gated.fused.values, painted.fused.values)
    # a gate tighter than any reading's spread paints nothing; the raw grid is unaffected
    strict = paint_scans([scan], MapperParams(virtual_max_sigma_m=1e-6, **geometry), sensors=sensors)
    assert strict.fused is not None and not strict.fused.observed.any()
    assert np.array_equal(strict.raw.values, painted.raw.values)
    with pytest.raises(ValueError, match="virtual_max_sigma_m"):
        MapperParams(virtual_max_sigma_m=0.0)
    with pytest.raises(ValueError, match="virtual_sonar_gate"):
        MapperParams(virtual_sonar_gate=-1.0)


def test_sonar_gate_paints_the_centre_sonars_reading_where_it_agrees_with_the_network() -> None:
    """Virtual sensors that answer 1.2 m +- 0.2 m everywhere; the two front sonars read 1.35 m, inside a 1-sigma
    gate: with the gate the fused grid's obstacle ahead sits at the sonars' range, without it at 1.2 m."""
    from b14d.fusion import VirtualSensors, refine_with_sonar
    from b14d.mapper import Scan

    class Fixed(VirtualSensors):
        def predict_with_sigma(self, ring_ranges_m: Any) -> Any:
            return np.full(16, 1.2), np.full(16, 0.2)

    base = _trained_sensors()
    sensors = Fixed(base.model, base.bins)
    ring = np.full(16, 6.0)
    ring[[0, 15]] = 1.35  # the two sonars either side of the heading: virtual sensor 0's centre pair
    scan = Scan(0, 0.0, (0.0, 0.0, 0.0), ring, np.ones(16, dtype=np.bool_))
    geometry = {"width_m": 4.0, "height_m": 4.0, "origin_m": (-2.0, -2.0)}
    plain = paint_scans([scan], MapperParams(**geometry), sensors=sensors).fused
    gated = paint_scans([scan], MapperParams(virtual_sonar_gate=1.0, **geometry), sensors=sensors).fused
    assert plain is not None and gated is not None
    r_ref, _, accepted = refine_with_sonar(ring, np.full(16, 1.2), np.full(16, 0.2), 1.0)
    assert accepted[0] and 1.34 < r_ref[0] < 1.35
    row = gated.world_to_cell(0.0, 0.0)[1]

    def peak_x_m(grid: Any) -> float:
        xs = [grid.cell_to_world(c, row)[0] for c in range(grid.width)]
        ahead = [(grid.values[row, c], xs[c]) for c in range(grid.width) if xs[c] > 0.5]
        return float(max(ahead)[1])

    ring_r = MapperParams().ring_radius_m
    assert peak_x_m(plain) == pytest.approx(ring_r + 1.2, abs=0.03)
    assert peak_x_m(gated) == pytest.approx(ring_r + r_ref[0], abs=0.03)
    with pytest.raises(ValueError, match="beam_half_width_rad"):
        MapperParams(virtual_beam_half_width_rad=2.0)


def test_sonar_gate_comes_from_the_config() -> None:
    from b14d.config import parse_config
    from b14d.mapper import params_from_config

    assert params_from_config(parse_config({})).virtual_sonar_gate == 0.0  # off by default: the paper's sensors
    assert params_from_config(parse_config({"mapping": {"virtual_sonar_gate": 1.0}})).virtual_sonar_gate == 1.0
