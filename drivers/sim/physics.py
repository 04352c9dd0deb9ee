"""Synchro-drive physics of the simulated B14: motion, collisions, bumpers, odometry, battery.

Synchro drive (paper 000 section 1.1): all wheels steer together, so the base only translates along its
heading (axis 0, m/s) and rotates in place (axis 1, rad/s). Each axis ramps toward its target velocity
at its own acceleration (the commanded one, capped by the drive's limit).

* **Collisions**: the body is a disk (``body_radius_m``, 0.178 m). A step that would bring it closer
  than its radius to a wall or cylinder is cut at the contact (bisection), and the translation stops
  (velocity 0; the target stays, so a robot that keeps pushing stays pressed against the wall). Moving
  away is always allowed. Rotation in place never collides (the body is round).
* **Bumpers**: while a surface is within ``body_radius_m + contact_eps_m``, the bumper sector facing it
  is pressed. Layout as in ``drivers.rflex.model``: panel 0 = front, bits 0..3 centred at +67.5, +22.5,
  -22.5, -67.5 deg; panel 1 = rear, bits 0..3 at -112.5, -157.5, +157.5, +112.5 deg (45 deg sectors;
  a contact presses every sector within 10 deg of it, so a head-on contact presses the two middle bits).
* **Odometry**: the encoders measure the wheel motion with gaussian noise growing with the square root
  of the distance (or angle) moved, plus an optional scale error. The floor is uneven (paper 000 section
  4.2): the *true* heading turns by ``-drift_rad_per_m`` per metre travelled, which the encoders do not
  see, so the true path veers RIGHT of the path integrated from the encoders.
* **Battery**: state of charge falls with the current drawn (idle + per unit of speed and acceleration);
  the terminal voltage is linear in the state of charge minus an ``I * R`` sag under load.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from drivers.errors import ConfigError
from drivers.sim.geometry2d import PackedWorld, clearance, contact_angles

# bumper sector centres, degrees CCW from the heading; index = (panel, bit)
FRONT_BUMPER_DEG = (67.5, 22.5, -22.5, -67.5)
REAR_BUMPER_DEG = (-112.5, -157.5, 157.5, 112.5)


@dataclass(frozen=True, slots=True)
class DriveParams:
    """Limits, noise and drift of the drive (SI units)."""

    body_radius_m: float = 0.178
    max_trans_accel_mps2: float = 1.0
    max_rot_accel_radps2: float = 3.0
    max_trans_speed_mps: float = 1.0
    max_rot_speed_radps: float = 3.0
    enc_trans_noise_m_per_sqrt_m: float = 0.005
    enc_rot_noise_rad_per_sqrt_rad: float = 0.005
    enc_trans_scale_error: float = 0.0
    drift_rad_per_m: float = 0.03  # true heading turns right by this much per metre (2.25 m -> ~7 cm aside)
    contact_eps_m: float = 0.003

    def __post_init__(self) -> None:
        positive = ("body_radius_m", "max_trans_accel_mps2", "max_rot_accel_radps2", "max_trans_speed_mps",
                    "max_rot_speed_radps")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"drive {name} must be a positive number, got {value!r}")


@dataclass(frozen=True, slots=True)
class BatteryParams:
    """Lead-acid pack: voltage linear in state of charge, sag ``I * R`` under load."""

    full_v: float = 13.2
    empty_v: float = 11.0
    capacity_ah: float = 17.0
    internal_ohm: float = 0.05
    idle_a: float = 1.5
    a_per_mps: float = 4.0
    a_per_radps: float = 1.5
    a_per_mps2: float = 3.0
    initial_soc: float = 1.0

    def __post_init__(self) -> None:
        if not self.full_v > self.empty_v > 0.0:
            raise ConfigError(f"battery needs full_v > empty_v > 0, got {self.full_v}, {self.empty_v}")
        if self.capacity_ah <= 0.0:
            raise ConfigError(f"battery capacity_ah must be > 0, got {self.capacity_ah}")
        if not 0.0 <= self.initial_soc <= 1.0:
            raise ConfigError(f"battery initial_soc must be in [0, 1], got {self.initial_soc}")


def bumper_bits(contact_angles_rad: npt.NDArray[np.float64], half_arc_deg: float = 10.0) -> tuple[int, int]:
    """Panel bit masks for contacts at the given robot-frame angles (radians).

    A contact deflects the bumper skirt over ``+-half_arc_deg`` around its angle, so a head-on contact
    (on the seam between the two middle front sectors) presses both of them.
    """
    front = 0
    rear = 0
    for a in contact_angles_rad:
        deg = math.degrees(math.remainder(float(a), 2.0 * math.pi))
        front |= _panel_bits(deg, FRONT_BUMPER_DEG, half_arc_deg)
        rear |= _panel_bits(deg, REAR_BUMPER_DEG, half_arc_deg)
    return front, rear


def _panel_bits(deg: float, centres_deg: tuple[float, ...], half_arc_deg: float) -> int:
    """Bit mask of one panel's 45-degree sectors (bit k centred at ``centres_deg[k]``) that a contact at
    ``deg`` presses, its deflection spreading ``+-half_arc_deg``."""
    bits = 0
    for k, centre in enumerate(centres_deg):
        if abs(_wrap_deg(deg - centre)) < 22.5 + half_arc_deg:
            bits |= 1 << k
    return bits


def _wrap_deg(d: float) -> float:
    return (d + 180.0) % 360.0 - 180.0


class RandomBlock:
    """Seeded random draws fetched from the generator in blocks (one numpy call per few thousand draws,
    instead of one per sensor firing). Deterministic for a given seed and call order."""

    def __init__(self, rng: np.random.Generator, block: int = 8192) -> None:
        self._rng = rng
        self._block = block
        self._u = rng.random(block)
        self._ui = 0
        self._n = rng.standard_normal(block)
        self._ni = 0

    def uniforms(self, k: int) -> npt.NDArray[np.float64]:
        """``k`` U(0, 1) draws (a read-only view; valid until the next call)."""
        if self._ui + k > self._u.shape[0]:
            self._u = self._rng.random(max(self._block, k))
            self._ui = 0
        out = self._u[self._ui : self._ui + k]
        self._ui += k
        return out

    def normals(self, k: int) -> npt.NDArray[np.float64]:
        """``k`` N(0, 1) draws (a view; valid until the next call)."""
        if self._ni + k > self._n.shape[0]:
            self._n = self._rng.standard_normal(max(self._block, k))
            self._ni = 0
        out = self._n[self._ni : self._ni + k]
        self._ni += k
        return out

    def normal(self) -> float:
        """One N(0, 1) draw."""
        if self._ni >= self._n.shape[0]:
            self._n = self._rng.standard_normal(self._block)
            self._ni = 0
        v = float(self._n[self._ni])
        self._ni += 1
        return v


class Drive:
    """Mutable drive state: true pose, axis velocities and targets, encoders, battery.

    ``rng`` is the robot's seeded random source (shared with the sensors, so one seed fixes a run).
    """

    def __init__(
        self,
        packed: PackedWorld,
        start: tuple[float, float, float],
        params: DriveParams,
        battery: BatteryParams,
        rng: RandomBlock,
    ) -> None:
        self._packed = packed
        self.params = params
        self.battery_params = battery
        self._rng = rng
        self.x_m, self.y_m, self.theta_rad = start
        self.v_mps = 0.0
        self.w_radps = 0.0
        self.target = [0.0, 0.0]
        self.accel = [params.max_trans_accel_mps2, params.max_rot_accel_radps2]
        self.brake = False
        self.enc_trans_m = 0.0
        self.enc_rot_rad = 0.0
        self.measured = (0.0, 0.0)
        self.soc = battery.initial_soc
        self.current_a = battery.idle_a
        self.collided = False  # whether the last step was cut short by a contact
        self.bumpers = (0, 0)
        self._clearance_now = self._clear(self.x_m, self.y_m)  # clearance of the current pose
        self._update_bumpers()

    # -- commands ------------------------------------------------------------------------------------------------
    def set_axis_target(self, axis: int, velocity: float, acceleration: float) -> None:
        """Target velocity (signed, clamped to the drive's speed limit) and ramp (|accel|, capped)."""
        if axis not in (0, 1):
            raise ValueError(f"axis must be 0 (translation) or 1 (rotation), got {axis}")
        vmax = self.params.max_trans_speed_mps if axis == 0 else self.params.max_rot_speed_radps
        amax = self.params.max_trans_accel_mps2 if axis == 0 else self.params.max_rot_accel_radps2
        if not (math.isfinite(velocity) and math.isfinite(acceleration)):
            raise ValueError(f"velocity and acceleration must be finite, got {velocity}, {acceleration}")
        self.target[axis] = max(-vmax, min(vmax, velocity))
        a = abs(acceleration)
        # an acceleration of 0 would never move; treat it as "the drive's default ramp"
        self.accel[axis] = amax if a == 0.0 else min(a, amax)

    # -- physics -------------------------------------------------------------------------------------------------
    def _clear(self, x: float, y: float) -> float:
        d, _, _ = clearance(x, y, self._packed.segs, self._packed.cyls)
        return float(d)

    def step(self, dt_s: float) -> None:
        """Advance ``dt_s`` seconds (> 0)."""
        if dt_s <= 0.0:
            raise ValueError(f"dt_s must be > 0, got {dt_s}")
        p = self.params
        v0, w0 = self.v_mps, self.w_radps
        if self.brake:
            v0 = w0 = v1 = w1 = 0.0  # the brake holds the wheels at once
        else:
            v1 = _ramp(v0, self.target[0], self.accel[0] * dt_s)
            w1 = _ramp(w0, self.target[1], self.accel[1] * dt_s)
        ds = 0.5 * (v0 + v1) * dt_s
        dth = 0.5 * (w0 + w1) * dt_s
        heading_mid = self.theta_rad + 0.5 * (dth - p.drift_rad_per_m * ds)
        nx = self.x_m + ds * math.cos(heading_mid)
        ny = self.y_m + ds * math.sin(heading_mid)
        self.collided = False
        if ds != 0.0:
            r = p.body_radius_m
            c0 = self._clearance_now
            c1 = self._clear(nx, ny)
            if c1 < r and c1 < c0:
                # cut the step at the contact: largest fraction keeping the body clear (no search when
                # already touching: the robot pushing against a wall stays put)
                lo, hi = 0.0, 1.0
                for _ in range(12 if c0 > r + 5e-4 else 0):
                    mid = 0.5 * (lo + hi)
                    cm = self._clear(self.x_m + mid * (nx - self.x_m), self.y_m + mid * (ny - self.y_m))
                    if cm >= r or cm >= c0:
                        lo = mid
                    else:
                        hi = mid
                ds *= lo
                nx = self.x_m + lo * (nx - self.x_m)
                ny = self.y_m + lo * (ny - self.y_m)
                v1 = 0.0
                self.collided = True
                c1 = self._clear(nx, ny)
            self._clearance_now = c1
        self.x_m, self.y_m = nx, ny
        self.theta_rad = math.remainder(self.theta_rad + dth - p.drift_rad_per_m * ds, 2.0 * math.pi)
        self.v_mps, self.w_radps = v1, w1
        # encoders: the wheel motion, noisy; they never see the floor's drift
        et = ds * (1.0 + p.enc_trans_scale_error)
        er = dth
        if ds != 0.0:
            et += p.enc_trans_noise_m_per_sqrt_m * math.sqrt(abs(ds)) * self._rng.normal()
        if dth != 0.0:
            er += p.enc_rot_noise_rad_per_sqrt_rad * math.sqrt(abs(dth)) * self._rng.normal()
        self.enc_trans_m += et
        self.enc_rot_rad += er
        # the motor controller's speed estimate: the wheel speed (position noise is a random walk and
        # would blow up when differenced over a short step)
        self.measured = (v1 * (1.0 + p.enc_trans_scale_error), w1)
        self._update_bumpers()
        self._drain(dt_s, v1, w1, abs(v1 - v0) / dt_s)

    def _update_bumpers(self) -> None:
        if self._clearance_now >= self.params.body_radius_m + self.params.contact_eps_m:
            self.bumpers = (0, 0)
            return
        angles = contact_angles(
            self.x_m, self.y_m, self.params.body_radius_m + self.params.contact_eps_m,
            self._packed.segs, self._packed.cyls,
        )
        self.bumpers = bumper_bits(angles - self.theta_rad) if angles.size else (0, 0)

    def _drain(self, dt_s: float, v: float, w: float, accel: float) -> None:
        b = self.battery_params
        self.current_a = b.idle_a + b.a_per_mps * abs(v) + b.a_per_radps * abs(w) + b.a_per_mps2 * accel
        self.soc = max(0.0, self.soc - self.current_a * dt_s / 3600.0 / b.capacity_ah)

    @property
    def clearance_m(self) -> float:
        """Distance from the body centre to the nearest wall or cylinder."""
        return self._clearance_now

    @property
    def battery_v(self) -> float:
        b = self.battery_params
        return b.empty_v + (b.full_v - b.empty_v) * self.soc - self.current_a * b.internal_ohm

    def teleport(self, x_m: float, y_m: float, theta_rad: float) -> None:
        """Put the robot at a pose (tests, benchmarks); stops it. Raises ValueError if the body overlaps."""
        c = self._clear(x_m, y_m)
        if c < self.params.body_radius_m:
            raise ValueError(f"pose ({x_m:.3f}, {y_m:.3f}) overlaps an obstacle (clearance {c:.3f} m)")
        self.x_m, self.y_m, self.theta_rad = x_m, y_m, math.remainder(theta_rad, 2.0 * math.pi)
        self.v_mps = self.w_radps = 0.0
        self._clearance_now = c
        self._update_bumpers()


def _ramp(v: float, target: float, dv: float) -> float:
    if v < target:
        return min(target, v + dv)
    return max(target, v - dv)
