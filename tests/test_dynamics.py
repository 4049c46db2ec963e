import math

import numpy as np
import pytest
from conftest import make_world

from navsim.config import DroneConfig, PlannerConfig
from navsim.dynamics import (
    CONTACT_MARGIN_M,
    PathTracker,
    clip_norm,
    min_time_to_cover,
    stopping_distance,
)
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


def test_stopping_distance_matches_the_brake_law_flown_in_mujoco():
    drone = DroneConfig(integrator="rk4")
    physics = Physics(make_world([]), drone)
    tracker = PathTracker(drone, PlannerConfig())
    for speed in (0.3, 1.0, 2.7, 4.0):
        physics.reset(np.array([10.0, 40.0, 12.0]), np.array([speed, 0.0, 0.0]))
        for _ in range(20):
            physics.step(tracker.brake_command(physics.velocity_mps))
        travelled = physics.position_m[0] - 10.0
        assert stopping_distance(speed, drone) == pytest.approx(travelled, abs=1e-9)
        v2a = speed**2 / (2 * drone.max_accel_mps2)
        assert v2a <= travelled <= v2a + drone.max_accel_mps2 * drone.dt_s**2 / 8 + 1e-12


def test_the_guard_stops_short_of_a_believed_body_the_path_runs_through():
    drone = DroneConfig()
    world = make_world([((20.0, 40.0, 12.0), 1.0, 0)])  # an id sphere on the path
    tracker = PathTracker(drone, PlannerConfig())
    bodies = (world.centres_m, world.radii_m + drone.radius_m + CONTACT_MARGIN_M)
    for guarded in (False, True):
        physics = Physics(world, drone)
        physics.reset(np.array([2.0, 40.0, 12.0]))
        tracker.set_path(np.array([[2.0, 40.0, 12.0], [40.0, 40.0, 12.0]]))
        contact = False
        for _ in range(100):
            p, v = physics.position_m, physics.velocity_mps
            accel = tracker.command(p, v, bodies if guarded else None)
            contact |= physics.step(accel).contact_object >= 0
            if contact:
                break
        gap = np.linalg.norm(physics.position_m - world.centres_m[0]) - 1.0 - drone.radius_m
        if guarded:
            assert not contact and 0 < gap < 0.3 and tracker.guard_brakes > 0
        else:
            assert contact


def test_a_randomized_drive_through_believed_bodies_never_touches_one():
    drone = DroneConfig()
    rng = np.random.default_rng(7)
    centres = rng.uniform([10, 10, 4], [70, 70, 20], (25, 3))
    radii = rng.uniform(0.5, 1.5, 25)
    world = make_world([(c, r, 1) for c, r in zip(centres, radii)])
    physics = Physics(world, drone)
    tracker = PathTracker(drone, PlannerConfig())
    bodies = (world.centres_m, radii + drone.radius_m + CONTACT_MARGIN_M)
    physics.reset(np.array([2.0, 2.0, 2.0]))
    closest = np.inf
    for step in range(4000):
        if step % 60 == 0:  # straight at a random body, or through a random point
            here = physics.position_m
            target = centres[rng.integers(25)] if rng.random() < 0.7 else rng.uniform(0, 80, 3)
            tracker.set_path(np.vstack([here, target + (target - here)]))
        record = physics.step(tracker.command(physics.position_m, physics.velocity_mps, bodies))
        assert record.contact_object < 0, step
        gaps = np.linalg.norm(record.positions_m[:, None] - centres[None], axis=2) - radii
        closest = min(closest, float(gaps.min()))
    assert drone.radius_m < closest < drone.radius_m + 0.5  # it came close, never touched
    assert tracker.guard_brakes > 100


def test_guards_looking_through_the_spatial_index_give_the_commands_of_testing_every_body():
    from navsim.config import ScoringConfig, WorldConfig
    from navsim.world import generate_world

    size = (150.0, 150.0, 30.0)
    config = WorldConfig(size_m=size, start_m=(2.0, 75.0, 15.0), goal_m=(148.0, 75.0, 15.0))
    world = generate_world(config, ScoringConfig(), 1500, 7)
    assert not world.index.whole
    rng = np.random.default_rng(3)
    believed = rng.random(world.n_objects) < 0.5
    bodies = np.where(believed, world.radii_m + 0.25 + CONTACT_MARGIN_M, np.nan)
    zones = np.where(believed, world.radii_m + rng.choice([3.0, 12.0], world.n_objects), np.nan)
    reach = float(np.nanmax(zones))
    drone, planner = DroneConfig(), PlannerConfig()
    near, every = PathTracker(drone, planner, world.index), PathTracker(drone, planner)
    for _ in range(3000):
        p = rng.uniform(0.0, 1.0, 3) * np.array(size)
        gaps = np.linalg.norm(world.centres_m - p, axis=1) - bodies
        if np.nanmin(gaps) < 0.0:
            continue
        v = rng.normal(0.0, 2.0, 3)
        v *= min(1.0, 3.9 / np.linalg.norm(v))
        chain = np.vstack([p, p + np.cumsum(rng.normal(0.0, 4.0, (3, 3)), axis=0)])
        careful = int(rng.integers(0, 3))
        for tracker in (near, every):
            tracker.set_path(chain, careful_segments=careful)
        a = near.command(p, v, (world.centres_m, bodies), zones, reach)
        b = every.command(p, v, (world.centres_m, bodies), zones)
        np.testing.assert_array_equal(a, b)
        a = near.brake_command(v, p, (world.centres_m, bodies), zones, reach)
        b = every.brake_command(v, p, (world.centres_m, bodies), zones)
        np.testing.assert_array_equal(a, b)
    assert near.guard_brakes == every.guard_brakes > 10
    assert near.zone_brakes == every.zone_brakes > 10
