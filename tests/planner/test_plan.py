import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from navsim.geometry import segment_clearance, segment_deepening
from navsim.planner.grid import Occupancy, VoxelGrid
from navsim.planner.plan import plan_path
from navsim.planner.search import escape

BODY_M = 0.5  # drone radius 0.25 + tracking allowance 0.25


def occupancy_of(centres, keep_m, radii=None, size=(40.0, 40.0, 20.0)):
    """Spheres that keep ``keep_m`` (clearance + radius); with ``radii`` they are obstacles."""
    grid = VoxelGrid(size, 2.0)
    occupancy = Occupancy(grid, np.array(centres, dtype=float))
    body = None if radii is None else np.array(radii, dtype=float) + BODY_M
    occupancy.set(np.arange(len(centres)), np.array(keep_m, dtype=float) + grid.margin_m, body)
    return occupancy


def flown_part(waypoints, goal, goal_radius):
    """The chain up to the first waypoint inside the goal ball: what can be flown."""
    for k, point in enumerate(waypoints):
        if np.linalg.norm(point - goal) <= goal_radius:
            return waypoints[: k + 1]
    return waypoints


def assert_keeps_bodies(waypoints, centres, bodies):
    for a, b in zip(waypoints[:-1], waypoints[1:]):
        assert segment_deepening(a, b, centres, bodies) >= -1e-9, (a, b)


def test_plan_starts_at_the_drone_and_ends_at_the_goal():
    occupancy = occupancy_of([[20.0, 20.0, 10.0]], [5.0])
    start, goal = np.array([3.3, 20.0, 10.0]), np.array([37.0, 20.5, 10.0])
    plan = plan_path(occupancy, start, goal, occupancy._centres)
    np.testing.assert_array_equal(plan.waypoints_m[0], start)
    np.testing.assert_array_equal(plan.waypoints_m[-1], goal)
    assert plan.escape_segments == 0 and plan.reaches_goal
    cores = occupancy.blocking_radius_m - occupancy.grid.margin_m
    for a, b in zip(plan.waypoints_m[:-1], plan.waypoints_m[1:]):
        assert segment_clearance(a, b, occupancy._centres, cores) >= 0


def test_a_drone_near_a_zone_leaves_without_entering_it():
    centre = np.array([[20.0, 20.0, 10.0]])
    occupancy = occupancy_of(centre, [5.0])
    drone = np.array([25.3, 20.0, 10.0])  # 0.3 m outside the 5 m sphere, in a blocked cell
    assert occupancy.blocked[occupancy.grid.cell_of(drone)]
    plan = plan_path(occupancy, drone, np.array([38.0, 20.0, 10.0]), centre)
    assert plan.escape_segments >= 1
    for a, b in zip(plan.waypoints_m[:-1], plan.waypoints_m[1:]):
        assert segment_clearance(a, b, centre, np.array([5.0])) >= 0


def test_walled_in_outside_every_zone_means_no_plan():
    # a shell of spheres around the drone: it sits between them, outside each, but every way
    # out of the blocked region would cross a zone
    shell = [
        [20.0 + 7.5 * dx, 20.0 + 7.5 * dy, 10.0 + 7.5 * dz]
        for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)
        if (dx, dy, dz) != (0, 0, 0)
    ]  # fmt: skip
    occupancy = occupancy_of(shell, [5.0] * len(shell))
    drone = np.array([20.0, 20.0, 10.0])
    cores = occupancy.blocking_radius_m - occupancy.grid.margin_m
    assert segment_clearance(drone, drone, occupancy._centres, cores) > 0
    assert plan_path(occupancy, drone, np.array([38.0, 38.0, 18.0]), occupancy._centres) is None


def test_a_drone_inside_a_zone_leaves_it_and_plans_on():
    centre = np.array([[20.0, 20.0, 10.0]])
    occupancy = occupancy_of(centre, [5.0], radii=[1.0])
    drone = np.array([22.0, 20.0, 10.0])  # 3 m deep inside the zone
    goal = np.array([38.0, 20.0, 10.0])
    plan = plan_path(occupancy, drone, goal, centre)
    assert plan.reaches_goal and plan.escape_segments >= 1
    # the way out heads away from the centre: straight toward the goal
    exit_point = plan.waypoints_m[plan.escape_segments]
    assert np.linalg.norm(exit_point - centre[0]) >= 5.0
    assert exit_point[0] > drone[0]


