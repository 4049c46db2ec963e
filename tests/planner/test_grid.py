import math

import numpy as np
import pytest

from navsim.planner.grid import Occupancy, VoxelGrid


def brute_force_blocked(grid, centres, radii):
    axes = [(np.arange(n) + 0.5) * grid.cell_m for n in grid.shape]
    xs, ys, zs = np.meshgrid(*axes, indexing="ij")
    points = np.stack([xs, ys, zs], axis=-1)
    blocked = np.zeros(grid.shape, dtype=bool)
    for c, r in zip(centres, radii):
        if not np.isnan(r):
            blocked |= np.linalg.norm(points - c, axis=-1) <= r
    return blocked


def test_paper_grid_shape_and_margin():
    grid = VoxelGrid((80.0, 80.0, 24.0), 2.0)
    assert grid.shape == (40, 40, 12)
    assert grid.margin_m == pytest.approx(math.sqrt(3.0))
    assert grid.cell_of(np.array([78.0, 40.0, 12.0])) == (39, 20, 6)
    assert grid.cell_of(np.array([80.0, -1.0, 24.0])) == (39, 0, 11)


def test_incremental_occupancy_equals_brute_force():
    rng = np.random.default_rng(7)
    grid = VoxelGrid((40.0, 30.0, 20.0), 2.0)
    centres = rng.uniform(-2, 42, (25, 3)) * np.array([1.0, 0.75, 0.5])
    occupancy = Occupancy(grid, centres)
    radii = np.full(25, np.nan)
    for _ in range(200):
        i = rng.integers(0, 25)
        new = np.nan if rng.random() < 0.3 else rng.uniform(0.5, 9.0)
        occupancy.set(np.array([i]), np.array([new]))
        radii[i] = new
    np.testing.assert_array_equal(occupancy.blocked, brute_force_blocked(grid, centres, radii))
    cores = radii - 0.5 * grid.margin_m
    np.testing.assert_array_equal(
        occupancy.core_blocked,
        brute_force_blocked(grid, centres, np.where(cores >= 0, cores, np.nan)),
    )
    assert occupancy.core_blocked.sum() < occupancy.blocked.sum()
    assert not (occupancy.core_blocked & ~occupancy.blocked).any()


def test_set_reports_whether_any_cell_flipped():
    grid = VoxelGrid((20.0, 20.0, 20.0), 2.0)
    occupancy = Occupancy(grid, np.array([[10.0, 10.0, 10.0], [10.5, 10.0, 10.0]]))
    assert occupancy.set(np.array([0]), np.array([4.0]))
    # a second, smaller sphere inside the first blocks nothing new
    assert not occupancy.set(np.array([1]), np.array([2.0]))
    # removing the big one still leaves the small one's cells blocked
    assert occupancy.set(np.array([0]), np.array([np.nan]))
    assert occupancy.blocked.any()
    assert not occupancy.set(np.array([0]), np.array([np.nan]))
    # a sphere wholly outside the grid flips nothing
    far = Occupancy(grid, np.array([[100.0, 100.0, 100.0]]))
    assert not far.set(np.array([0]), np.array([3.0]))


def test_every_point_of_a_free_cell_keeps_the_uninflated_distance():
    rng = np.random.default_rng(3)
    grid = VoxelGrid((30.0, 30.0, 30.0), 2.0)
    centres = rng.uniform(0, 30, (12, 3))
    keep = rng.uniform(1.0, 6.0, 12)  # clearance + object radius
    occupancy = Occupancy(grid, centres)
    occupancy.set(np.arange(12), keep + grid.margin_m)
    free = np.argwhere(~occupancy.blocked)
    points = (free[rng.integers(0, len(free), 20000)] + rng.random((20000, 3))) * grid.cell_m
    distance = np.linalg.norm(points[:, None, :] - centres[None], axis=-1)
    assert np.all(distance >= keep[None, :] - 1e-12)
