"""A fine search that found nothing is not run again while what it proved still holds."""

import numpy as np
from scipy import ndimage

from navsim.planner.grid import Occupancy, VoxelGrid, belief_radii
from navsim.planner.plan import plan_path
from navsim.planner.search import plan_through_or_reached

SIZE = (20.0, 20.0, 8.0)
START = np.array([3.0, 10.0, 4.0])
GOAL = np.array([17.0, 10.0, 4.0])
BODY_M = 0.5  # the drone's radius plus the tracking allowance


def wall():
    """Spheres of radius 0.5 every 3 m over the plane x = 10, each with a 2 m zone.

    Neighbours' 2.5 m zone radii overlap by far (3 m apart), the centre of four lies 2.12 m
    from each, and rows beyond the box close its edges: the wall is shut on every lattice.
    Returns (centres, radii, index of the sphere at (10, 10, 4)).
    """
    rows = [(10.0, y, z) for y in np.arange(-2.0, 23.0, 3.0) for z in np.arange(-2.0, 11.0, 3.0)]
    centres = np.array(rows)
    middle = int(np.flatnonzero(np.all(centres == (10.0, 10.0, 4.0), axis=1))[0])
    return centres, np.full(len(centres), 0.5), middle


def believed(zones_m):
    """A 2 m occupancy of the wall with believed zones ``zones_m`` (NaN: traversable)."""
    centres, radii, _ = wall()
    occupancy = Occupancy(VoxelGrid(SIZE, 2.0), centres)
    update(occupancy, zones_m)
    return occupancy


def update(occupancy, zones_m):
    _, radii, _ = wall()
    blocking, body = belief_radii(radii, np.asarray(zones_m, float), BODY_M,
                                  occupancy.grid.margin_m)  # fmt: skip
    occupancy.set(np.arange(len(radii)), blocking, body)


def plan(occupancy):
    centres, _, _ = wall()
    return plan_path(occupancy, START, GOAL, centres, goal_radius_m=1.0, fine_cells_m=(0.5,),
                     tracking_allowance_m=0.25)  # fmt: skip


def test_a_shut_wall_is_searched_once_while_zones_only_grow():
    centres, _, middle = wall()
    zones = np.full(len(centres), 2.0)
    occupancy = believed(zones)
    assert plan(occupancy) is None
    dead_end = occupancy.dead_ends[0.5]
    assert dead_end.reached.valid
    zones[middle] = 3.0  # a zone grows: the wall is only more shut
    update(occupancy, zones)
    assert plan(occupancy) is None
    # no search has run on that lattice since: the same proof answered
    assert occupancy.dead_ends[0.5] is dead_end and dead_end.reached.valid


def test_a_zone_that_shrinks_or_goes_is_searched_again_and_the_gap_is_flown():
    centres, _, middle = wall()
    zones = np.full(len(centres), 2.0)
    occupancy = believed(zones)
    assert plan(occupancy) is None
    zones[middle] = np.nan  # now traversable: a 3 m hole with 2.5 m zones either side of it
    update(occupancy, zones)
    flown = plan(occupancy)
    assert flown is not None and flown.guard_zones
    # the plan goes through the hole, keeping every believed zone (exact geometry)
    chain = flown.waypoints_m
    t = np.linspace(0.0, 1.0, 200)[:, None, None]
    points = (chain[:-1] + t * (chain[1:] - chain[:-1])).reshape(-1, 3)
    others = np.delete(np.arange(len(centres)), middle)
    gaps = np.linalg.norm(points[:, None] - centres[others][None], axis=-1) - 2.5
    assert gaps.min() >= -1e-9


def test_the_proof_lapses_when_another_search_of_that_size_runs():
    centres, _, _ = wall()
    occupancy = believed(np.full(len(centres), 2.0))
    assert plan(occupancy) is None
    dead_end = occupancy.dead_ends[0.5]
    other = believed(np.full(len(centres), 2.0))
    assert plan(other) is None  # its own search overwrote the shared workspace
    assert not dead_end.reached.valid
    assert plan(occupancy) is None
    assert occupancy.dead_ends[0.5] is not dead_end  # searched again, a new proof


def test_an_exhausted_search_reached_exactly_the_sources_component():
    rng = np.random.default_rng(3)
    blocked = rng.random((12, 10, 8)) < 0.35
    blocked[6] = True  # a wall: the goal beyond it is out of reach
    blocked[0, 0, 0] = blocked[11, 9, 7] = False
    labels, _ = ndimage.label(~blocked, structure=np.ones((3, 3, 3)))  # 26-connected
    result, reached = plan_through_or_reached(blocked, np.zeros((1, 3), int), np.zeros(1),
                                              np.array([11, 9, 7]))  # fmt: skip
    assert result is None and reached is not None
    mine = labels == labels[0, 0, 0]
    assert 10 < mine.sum() < (~blocked).sum()
    assert reached.holds(np.argwhere(mine))
    assert not any(reached.holds(cell[None]) for cell in np.argwhere(~mine))


def test_a_search_cut_short_proves_nothing():
    blocked = np.zeros((10, 10, 10), dtype=bool)
    blocked[5] = True  # a wall: the goal is out of reach
    result, reached = plan_through_or_reached(blocked, np.zeros((1, 3), int), np.zeros(1),
                                              np.array([9, 9, 9]), max_expansions=10)  # fmt: skip
    assert result is None and reached is None
