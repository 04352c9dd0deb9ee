"""Drive physics: acceleration limits, rotation in place, collisions and bumpers, odometry drift, battery."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from drivers.sim.physics import DriveParams, bumper_bits
from drivers.sim.robot import SimParams, SimRobot
from drivers.sim.world import Cylinder, Wall, World, load_world

BODY = 0.178


def big_room(*extra: Wall, cylinders: tuple[Cylinder, ...] = ()) -> World:
    room = Wall(points=((-20.0, -20.0), (20.0, -20.0), (20.0, 20.0), (-20.0, 20.0)), closed=True,
                material="smooth")
    return World(name="big", start=(0.0, 0.0, 0.0), walls=(room, *extra), cylinders=cylinders)


def run(r: SimRobot, seconds: float, dt: float = 0.01) -> None:
    for _ in range(round(seconds / dt)):
        r.step(dt)


def test_translation_ramps_at_the_commanded_acceleration() -> None:
    r = SimRobot(big_room(), seed=0)
    r.set_axis_target(0, 0.5, 0.5)
    run(r, 0.5)
    assert r.measured_velocity[0] == pytest.approx(0.25, abs=0.01)
    run(r, 1.0)
    assert r.measured_velocity[0] == pytest.approx(0.5, abs=0.01)
    x, _, _ = r.true_pose()
    # 1 s ramp (0.25 m) then 0.5 s at 0.5 m/s, minus a little for the drift's curvature
    assert x == pytest.approx(0.25 + 0.25, abs=0.01)
    assert r.time_s == pytest.approx(1.5)


def test_acceleration_is_capped_per_axis() -> None:
    params = SimParams(drive=DriveParams(max_trans_accel_mps2=0.2, max_rot_accel_radps2=0.5))
    r = SimRobot(big_room(), params, seed=0)
    r.set_axis_target(0, 1.0, 10.0)
    r.set_axis_target(1, 1.0, 10.0)
    run(r, 1.0)
    v, w = r.measured_velocity
    assert v == pytest.approx(0.2, abs=0.01)
    assert w == pytest.approx(0.5, abs=0.01)


def test_rotation_in_place_does_not_translate() -> None:
    r = SimRobot(big_room(), seed=0)
    r.set_axis_target(1, 1.0, 3.0)
    run(r, 2.0)
    x, y, th = r.true_pose()
    assert math.hypot(x, y) < 1e-12
    # 1/3 s ramp at 3 rad/s^2, then 1 rad/s; the true heading is exact, the encoders carry noise
    # (sigma 0.005 * sqrt(0.01 rad) per step, ~0.007 rad over 200 steps)
    assert th == pytest.approx(2.0 - 1.0 / 6.0, abs=1e-3)  # (the ramp ends mid-step)
    assert r.encoder_rotation_rad == pytest.approx(2.0 - 1.0 / 6.0, abs=0.04)


def test_brake_holds_the_wheels() -> None:
    r = SimRobot(big_room(), seed=0)
    r.set_axis_target(0, 0.5, 1.0)
    run(r, 1.0)
    r.brake = True
    r.step(0.01)
    assert r.measured_velocity == (0.0, 0.0)
    x0 = r.true_pose()[0]
    run(r, 1.0)
    assert r.true_pose()[0] == x0
    r.brake = False
    run(r, 0.5)
    assert r.measured_velocity[0] > 0.3


def test_collision_stops_the_robot_at_contact_and_presses_the_front_bumper() -> None:
    w = big_room(Wall(points=((2.0, -3.0), (2.0, 3.0)), closed=False, material="styrofoam"))
    r = SimRobot(w, seed=0)
    assert r.bumper_panels() == (0, 0)
    r.set_axis_target(0, 0.6, 1.0)
    collided = False
    for _ in range(1000):
        r.step(0.01)
        collided = collided or r.collided
    x, _, _ = r.true_pose()
    assert collided
    assert 2.0 - BODY - 0.002 <= x <= 2.0 - BODY + 1e-9  # stopped at contact, never through
    assert r.measured_velocity[0] == 0.0
    front, rear = r.bumper_panels()
    assert front == 0b0110 and rear == 0  # head-on: the two middle sectors (+22.5 and -22.5 deg)
    assert r.true_free_travel() < 0.003
    # backing away is allowed and releases the bumper
    r.set_axis_target(0, -0.3, 1.0)
    run(r, 1.0)
    assert r.true_pose()[0] < x - 0.1
    assert r.bumper_panels() == (0, 0)


def test_reversing_into_a_wall_presses_the_rear_panel() -> None:
    w = big_room(Wall(points=((-1.0, -3.0), (-1.0, 3.0)), closed=False, material="smooth"))
    r = SimRobot(w, seed=0)
    r.set_axis_target(0, -0.4, 1.0)
    run(r, 4.0)
    assert r.true_pose()[0] == pytest.approx(-1.0 + BODY, abs=0.003)
    front, rear = r.bumper_panels()
    assert front == 0 and rear == 0b0110  # -157.5 and +157.5 deg sectors


def test_oblique_contact_presses_the_side_sector() -> None:
    # a cylinder 60 deg to the left of the heading
    a = math.radians(60.0)
    c = Cylinder(center=(0.5 * math.cos(a), 0.5 * math.sin(a)), radius=0.5 - BODY - 0.001, material="smooth")
    r = SimRobot(big_room(cylinders=(c,)), seed=0)
    assert r.bumper_panels() == (0b0001, 0)  # the +67.5 deg sector only


def test_bumper_bits_layout() -> None:
    assert bumper_bits(np.radians([67.5])) == (0b0001, 0)
    assert bumper_bits(np.radians([-67.5])) == (0b1000, 0)
    assert bumper_bits(np.radians([-112.5])) == (0, 0b0001)
    assert bumper_bits(np.radians([112.5])) == (0, 0b1000)
    assert bumper_bits(np.radians([180.0])) == (0, 0b0110)
    assert bumper_bits(np.radians([0.0, 90.0])) == (0b0111, 0b1000)


def test_collision_with_a_cylinder_stops_the_robot() -> None:
    r = SimRobot(big_room(cylinders=(Cylinder(center=(1.5, 0.0), radius=0.2, material="smooth"),)), seed=0)
    r.set_axis_target(0, 0.5, 1.0)
    run(r, 5.0)
    x, y, _ = r.true_pose()
    assert math.hypot(x - 1.5, y) == pytest.approx(0.2 + BODY, abs=0.003)
    assert r.bumper_panels()[0] != 0


def _integrate_encoders(r: SimRobot, seconds: float, dt: float = 0.01) -> tuple[float, float, float]:
    """Dead reckoning from the encoder increments, starting at the robot's true start pose."""
    x, y, th = r.true_pose()
    t_prev, r_prev = r.encoder_translation_m, r.encoder_rotation_rad
    for _ in range(round(seconds / dt)):
        r.step(dt)
        dt_m = r.encoder_translation_m - t_prev
        dr = r.encoder_rotation_rad - r_prev
        t_prev, r_prev = r.encoder_translation_m, r.encoder_rotation_rad
        mid = th + 0.5 * dr
        x += dt_m * math.cos(mid)
        y += dt_m * math.sin(mid)
        th += dr
    return x, y, th


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_true_path_veers_right_of_the_encoder_path(seed: int) -> None:
    r = SimRobot(big_room(), seed=seed)
    r.set_pose(-5.0, 0.0, math.radians(30.0))
    r.set_axis_target(0, 0.5, 1.0)
    ex, ey, eth = _integrate_encoders(r, 6.0)  # about 2.75 m
    tx, ty, tth = r.true_pose()
    # express the true position in the encoder pose's frame: right of the heading = negative lateral offset
    lateral = -(tx - ex) * math.sin(eth) + (ty - ey) * math.cos(eth)
    assert lateral < -0.02
    assert math.remainder(tth - eth, 2 * math.pi) < -0.03  # the true heading turned right too
    # the drift is slow: a few centimetres over a few metres
    assert lateral > -0.3


