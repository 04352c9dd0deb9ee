"""Self-supervised random-wander collection (paper 000, section 2).

The robot drives straight at ``speed_mps``, snapshots its sensors every ``snapshot_spacing_m`` of
travel, and stops when a frontal infrared sensor fires. Every snapshot of that run is then labelled
with the odometry distance from its pose to the pose where the IR fired, plus ``ir_offset_m`` (how far
ahead of the body the IR sees the wall), and the tangent correction of section 5.1 is applied for the
IR that fired: ``d_m = d_raw_m + tangent_c_m · tan(|bearing of that IR|)``. The robot then turns in
place to a random heading pointing away from the wall and starts the next run.

Discarded, each with a counted reason (``WanderCollect.discards``):

- ``bump``: the run ended on a bumper hit *in the direction of travel* (a front-panel contact while driving
  forward) instead of an IR detection (the label would be wrong). A side or rear contact while driving forward
  (the robot pulling away from what it rests against, e.g. the convex corner it just turned at) does not end
  the run: discarding on any contact made a robot resting against the corner turn, start and discard forever;
- ``short``: the run travelled less than ``min_run_m`` or produced no snapshot;
- ``timeout``: a run longer than ``max_run_s`` (IR never fired: a sensor problem);
- ``stale_sonar`` / ``stale_vsonar`` (per snapshot): a sensor reading older than allowed, or taken
  before the run started (e.g. during the turn, at another heading);
- ``blocked`` (per turn): after turning, an IR still fires, so another heading is drawn.

A front contact when a run would start (or after a discarded run) makes the robot first *back off*:
reverse at ``backoff_speed_mps`` until the contact has cleared and it has reversed ``backoff_m`` (at most
``backoff_s``, never into a rear contact), then turn away from the contact; it never drives forward into a
pressed front bumper.

Randomness comes from a seeded ``random.Random``, so a run is reproducible.
"""

from __future__ import annotations

import enum
import math
import random
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from behaviors.base import BehaviorEvent, BehaviorOutput, LogEvent
from drivers.geometry import (
    N_IR,
    TANGENT_C_M,
    frontal_ir_bearing_rad,
    ir_ring_index_to_frontal,
    ring_bearings_rad,
    tangent_corrected_m,
    wrap_angle_rad,
)
from drivers.types import Observation, VelocityCommand

# Bumper contact sectors (drivers.rflex.model): panel 0 front, panel 1 rear, 4 sectors each.
_BUMP_SECTOR_BEARINGS_DEG = (67.5, 22.5, -22.5, -67.5, -112.5, -157.5, 157.5, 112.5)


