import numpy as np

from navsim.planner.grid import Occupancy, VoxelGrid
from navsim.planner.plan import plan_path, way_out
from navsim.planner.shorten import segment_clearance


def occupancy_of(centres, keep_m, size=(40.0, 40.0, 20.0)):
    grid = VoxelGrid(size, 2.0)
    occupancy = Occupancy(grid, np.array(centres, dtype=float))
    occupancy.set(np.arange(len(centres)), np.array(keep_m, dtype=float) + grid.margin_m)
    return occupancy


def test_plan_starts_at_the_drone_and_ends_at_the_goal():
    occupancy = occupancy_of([[20.0, 20.0, 10.0]], [5.0])
    start, goal = np.array([3.3, 20.0, 10.0]), np.array([37.0, 20.5, 10.0])
    plan = plan_path(occupancy, start, goal, occupancy._centres)
    np.testing.assert_array_equal(plan.waypoints_m[0], start)
    np.testing.assert_array_equal(plan.waypoints_m[-1], goal)
    assert plan.escape_segments == 0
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


def test_walled_in_outside_every_zone_means_no_way_out():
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
    assert way_out(occupancy, drone, occupancy._centres) is None
    assert plan_path(occupancy, drone, np.array([38.0, 38.0, 18.0]), occupancy._centres) is None


def test_a_drone_inside_a_zone_takes_the_cheapest_way_out():
    centre = np.array([[20.0, 20.0, 10.0]])
    occupancy = occupancy_of(centre, [5.0])
    drone = np.array([22.0, 20.0, 10.0])  # 3 m deep inside
    lead = way_out(occupancy, drone, centre)
    assert lead is not None
    assert not occupancy.blocked[tuple(lead.path[-1])]