def test_no_drift_means_paths_agree() -> None:
    params = SimParams(drive=replace(DriveParams(), drift_rad_per_m=0.0, enc_trans_noise_m_per_sqrt_m=0.0,
                                     enc_rot_noise_rad_per_sqrt_rad=0.0))
    r = SimRobot(big_room(), params, seed=0)
    r.set_axis_target(0, 0.5, 1.0)
    r.set_axis_target(1, 0.2, 1.0)
    ex, ey, eth = _integrate_encoders(r, 4.0)
    tx, ty, tth = r.true_pose()
    assert math.hypot(tx - ex, ty - ey) < 1e-3
    assert math.remainder(tth - eth, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_battery_drains_faster_under_load_and_sags() -> None:
    idle = SimRobot(big_room(), seed=0)
    moving = SimRobot(big_room(), seed=0)
    v0 = idle.battery_v
    moving.set_axis_target(1, 2.0, 3.0)
    run(idle, 60.0, dt=0.1)
    run(moving, 60.0, dt=0.1)
    assert idle.battery_v < v0
    assert moving.battery_v < idle.battery_v
    # once the load stops, the voltage recovers the sag (but not the charge drawn)
    sagging = moving.battery_v
    moving.set_axis_target(1, 0.0, 3.0)
    run(moving, 2.0, dt=0.1)
    assert sagging < moving.battery_v < v0
    loaded = SimRobot(big_room(), seed=0)
    loaded.set_axis_target(1, 2.0, 3.0)
    run(loaded, 2.0, dt=0.1)
    still = SimRobot(big_room(), seed=0)
    run(still, 2.0, dt=0.1)
    assert loaded.battery_v < still.battery_v - 0.1  # I*R sag while the motors draw current


def test_seeded_runs_are_identical() -> None:
    def trace(seed: int) -> list[float]:
        r = SimRobot(load_world("bu-lab"), seed=seed)
        r.set_axis_target(0, 0.4, 1.0)
        r.set_axis_target(1, 0.3, 1.0)
        out: list[float] = []
        for i in range(200):
            r.step(0.02)
            out += [r.encoder_translation_m, r.encoder_rotation_rad, *r.true_pose()]
            s = r.fire_sonar(i % 16)
            out.append(-1.0 if s is None else s)
            out += [float(v) for v in r.ir_values()]
        return out

    assert trace(7) == trace(7)
    assert trace(7) != trace(8)


def test_ground_truth_distance_ahead() -> None:
    w = big_room(Wall(points=((3.0, -3.0), (3.0, 3.0)), closed=False, material="smooth"))
    r = SimRobot(w, seed=0)
    assert r.true_distance_ahead() == pytest.approx(3.0 - BODY)
    assert r.true_incidence_ahead() == pytest.approx(0.0, abs=1e-9)
    r.set_pose(0.0, 0.0, math.radians(30.0))
    assert r.true_distance_ahead() == pytest.approx(3.0 / math.cos(math.radians(30.0)) - BODY)
    assert r.true_incidence_ahead() == pytest.approx(math.radians(30.0))
    assert r.true_free_travel() < r.true_distance_ahead()  # the body's flank meets a slanted wall first


def test_free_travel_is_the_swept_disk_distance() -> None:
    w = big_room(Wall(points=((3.0, -3.0), (3.0, 3.0)), closed=False, material="smooth"))
    r = SimRobot(w, seed=0)
    assert r.true_free_travel() == pytest.approx(3.0 - BODY)
    r.set_pose(0.0, 0.0, math.radians(30.0))
    # a slanted wall meets the flank first: the centre needs to come within BODY of the wall plane
    assert r.true_free_travel() == pytest.approx((3.0 - BODY) / math.cos(math.radians(30.0)))
    # a wall end (vertex) beside the path: the disk grazes it
    w2 = big_room(Wall(points=((2.0, 0.1), (2.0, 3.0)), closed=False, material="smooth"))
    r2 = SimRobot(w2, seed=0)
    assert r2.true_free_travel() == pytest.approx(2.0 - math.sqrt(BODY**2 - 0.1**2))
    # a cylinder ahead
    r3 = SimRobot(big_room(cylinders=(Cylinder(center=(2.0, 0.0), radius=0.3, material="smooth"),)), seed=0)
    assert r3.true_free_travel() == pytest.approx(2.0 - 0.3 - BODY)
    # driving that far stops at exactly that contact (no floor drift: it would veer away from the wall end)
    r2 = SimRobot(w2, SimParams(drive=replace(DriveParams(), drift_rad_per_m=0.0)), seed=0)
    r2.set_axis_target(0, 0.5, 1.0)
    run(r2, 8.0)
    assert r2.true_pose()[0] == pytest.approx(2.0 - math.sqrt(BODY**2 - 0.1**2), abs=0.003)
    assert r2.bumper_panels()[0] & 0b0010  # the +22.5 deg sector (contact about 34 deg left)


def test_set_pose_rejects_overlap_and_axis_validation() -> None:
    r = SimRobot(big_room(Wall(points=((1.0, -1.0), (1.0, 1.0)), closed=False, material="smooth")), seed=0)
    with pytest.raises(ValueError, match="overlaps"):
        r.set_pose(0.9, 0.0, 0.0)
    with pytest.raises(ValueError, match="axis"):
        r.set_axis_target(2, 0.0, 0.0)
    with pytest.raises(ValueError, match="dt_s"):
        r.step(0.0)
    with pytest.raises(ValueError, match="ring_index"):
        r.fire_sonar(16)


def test_bad_parameters_raise_config_errors_naming_the_field() -> None:
    from drivers.errors import ConfigError
    from drivers.sim.physics import BatteryParams
    from drivers.sim.sonar import SonarModel

    with pytest.raises(ConfigError, match="max_trans_accel_mps2"):
        DriveParams(max_trans_accel_mps2=0.0)
    with pytest.raises(ConfigError, match="capacity_ah"):
        BatteryParams(capacity_ah=0.0)
    with pytest.raises(ConfigError, match="n_rays"):
        SonarModel(n_rays=0)
    with pytest.raises(ConfigError, match="ring_radius_m"):
        SimParams(ring_radius_m=0.0)
