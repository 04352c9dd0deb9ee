"""The random-wander collector fed scripted observations (no runtime, no simulator)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from behaviors.base import Idle, Teleop
from behaviors.wander_collect import Discarded, RunCompleted, WanderCollect, WanderCollectParams, tangent_corrected
from drivers.geometry import frontal_ir_bearing_rad, ring_bearings_rad
from drivers.types import BumpState, IrScan, Observation, Odometry, SonarScan, VelocityCommand, VisualSonar


class BoxWorld:
    """A point robot with perfect odometry in an axis-aligned box; IR fires within ``ir_range_m``."""

    def __init__(self, size_m: float = 3.0, x: float = 0.5, y: float = 1.5, theta: float = 0.0) -> None:
        self.size = size_m
        self.x, self.y, self.theta = x, y, theta
        self.v = self.w = 0.0
        self.t = 0.0
        self.ir_range_m = 0.10
        self.bump_panels: tuple[bool, ...] = (False,) * 8

    def ray(self, bearing: float) -> float:
        a = self.theta + bearing
        c, s = math.cos(a), math.sin(a)
        ds = []
        if c > 1e-9:
            ds.append((self.size - self.x) / c)
        if c < -1e-9:
            ds.append(-self.x / c)
        if s > 1e-9:
            ds.append((self.size - self.y) / s)
        if s < -1e-9:
            ds.append(-self.y / s)
        return min(ds)

    def observe(self) -> Observation:
        bearings = ring_bearings_rad()
        ranges = np.array([self.ray(b) for b in bearings])
        ir = np.array([200 if r < self.ir_range_m else 0 for r in ranges], dtype=np.int64)
        odom = Odometry(self.t, self.x, self.y, self.theta, self.v, self.w)
        return Observation(
            stamp_s=self.t, odom=odom,
            sonar=SonarScan(self.t, ranges, np.full(16, self.t), 6.0),
            ir=IrScan(self.t, ir), bump=BumpState(self.t, self.bump_panels),
            vsonar=VisualSonar(self.t, np.full(8, 0.5), np.full(8, 1.0)),
        )

    def apply(self, cmd: VelocityCommand, dt: float = 0.1) -> None:
        self.v, self.w = cmd.v_mps, cmd.w_radps
        self.x += self.v * dt * math.cos(self.theta)
        self.y += self.v * dt * math.sin(self.theta)
        self.theta = math.remainder(self.theta + self.w * dt, 2 * math.pi)
        self.t += dt


def drive(world: BoxWorld, behavior: WanderCollect, steps: int) -> list[object]:
    events: list[object] = []
    for _ in range(steps):
        out = behavior.step(world.observe())
        events.extend(out.events)
        assert out.command is not None
        world.apply(out.command)
    return events


def test_labels_are_odometry_distance_to_the_detection_pose_plus_offset() -> None:
    world = BoxWorld()
    params = WanderCollectParams(speed_mps=0.2, ir_offset_m=0.10, tangent_c_m=0.1, seed=3)
    behavior = WanderCollect(params)
    events = drive(world, behavior, 200)
    runs = [e for e in events if isinstance(e, RunCompleted)]
    assert runs, "the first run must complete at the wall"
    run = runs[0]
    # heading 0 toward the wall at x = 3: I4 and I5 see it at the same time; the strongest (I4, first) wins
    assert run.ir in (4, 5)
    samples = run.samples
    # snapshots every 0.2 m of travel from x = 0.5
    xs = np.array([s.x_m for s in samples])
    assert np.allclose(np.diff(xs), 0.2, atol=0.021)
    assert xs[0] == pytest.approx(0.7, abs=0.021)
    # IR fires when the wall is within 0.1 m along the I4/I5 beam: detection at x where (3 - x)/cos(11.25) < 0.1
    for s in samples:
        true_remaining = 3.0 - s.x_m
        assert s.d_raw_m == pytest.approx(true_remaining, abs=0.03)
        assert s.d_m == pytest.approx(tangent_corrected(s.d_raw_m, run.ir, 0.1))
        assert s.d_m > s.d_raw_m
        assert len(s.sonar_ring_m) == 16
        assert s.vsonar_heights == (0.5,) * 8
    assert [s.index for s in samples] == list(range(len(samples)))


def test_tangent_correction_grows_with_impact_angle() -> None:
    assert tangent_corrected(1.0, 4, 0.1) == pytest.approx(1.0 + 0.1 * math.tan(math.radians(11.25)))
    assert tangent_corrected(1.0, 1, 0.1) == pytest.approx(1.0 + 0.1 * math.tan(math.radians(78.75)))
    assert tangent_corrected(1.0, 8, 0.1) == tangent_corrected(1.0, 1, 0.1)


def test_stops_on_ir_then_turns_away_from_the_wall() -> None:
    world = BoxWorld()
    behavior = WanderCollect(WanderCollectParams(seed=1))
    commands = []
    fired_at = None
    for i in range(400):
        obs = world.observe()
        out = behavior.step(obs)
        assert out.command is not None
        commands.append(out.command)
        if fired_at is None and obs.ir is not None and obs.ir.values.max() > 0 and behavior.phase == "stop":
            fired_at = i
            assert out.command == VelocityCommand.zero()
        world.apply(out.command)
        if fired_at is not None and behavior.phase == "drive":
            break
    assert fired_at is not None
    # the new heading points away from the wall at +x: within 90 degrees of pi
    assert abs(math.remainder(world.theta - math.pi, 2 * math.pi)) < math.radians(90)
    # it turned in place: no translation while turning
    turning = [c for c in commands[fired_at:] if c.w_radps != 0]
    assert turning and all(c.v_mps == 0 for c in turning)


def test_many_runs_in_a_box_keep_labels_consistent_and_seeded() -> None:
    def collect(seed: int) -> list[RunCompleted]:
        world = BoxWorld()
        behavior = WanderCollect(WanderCollectParams(seed=seed))
        return [e for e in drive(world, behavior, 3000) if isinstance(e, RunCompleted)]

    runs = collect(7)
    assert len(runs) >= 5
    for run in runs:
        # the point robot's perfect odometry: label = distance along the heading to the wall at detection
        for s in run.samples:
            assert s.d_raw_m > 0.10
    again = collect(7)
    assert [r.samples for r in again] == [r.samples for r in runs]
    other = collect(8)
    assert [r.samples for r in other] != [r.samples for r in runs]


def test_bumper_hit_discards_the_run_and_never_drives_into_it() -> None:
    world = BoxWorld()
    world.ir_range_m = 0.0  # IR blind: the robot meets the wall with its bumper
    behavior = WanderCollect(WanderCollectParams(seed=2))
    discarded: list[Discarded] = []
    for _ in range(300):
        if world.ray(0.0) < 0.05:
            world.bump_panels = (False, True, True, False, False, False, False, False)
        else:
            world.bump_panels = (False,) * 8
        out = behavior.step(world.observe())
        assert out.command is not None
        if any(world.bump_panels[:4]):
            assert out.command.v_mps <= 0.0
        discarded += [e for e in out.events if isinstance(e, Discarded)]
        world.apply(out.command)
    assert any(d.reason == "bump" for d in discarded)
    assert behavior.discards["bump"] >= 1
    assert behavior.runs_completed == 0


def test_stale_sonar_snapshot_is_discarded_with_reason() -> None:
    world = BoxWorld()
    behavior = WanderCollect(WanderCollectParams(seed=4))
    events: list[object] = []
    for _ in range(40):
        obs = world.observe()
        stale = SonarScan(obs.stamp_s, obs.sonar.ranges_m, np.full(16, -1.0), 6.0)  # type: ignore[union-attr]
        obs = Observation(obs.stamp_s, obs.odom, stale, obs.ir, obs.bump, obs.vsonar)
        out = behavior.step(obs)
        events += out.events
        assert out.command is not None
        world.apply(out.command)
    assert behavior.discards["stale_sonar"] >= 1
    assert any(isinstance(e, Discarded) and e.reason == "stale_sonar" for e in events)


def test_short_run_is_discarded() -> None:
    world = BoxWorld(x=2.75)  # 0.25 m from the wall: shorter than min_run_m
    behavior = WanderCollect(WanderCollectParams(seed=5, min_run_m=0.3))
    drive(world, behavior, 30)
    assert behavior.discards["short"] == 1


def test_idle_and_teleop() -> None:
    world = BoxWorld()
    obs = world.observe()
    assert Idle().step(obs).command is None
    teleop = Teleop(default_ttl_s=0.5)
    assert teleop.step(obs).command == VelocityCommand.zero()  # nothing requested yet
    teleop.command(VelocityCommand(0.2, 0.1))
    assert teleop.step(obs).command == VelocityCommand(0.2, 0.1)
    world.t += 0.4
    assert teleop.step(world.observe()).command == VelocityCommand(0.2, 0.1)
    world.t += 0.2  # 0.6 s after the first step: past the 0.5 s ttl
    assert teleop.step(world.observe()).command == VelocityCommand.zero()
    teleop.command(VelocityCommand(0.1, 0.0), ttl_s=2.0)
    world.t += 1.5
    assert teleop.step(world.observe()).command == VelocityCommand(0.1, 0.0)


def test_ir_bearings_consistent_with_dataset_convention() -> None:
    assert frontal_ir_bearing_rad(4) == pytest.approx(math.radians(11.25))


def test_rear_contact_does_not_discard_runs_forever() -> None:
    """Resting against something behind (e.g. the convex corner it just turned at): the robot drives away."""
    world = BoxWorld(x=0.02, theta=0.0)  # the wall at x = 0 touches its back
    behavior = WanderCollect(WanderCollectParams(seed=6))
    events: list[object] = []
    for _ in range(200):
        behind = world.ray(math.pi) < 0.05
        world.bump_panels = (False,) * 4 + ((False, True, True, False) if behind else (False,) * 4)
        out = behavior.step(world.observe())
        events.extend(out.events)
        assert out.command is not None
        world.apply(out.command)
        if behavior.runs_completed:
            break
    assert behavior.runs_completed >= 1
    assert behavior.discards["bump"] == 0
    assert not [e for e in events if isinstance(e, Discarded) and e.reason == "bump"]


def test_front_contact_at_the_start_backs_off_then_turns_away() -> None:
    """A front contact when a run would start: reverse until clear, then turn; never forward into the contact."""
    world = BoxWorld(x=2.99, theta=0.0)  # the wall at x = 3 touches its front
    world.ir_range_m = 0.0  # IR blind, so only the bumper knows
    behavior = WanderCollect(WanderCollectParams(seed=7))
    commands: list[VelocityCommand] = []
    for _ in range(100):
        front = world.ray(0.0) < 0.02
        world.bump_panels = ((False, True, True, False) if front else (False,) * 4) + (False,) * 4
        out = behavior.step(world.observe())
        assert out.command is not None
        if front:
            assert out.command.v_mps <= 0.0
        commands.append(out.command)
        world.apply(out.command)
    assert any(c.v_mps < 0 for c in commands), "it must back off first"
    first_turn = next(i for i, c in enumerate(commands) if c.w_radps != 0)
    assert all(c.v_mps <= 0 for c in commands[:first_turn])
    assert world.x < 2.99 - 0.04
    # after the turn it heads away from the wall at +x
    assert abs(math.remainder(world.theta - math.pi, 2 * math.pi)) < math.radians(90)
