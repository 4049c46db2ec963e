import math

import numpy as np
import pytest
from conftest import make_world

from navsim.config import DroneConfig, PlannerConfig
from navsim.dynamics import PathTracker, clip_norm, min_time_to_cover
from navsim.physics import Physics

TOL = 1e-9


def test_min_time_bang_coast():
    # 2.5 m/s^2 to 4 m/s takes 1.6 s over 3.2 m, then cruise
    assert min_time_to_cover(3.2, 2.5, 4.0) == pytest.approx(1.6)
    assert min_time_to_cover(74.0, 2.5, 4.0) == pytest.approx(1.6 + 70.8 / 4.0)
    assert min_time_to_cover(1.25, 2.5, 4.0) == pytest.approx(1.0)


def test_clip_norm():
    np.testing.assert_allclose(clip_norm(np.array([3.0, 4.0, 0.0]), 2.5), [1.5, 2.0, 0.0])
    np.testing.assert_array_equal(clip_norm(np.array([0.1, 0.0, 0.0]), 2.5), [0.1, 0.0, 0.0])


def test_limits_hold_at_every_substep_of_a_long_randomized_drive():
    drone = DroneConfig()
    physics = Physics(make_world([]), drone)
    tracker = PathTracker(drone, PlannerConfig())
    rng = np.random.default_rng(2024)
    physics.reset(np.array([40.0, 40.0, 12.0]))
    previous_v = physics.velocity_mps
    h = drone.physics_timestep_s
    peak_speed = peak_accel = 0.0
    flying = True
    for step in range(3000):
        if step % int(rng.integers(5, 40)) == 0:  # replan to a random chain, or hover a while
            flying = rng.random() > 0.15
            if flying:
                here = physics.position_m
                turns = rng.uniform(-15, 15, (int(rng.integers(1, 6)), 3))
                tracker.set_path(np.vstack([here, here + np.cumsum(turns, axis=0)]))
        position, velocity = physics.position_m, physics.velocity_mps
        accel = tracker.command(position, velocity) if flying else tracker.brake_command(velocity)
        record = physics.step(accel)
        for v in record.velocities_mps:
            peak_speed = max(peak_speed, float(np.linalg.norm(v)))
            peak_accel = max(peak_accel, float(np.linalg.norm(v - previous_v)) / h)
            previous_v = v
    assert peak_speed <= drone.max_speed_mps * (1 + TOL)
    assert peak_accel <= drone.max_accel_mps2 * (1 + 1e-6)
    # the limits are actually reached, so the check has teeth
    assert peak_speed > 0.99 * drone.max_speed_mps
    assert peak_accel > 0.99 * drone.max_accel_mps2


def test_tracker_brakes_to_the_end_of_a_straight_path():
    drone = DroneConfig()
    physics = Physics(make_world([]), drone)
    tracker = PathTracker(drone, PlannerConfig())
    physics.reset(np.array([2.0, 40.0, 12.0]))
    end = np.array([42.0, 40.0, 12.0])
    tracker.set_path(np.array([physics.position_m, end]))
    for _ in range(200):
        physics.step(tracker.command(physics.position_m, physics.velocity_mps))
    assert np.linalg.norm(physics.position_m - end) < 0.05
    assert np.linalg.norm(physics.velocity_mps) < 0.05


def test_brake_command_reaches_hover():
    drone = DroneConfig()
    physics = Physics(make_world([]), drone)
    tracker = PathTracker(drone, PlannerConfig())
    physics.reset(np.array([40.0, 40.0, 12.0]), np.array([4.0, 0.0, 0.0]))
    for _ in range(math.ceil(4.0 / 2.5 / drone.dt_s) + 1):
        physics.step(tracker.brake_command(physics.velocity_mps))
    assert np.linalg.norm(physics.velocity_mps) < 1e-12
    # braking from 4 m/s at 2.5 m/s^2 covers 3.2 m
    assert physics.position_m[0] - 40.0 == pytest.approx(3.2, abs=0.05)