def trap_world():
    """A label flip has put the drone inside a 12 m zone (sphere A, radius 1) and inside the
    3 m zone of sphere B (radius 1), whose body lies on the straight, cheapest way out."""
    centres = np.array([[16.0, 20.0, 10.0], [23.0, 20.0, 10.0]])
    occupancy = occupancy_of(centres, [13.0, 4.0], radii=[1.0, 1.0])
    drone = np.array([20.0, 20.0, 10.0])  # 4 m from A, 3 m from B's centre (2 m from its surface)
    goal = np.array([38.0, 20.0, 10.0])
    return occupancy, centres, drone, goal


def test_the_way_out_of_a_trap_keeps_the_body_of_the_sphere_in_its_way():
    occupancy, centres, drone, goal = trap_world()
    bodies = occupancy.body_radius_m
    np.testing.assert_allclose(bodies, [1.5, 1.5])
    # without the body constraint the cheapest way out runs through B
    blind = escape(
        occupancy.blocked, np.array([occupancy.grid.cell_of(drone)]), np.zeros(1), cell_m=2.0
    )
    chain = np.vstack([drone, occupancy.grid.centres_of(blind.path)])
    assert min(segment_clearance(a, b, centres[1:], np.array([1.0])) for a, b in
               zip(chain[:-1], chain[1:])) < BODY_M  # fmt: skip
    plan = plan_path(occupancy, drone, goal, centres, goal_radius_m=2.0)
    assert plan is not None and plan.reaches_goal and plan.escape_segments >= 1
    assert_keeps_bodies(flown_part(plan.waypoints_m, goal, 2.0), centres, bodies)
    # and it does get past B on the goal's side
    assert plan.waypoints_m[-1][0] == goal[0]


def test_no_way_out_that_keeps_the_bodies_means_no_plan():
    # the drone inside a 12 m zone (soft on its way out), caged by 26 bodies 3 m around it
    directions = np.array(
        [d for d in itertools.product((-1, 0, 1), repeat=3) if d != (0, 0, 0)], dtype=float
    )
    drone = np.array([21.0, 21.0, 11.0])
    cage = drone + 3.0 * directions / np.linalg.norm(directions, axis=1)[:, None]
    centres = np.vstack([[17.0, 21.0, 11.0], cage])
    occupancy = occupancy_of(centres, [13.0] + [3.8] * 26, radii=[1.0] + [0.8] * 26)
    goal = np.array([38.0, 20.0, 10.0])
    assert plan_path(occupancy, drone, goal, centres) is None
    # the zone alone would not stop it
    alone = occupancy_of(centres[:1], [13.0], radii=[1.0])
    assert plan_path(alone, drone, goal, centres[:1]) is not None


def test_inside_a_zone_with_no_way_on_the_drone_still_leaves_it():
    # the goal sealed off by a wall of 12 m zones; the drone starts inside one of them
    wall = [[30.0, y, z] for y in range(0, 41, 6) for z in (0.0, 8.0, 16.0)]
    centres = np.array(wall + [[12.0, 20.0, 10.0]])
    occupancy = occupancy_of(centres, [13.0] * len(centres), radii=[1.0] * len(centres))
    drone = np.array([16.0, 20.0, 10.0])  # 4 m from the last sphere's centre
    plan = plan_path(occupancy, drone, np.array([38.0, 20.0, 10.0]), centres)
    assert plan is not None and not plan.reaches_goal
    end = plan.waypoints_m[-1]
    assert not occupancy.blocked[occupancy.grid.cell_of(end)]
    assert_keeps_bodies(plan.waypoints_m, centres, occupancy.body_radius_m)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_every_plan_keeps_the_body_constraint_in_random_beliefs(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(5, 40))
    centres = rng.uniform([0, 0, 0], [40, 40, 20], (n, 3))
    radii = rng.uniform(0.5, 1.5, n)
    keep = radii + rng.choice([3.0, 12.0], n)
    occupancy = occupancy_of(centres, keep, radii=radii)
    bodies = occupancy.body_radius_m
    goal = np.array([38.0, 20.0, 10.0])
    for _ in range(5):
        drone = rng.uniform([1, 1, 1], [39, 39, 19])
        if np.any(np.linalg.norm(centres - drone, axis=1) < bodies):
            continue  # a drone inside a body has already collided
        plan = plan_path(occupancy, drone, goal, centres, goal_radius_m=2.0)
        if plan is not None:
            assert_keeps_bodies(flown_part(plan.waypoints_m, goal, 2.0), centres, bodies)
