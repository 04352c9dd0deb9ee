"""The simulated B14 robot: drive physics, sonar ring, IR ring, bumpers, battery and ground truth.

This is the model under the firmware emulation (``drivers.sim.firmware``): SI units, no rFLEX counts.
Sonar and IR values are in ring order (``drivers.geometry``: index k at ``11.25 + 22.5 k`` degrees CCW
from the heading). One ``seed`` fixes every random draw (odometry noise, echo detection, crosstalk,
IR noise), so a run is reproducible as long as the calls happen in the same order.

Ground truth (for tests and evaluation): :meth:`SimRobot.true_pose`, :meth:`SimRobot.true_sonar_ranges`,
:meth:`SimRobot.true_distance_ahead`, :meth:`SimRobot.true_free_travel`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from drivers.errors import ConfigError
from drivers.geometry import B14_RING_RADIUS_M, N_IR, N_SONARS, ring_bearings_rad
from drivers.sim import sonar as sonar_mod
from drivers.sim.geometry2d import PackedWorld, cast_ray, cast_rays, pack_world, sweep_disk
from drivers.sim.ir import IrModel, ir_readings
from drivers.sim.physics import BatteryParams, Drive, DriveParams, RandomBlock
from drivers.sim.sonar import SonarModel
from drivers.sim.world import World


@dataclass(frozen=True, slots=True)
class SimParams:
    """Everything that shapes the simulated robot. Defaults model a B14 (paper 000)."""

    ring_radius_m: float = B14_RING_RADIUS_M
    drive: DriveParams = field(default_factory=DriveParams)
    sonar: SonarModel = field(default_factory=SonarModel)
    ir: IrModel = field(default_factory=IrModel)
    battery: BatteryParams = field(default_factory=BatteryParams)

    def __post_init__(self) -> None:
        if not 0.05 <= self.ring_radius_m <= 1.0:
            raise ConfigError(f"ring_radius_m must be within 0.05..1.0 m, got {self.ring_radius_m}")


class SimRobot:
    """A B14 in a :class:`~drivers.sim.world.World` (see the module docstring).

    Time advances only through :meth:`step`; sensors are read at the current instant.
    """

    def __init__(self, world: World, params: SimParams | None = None, *, seed: int = 0) -> None:
        self.world = world
        self.params = params if params is not None else SimParams()
        self._rng = RandomBlock(np.random.default_rng(seed))
        self._packed = pack_world(world)
        x, y, heading_deg = world.start
        self._drive = Drive(self._packed, (x, y, math.radians(heading_deg)), self.params.drive,
                            self.params.battery, self._rng)
        self.time_s = 0.0
        self._bearings = ring_bearings_rad(N_SONARS)
        self._ir_bearings = ring_bearings_rad(N_IR)
        self._sonar_p = self.params.sonar.as_array()
        self._n_uniforms = self.params.sonar.n_uniforms()
        self._body_r = self.params.drive.body_radius_m

    @property
    def packed(self) -> PackedWorld:
        """The world's obstacles as kernel arrays (``drivers.sim.geometry2d``), e.g. for other ray casters."""
        return self._packed

    # -- drive -----------------------------------------------------------------------------------------------
    def set_axis_target(self, axis: int, velocity: float, acceleration: float) -> None:
        """Axis 0: m/s and m/s^2; axis 1: rad/s and rad/s^2 (signed velocity; the robot ramps to it)."""
        self._drive.set_axis_target(axis, velocity, acceleration)

    @property
    def brake(self) -> bool:
        """True: wheels held (velocity 0 at once), targets ignored until released."""
        return self._drive.brake

    @brake.setter
    def brake(self, on: bool) -> None:
        self._drive.brake = bool(on)

    def step(self, dt_s: float) -> None:
        """Advance the physics by ``dt_s`` seconds; collisions stop the robot and press bumpers."""
        self._drive.step(dt_s)
        self.time_s += dt_s

    @property
    def encoder_translation_m(self) -> float:
        """Cumulative translation measured by the wheel encoders (noisy, blind to the floor's drift)."""
        return self._drive.enc_trans_m

    @property
    def encoder_rotation_rad(self) -> float:
        """Cumulative rotation measured by the encoders (not wrapped)."""
        return self._drive.enc_rot_rad

    @property
    def measured_velocity(self) -> tuple[float, float]:
        """(m/s, rad/s) wheel speeds as the motor controller measures them after the last step
        (ramping, 0 while blocked by a wall or braked; the floor's drift is invisible to them)."""
        return self._drive.measured

    @property
    def commanded_target(self) -> tuple[float, float]:
        """Current axis targets (m/s, rad/s)."""
        return self._drive.target[0], self._drive.target[1]

    @property
    def collided(self) -> bool:
        """Whether the last :meth:`step` was stopped by a contact."""
        return self._drive.collided

    @property
    def battery_v(self) -> float:
        """Battery terminal voltage (sags under load, falls with the charge)."""
        return self._drive.battery_v

    # -- sensors ---------------------------------------------------------------------------------------------
    def sonar_pose(self, ring_index: int) -> tuple[float, float, float]:
        """World position and axis angle of sonar ``ring_index``: ``(x_m, y_m, axis_rad)``."""
        d = self._drive
        a = d.theta_rad + float(self._bearings[ring_index])
        r = self.params.ring_radius_m
        return d.x_m + r * math.cos(a), d.y_m + r * math.sin(a), a

    def fire_sonar(self, ring_index: int) -> float | None:
        """Fire one sonar now: range in metres from the transducer, None = no echo (failure modes inside)."""
        if not 0 <= ring_index < N_SONARS:
            raise ValueError(f"ring_index must be 0..{N_SONARS - 1}, got {ring_index}")
        sx, sy, a = self.sonar_pose(ring_index)
        pk = self._packed
        r, _ = sonar_mod.fire(
            sx, sy, a, pk.segs, pk.seg_mat, pk.cyls, pk.cyl_mat, self._sonar_p,
            self._rng.uniforms(self._n_uniforms), self._rng.normal(),
        )
        return None if r < 0.0 else float(r)

    def fire_sonar_detail(self, ring_index: int) -> tuple[float | None, float]:
        """Like :meth:`fire_sonar` but also returns the echo strength (0 when nothing was heard)."""
        sx, sy, a = self.sonar_pose(ring_index)
        pk = self._packed
        r, s = sonar_mod.fire(
            sx, sy, a, pk.segs, pk.seg_mat, pk.cyls, pk.cyl_mat, self._sonar_p,
            self._rng.uniforms(self._n_uniforms), self._rng.normal(),
        )
        return (None if r < 0.0 else float(r)), float(s)

    def ir_values(self) -> npt.NDArray[np.uint8]:
        """16 IR readings in ring order, 0..255, larger = nearer, 0 = nothing in range."""
        d = self._drive
        m = self.params.ir
        if d.clearance_m > self._body_r + m.range_m + 0.01:
            return np.zeros(N_IR, dtype=np.uint8)  # nothing within reach of any IR (saves 48 ray casts)
        return ir_readings(
            d.x_m, d.y_m, d.theta_rad, self._ir_bearings, self._body_r, self._packed.segs, self._packed.cyls,
            m.range_m, m.gamma, m.half_cone_rad, m.noise_counts, self._rng.normals(N_IR),
        )

    def bumper_panels(self) -> tuple[int, int]:
        """(front, rear) panel bit masks, low 4 bits each (layout in ``drivers.sim.physics``)."""
        return self._drive.bumpers

    # -- ground truth -----------------------------------------------------------------------------------------
    def true_pose(self) -> tuple[float, float, float]:
        """True ``(x_m, y_m, theta_rad)`` in the world frame, theta in (-pi, pi]."""
        d = self._drive
        return d.x_m, d.y_m, d.theta_rad

    def set_pose(self, x_m: float, y_m: float, theta_rad: float) -> None:
        """Teleport (tests, benchmarks): the robot stops there. ValueError if the body would overlap."""
        self._drive.teleport(x_m, y_m, theta_rad)

    def true_sonar_ranges(self) -> npt.NDArray[np.float64]:
        """True range from each transducer along its axis to the first surface (inf if none), ring order."""
        d = self._drive
        a = d.theta_rad + self._bearings
        r = self.params.ring_radius_m
        ox = d.x_m + r * np.cos(a)
        oy = d.y_m + r * np.sin(a)
        dist, _, _, _ = cast_rays(ox, oy, a, self._packed.segs, self._packed.seg_mat, self._packed.cyls,
                                  self._packed.cyl_mat, math.inf)
        return dist

    def true_distance_ahead(self) -> float:
        """Distance from the body front (centre + body radius along the heading) to the first obstacle
        along the heading ray (inf if none)."""
        d = self._drive
        t, _, _, s = cast_ray(d.x_m, d.y_m, math.cos(d.theta_rad), math.sin(d.theta_rad),
                              self._packed.segs, self._packed.cyls, 0.0, math.inf)
        return math.inf if s < 0 else max(0.0, float(t) - self._body_r)

    def true_incidence_ahead(self) -> float:
        """Angle (rad, 0 = head-on) between the heading and the normal of the surface hit straight ahead."""
        d = self._drive
        dx, dy = math.cos(d.theta_rad), math.sin(d.theta_rad)
        _, nx, ny, s = cast_ray(d.x_m, d.y_m, dx, dy, self._packed.segs, self._packed.cyls, 0.0, math.inf)
        return math.nan if s < 0 else math.acos(min(1.0, -(nx * dx + ny * dy)))

    def true_free_travel(self) -> float:
        """How far the body can translate straight ahead before touching anything, metres (inf if never).

        Exact swept-disk distance (paper 000 section 5.1: "the actual distance remaining before the robot
        would have physically encountered the wall"); shorter than :meth:`true_distance_ahead` when a
        slanted wall or a corner meets the body's flank first.
        """
        d = self._drive
        return float(sweep_disk(d.x_m, d.y_m, math.cos(d.theta_rad), math.sin(d.theta_rad), self._body_r,
                                self._packed.segs, self._packed.cyls))