@dataclass(frozen=True, slots=True)
class WanderCollectParams:
    speed_mps: float = 0.3
    turn_radps: float = 1.0  # the base's default rotation limit (BaseSection.max_w_radps)
    snapshot_spacing_m: float = 0.20
    # Raw IR value (0-255, larger = nearer) that counts as "wall detected". The paper's robot detected walls
    # ~10 cm from its body (section 5.1), so its labels reached down to ~10 cm; at the old threshold 60 the
    # simulated IR (drivers/sim/ir.py: 255 * (1 - d / 0.30 m), 170 at 10 cm) fired ~23 cm out and no label was
    # under ~0.26 m, which left the virtual sensors blind to close walls (they read ~0.3 m long there).
    # 110 fires ~17 cm out: as close as the simulated robot gets without bumping (thresholds 130-150, 12-15 cm,
    # let oblique approaches brush the wall with the flank before stopping: 1-8 bumper contacts per 400-800
    # samples vs none at 110).
    ir_threshold: int = 110
    # Calibrated on the simulator against its ground truth (true_distance_ahead at each snapshot, bu-lab seed 5,
    # 600 samples, threshold 110): the IR fires 17.4 cm ahead of the body (median over central I4/I5 runs,
    # residual median 0.8 cm); the section 5.1 coefficient is the median over the oblique IRs (I1-I3, I6-I8)
    # of their median residual / tan(impact angle): 0.13 (per IR 0.05-0.19); all-IR median |error| 3.4 cm.
    ir_offset_m: float = 0.17  # distance from the body front to the wall when the IR fires
    tangent_c_m: float = TANGENT_C_M  # section 5.1 correction coefficient (drivers.geometry)
    min_run_m: float = 0.30
    max_run_s: float = 60.0
    max_sonar_age_s: float = 0.6
    max_vsonar_age_s: float = 0.5
    require_vsonar: bool = False  # True: a snapshot without a fresh visual sonar is discarded
    # New heading within ± this of the direction straight away from the wall. Calibrated on the simulator
    # (at ir_threshold 60; closer stops only make it tighter): the robot stops a few cm from the wall, where a
    # heading more than ~50° off "away" still points a frontal IR at that wall, so wider draws are mostly
    # "blocked" and redrawn (45°: -40% blocked, +25% run length).
    away_spread_deg: float = 45.0
    heading_tolerance_rad: float = math.radians(2.0)
    stopped_speed_mps: float = 0.01
    stop_timeout_s: float = 2.0
    backoff_speed_mps: float = 0.1  # reverse away from a front contact before turning
    backoff_m: float = 0.05  # reversed after the contact cleared
    backoff_s: float = 3.0  # give up reversing after this long (then turn anyway)
    seed: int = 0
    session: int = 0  # distinguishes runs of different daemon sessions (run keys are "session-run")

    def __post_init__(self) -> None:
        for name in ("speed_mps", "turn_radps", "snapshot_spacing_m", "min_run_m", "max_run_s", "backoff_speed_mps",
                     "backoff_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"wander_collect.{name} must be > 0, got {getattr(self, name)!r}")
        if not self.backoff_m >= 0:
            raise ValueError(f"wander_collect.backoff_m must be >= 0, got {self.backoff_m!r}")
        if not 0 < self.away_spread_deg < 90:
            raise ValueError(f"wander_collect.away_spread_deg must be in (0, 90), got {self.away_spread_deg!r}")


@dataclass(frozen=True, slots=True)
class LabelledSnapshot:
    """One training sample: sensors at a pose, and the distance to the wall found later."""

    run_key: str
    index: int  # position within its run
    t_s: float
    x_m: float
    y_m: float
    theta_rad: float
    sonar_ring_m: tuple[float, ...]  # 16, ring order
    vsonar_heights: tuple[float, ...] | None  # 8, left to right
    ir: int  # frontal IR 1..8 that stopped the run
    d_raw_m: float
    d_m: float


@dataclass(frozen=True, slots=True)
class RunCompleted(BehaviorEvent):
    run_key: str
    samples: tuple[LabelledSnapshot, ...]
    ir: int
    travel_m: float


@dataclass(frozen=True, slots=True)
class Discarded(BehaviorEvent):
    """A run or a snapshot was thrown away; ``reason`` is one of the module docstring's names."""

    run_key: str
    reason: str
    n_snapshots: int = 0


@dataclass(slots=True)
class _Snap:
    t_s: float
    x_m: float
    y_m: float
    theta_rad: float
    sonar: tuple[float, ...]
    vsonar: tuple[float, ...] | None


class _Phase(enum.Enum):
    WAIT = "wait"
    DRIVE = "drive"
    STOP = "stop"
    BACKOFF = "backoff"
    TURN = "turn"


@dataclass(slots=True)
class _Run:
    key: str
    start_s: float
    start_xy: tuple[float, float]
    last_snap_travel_m: float = 0.0
    snaps: list[_Snap] = field(default_factory=list)


def tangent_corrected(d_raw_m: float, ir: int, c_m: float) -> float:
    """Section 5.1: add ``c_m · tan(impact angle)`` for frontal IR ``ir`` (1..8)."""
    return tangent_corrected_m(d_raw_m, ir, c_m)


class WanderCollect:
    """The random-wander collection behaviour (see the module docstring)."""

    name = "wander_collect"

    def __init__(self, params: WanderCollectParams | None = None) -> None:
        self.params = params or WanderCollectParams()
        self._ir_bearings = ring_bearings_rad(N_IR)
        self.discards: Counter[str] = Counter()
        self.runs_completed = 0
        self.samples_labelled = 0
        self.reset()

    # -- lifecycle ---------------------------------------------------------------------------------
    def reset(self) -> None:
        self._rng = random.Random(self.params.seed)
        self._phase = _Phase.WAIT
        self._run: _Run | None = None
        self._run_counter = 0
        self._target_heading_rad = 0.0
        self._phase_start_s = 0.0
        self._turn_reason = ""
        self._pending_ir: int | None = None
        self._detect_xy: tuple[float, float] = (0.0, 0.0)
        self._backoff_bearing_rad = 0.0
        self._backoff_xy: tuple[float, float] | None = None  # where the front contact cleared

    @property
    def phase(self) -> str:
        return self._phase.value

    # -- helpers -----------------------------------------------------------------------------------
    def _fired_ir(self, obs: Observation) -> int | None:
        """The frontal IR (1..8) with the strongest reading above threshold, or None."""
        if obs.ir is None:
            return None
        values = np.asarray(obs.ir.values)
        best: int | None = None
        best_value = self.params.ir_threshold - 1
        for ring_index in range(min(len(values), N_IR)):
            frontal = ir_ring_index_to_frontal(ring_index)
            if frontal is not None and values[ring_index] > best_value:
                best, best_value = frontal, int(values[ring_index])
        return best

    def _any_ir_ahead(self, obs: Observation) -> bool:
        return self._fired_ir(obs) is not None

    def _front_bumped(self, obs: Observation) -> float | None:
        """Bearing (robot frame) of the pressed bumper sector, or None."""
        if obs.bump is None or not obs.bump.any:
            return None
        panels = obs.bump.panels
        bearings = [
            math.radians(_BUMP_SECTOR_BEARINGS_DEG[i]) if len(panels) == 8 else 2 * math.pi * i / len(panels)
            for i, pressed in enumerate(panels)
            if pressed
        ]
        return math.atan2(sum(math.sin(b) for b in bearings), sum(math.cos(b) for b in bearings))

    @staticmethod
    def _ahead(bearing_rad: float | None) -> bool:
        """A contact at this bearing is in the direction of forward travel (the front panel's half)."""
        return bearing_rad is not None and abs(wrap_angle_rad(bearing_rad)) < math.pi / 2

    def _start_backoff(self, obs: Observation, contact_bearing_rad: float) -> None:
        self._backoff_bearing_rad = contact_bearing_rad
        self._backoff_xy = None
        self._phase = _Phase.BACKOFF
        self._phase_start_s = obs.stamp_s

    def _rear_pressed(self, obs: Observation) -> bool:
        if obs.bump is None or not obs.bump.any:
            return False
        panels = obs.bump.panels
        if len(panels) == 8:
            return any(panels[4:])
        n = len(panels)
        return any(p and abs(wrap_angle_rad(2 * math.pi * i / n)) >= math.pi / 2 for i, p in enumerate(panels))

    def _backoff(self, obs: Observation, bump_bearing: float | None) -> VelocityCommand:
        p = self.params
        if self._ahead(bump_bearing):
            self._backoff_xy = None  # still touching: the backoff distance counts from where it clears
        elif self._backoff_xy is None:
            self._backoff_xy = (obs.odom.x_m, obs.odom.y_m)
        cleared = self._backoff_xy is not None and math.hypot(
            obs.odom.x_m - self._backoff_xy[0], obs.odom.y_m - self._backoff_xy[1]) >= p.backoff_m
        if cleared or self._rear_pressed(obs) or obs.stamp_s - self._phase_start_s > p.backoff_s:
            self._start_turn(obs, self._backoff_bearing_rad, "bump")
            return VelocityCommand.zero()
        return VelocityCommand(-p.backoff_speed_mps, 0.0)

    def _start_turn(self, obs: Observation, obstacle_bearing_rad: float, reason: str) -> None:
        away = obs.odom.theta_rad + obstacle_bearing_rad + math.pi
        spread = math.radians(self.params.away_spread_deg)
        self._target_heading_rad = wrap_angle_rad(away + self._rng.uniform(-spread, spread))
        self._phase = _Phase.TURN
        self._phase_start_s = obs.stamp_s
        self._turn_reason = reason

    def _start_run(self, obs: Observation) -> None:
        self._run_counter += 1
        key = f"{self.params.session}-{self._run_counter}"
        self._run = _Run(key=key, start_s=obs.stamp_s, start_xy=(obs.odom.x_m, obs.odom.y_m))
        self._phase = _Phase.DRIVE
        self._phase_start_s = obs.stamp_s

    def _travel_m(self, obs: Observation) -> float:
        assert self._run is not None
        return math.hypot(obs.odom.x_m - self._run.start_xy[0], obs.odom.y_m - self._run.start_xy[1])

    def _discard_run(self, reason: str, events: list[BehaviorEvent]) -> None:
        assert self._run is not None
        self.discards[reason] += 1
        events.append(Discarded(self._run.key, reason, len(self._run.snaps)))
        self._run = None

    def _snapshot(self, obs: Observation, events: list[BehaviorEvent]) -> None:
        assert self._run is not None
        p = self.params
        sonar = obs.sonar
        if sonar is None or np.min(sonar.stamps_s) < max(self._run.start_s, obs.stamp_s - p.max_sonar_age_s):
            self.discards["stale_sonar"] += 1
            events.append(Discarded(self._run.key, "stale_sonar"))
            return
        vs = obs.vsonar
        vsonar: tuple[float, ...] | None = None
        if vs is not None and vs.stamp_s >= max(self._run.start_s, obs.stamp_s - p.max_vsonar_age_s):
            vsonar = tuple(float(h) for h in vs.heights)
        elif p.require_vsonar:
            self.discards["stale_vsonar"] += 1
            events.append(Discarded(self._run.key, "stale_vsonar"))
            return
        self._run.snaps.append(
            _Snap(obs.stamp_s, obs.odom.x_m, obs.odom.y_m, obs.odom.theta_rad,
                  tuple(float(r) for r in sonar.ranges_m), vsonar)
        )

    def _label(self, ir: int, detect_xy: tuple[float, float]) -> tuple[LabelledSnapshot, ...]:
        assert self._run is not None
        p = self.params
        out = []
        for i, s in enumerate(self._run.snaps):
            d_raw = math.hypot(detect_xy[0] - s.x_m, detect_xy[1] - s.y_m) + p.ir_offset_m
            out.append(LabelledSnapshot(
                run_key=self._run.key, index=i, t_s=s.t_s, x_m=s.x_m, y_m=s.y_m, theta_rad=s.theta_rad,
                sonar_ring_m=s.sonar, vsonar_heights=s.vsonar, ir=ir, d_raw_m=d_raw,
                d_m=tangent_corrected(d_raw, ir, p.tangent_c_m),
            ))
        return tuple(out)

    # -- the control step ----------------------------------------------------------------------------
    def step(self, obs: Observation) -> BehaviorOutput:
        events: list[BehaviorEvent] = []
        command = self._step(obs, events)
        return BehaviorOutput(command, tuple(events))

    def _step(self, obs: Observation, events: list[BehaviorEvent]) -> VelocityCommand:
        p = self.params
        bump_bearing = self._front_bumped(obs)

        if self._phase is _Phase.WAIT:
            if bump_bearing is not None and self._ahead(bump_bearing):
                self._start_backoff(obs, bump_bearing)
            elif self._any_ir_ahead(obs):
                ir = self._fired_ir(obs)
                assert ir is not None
                self._start_turn(obs, frontal_ir_bearing_rad(ir), "blocked")
            else:
                self._start_run(obs)
            return VelocityCommand.zero()

        if self._phase is _Phase.DRIVE:
            run = self._run
            assert run is not None
            if bump_bearing is not None and self._ahead(bump_bearing):
                # Only a contact in the direction of travel ends the run; a side/rear one is left behind.
                self._discard_run("bump", events)
                events.append(LogEvent(f"bumper hit at bearing {math.degrees(bump_bearing):.0f} deg"))
                self._start_backoff(obs, bump_bearing)
                return VelocityCommand.zero()
            ir = self._fired_ir(obs)
            if ir is not None:
                self._pending_ir = ir
                self._detect_xy = (obs.odom.x_m, obs.odom.y_m)
                self._phase = _Phase.STOP
                self._phase_start_s = obs.stamp_s
                return VelocityCommand.zero()
            if obs.stamp_s - run.start_s > p.max_run_s:
                self._discard_run("timeout", events)
                self._start_turn(obs, 0.0, "timeout")
                return VelocityCommand.zero()
            travel = self._travel_m(obs)
            if travel - run.last_snap_travel_m >= p.snapshot_spacing_m:
                run.last_snap_travel_m += p.snapshot_spacing_m * math.floor(
                    (travel - run.last_snap_travel_m) / p.snapshot_spacing_m)
                self._snapshot(obs, events)
            return VelocityCommand(p.speed_mps, 0.0)

        if self._phase is _Phase.STOP:
            stopped = abs(obs.odom.v_mps) <= p.stopped_speed_mps
            if stopped or obs.stamp_s - self._phase_start_s > p.stop_timeout_s:
                self._finish_run(obs, events)
            return VelocityCommand.zero()

        if self._phase is _Phase.BACKOFF:
            return self._backoff(obs, bump_bearing)

        # TURN
        error = wrap_angle_rad(self._target_heading_rad - obs.odom.theta_rad)
        if abs(error) <= p.heading_tolerance_rad:
            if abs(obs.odom.w_radps) > 0.05:
                return VelocityCommand.zero()  # let the rotation settle before checking the way ahead
            if self._ahead(bump_bearing):
                assert bump_bearing is not None
                self._start_backoff(obs, bump_bearing)
            elif self._any_ir_ahead(obs):
                ir = self._fired_ir(obs)
                assert ir is not None
                self.discards["blocked"] += 1
                self._start_turn(obs, frontal_ir_bearing_rad(ir), "blocked")
            else:
                self._start_run(obs)
            return VelocityCommand.zero()
        # Proportional turn, slowing near the target so the heading does not overshoot.
        w = max(-p.turn_radps, min(p.turn_radps, 2.0 * error))
        if abs(w) < 0.1:
            w = math.copysign(0.1, error)
        return VelocityCommand(0.0, w)

    def _finish_run(self, obs: Observation, events: list[BehaviorEvent]) -> None:
        run = self._run
        ir = self._pending_ir
        assert run is not None and ir is not None
        travel = math.hypot(self._detect_xy[0] - run.start_xy[0], self._detect_xy[1] - run.start_xy[1])
        if travel < self.params.min_run_m or not run.snaps:
            self._discard_run("short", events)
        else:
            samples = self._label(ir, self._detect_xy)
            self.runs_completed += 1
            self.samples_labelled += len(samples)
            events.append(RunCompleted(run.key, samples, ir, travel))
            self._run = None
        self._start_turn(obs, frontal_ir_bearing_rad(ir), "wall")
