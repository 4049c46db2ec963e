import math
import os
from pathlib import Path

import numpy as np
import pytest

from navsim.planner.grid import Occupancy, VoxelGrid, _add_ball, _add_ball_quiet, lazy_zeros


def brute_force_blocked(grid, centres, radii):
    axes = [(np.arange(n) + 0.5) * grid.cell_m for n in grid.shape]
    xs, ys, zs = np.meshgrid(*axes, indexing="ij")
    points = np.stack([xs, ys, zs], axis=-1)
    blocked = np.zeros(grid.shape, dtype=bool)
    for c, r in zip(centres, radii):
        if not np.isnan(r):
            blocked |= np.linalg.norm(points - c, axis=-1) <= r
    return blocked


def centres_within(shape, centre, radius, cell):
    """The ball's rule per cell, in the same floating-point steps: (dx^2 + dy^2) + dz^2 <= r^2."""
    d = [(np.arange(n) + 0.5) * cell - c for n, c in zip(shape, centre)]
    across = d[0][:, None, None] * d[0][:, None, None] + d[1][None, :, None] * d[1][None, :, None]
    return across + d[2][None, None, :] * d[2][None, None, :] <= radius * radius


@pytest.mark.parametrize("cell", [0.3, 0.5, 2.0])
def test_a_ball_marks_exactly_the_cells_whose_centres_it_holds(cell):
    rng = np.random.default_rng(11)
    shape = (36, 30, 20)
    for k in range(300):
        if k % 2:  # on the lattice: centres on cell centres or faces, radii at cell distances
            centre = [
                (rng.integers(-2, n + 2) + rng.choice([0.0, 0.25, 0.5])) * cell for n in shape
            ]
            radius = (
                cell * math.sqrt(rng.integers(0, 200)) * rng.choice([1.0, 1 + 2e-16, 1 - 2e-16])
            )
        else:
            centre = [rng.uniform(-3.0, n * cell + 3.0) for n in shape]
            radius = rng.uniform(0.0, 12.0)
        counts = np.zeros(shape, dtype=np.uint16)
        flipped = _add_ball(counts, *centre, radius, 1, cell)
        expected = centres_within(shape, centre, radius, cell)
        np.testing.assert_array_equal(counts, expected.astype(np.uint16))
        assert flipped == bool(expected.any())
        quiet = np.zeros(shape, dtype=np.uint16)
        assert not _add_ball_quiet(quiet, *centre, radius, 1, cell)
        np.testing.assert_array_equal(quiet, counts)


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


def random_occupancy(seed, make_ways_out_first):
    rng = np.random.default_rng(seed)
    grid = VoxelGrid((40.0, 30.0, 20.0), 2.0)
    centres = rng.uniform(-2, 42, (25, 3)) * np.array([1.0, 0.75, 0.5])
    occupancy = Occupancy(grid, centres)
    if make_ways_out_first:
        occupancy.ways_out()
    for _ in range(200):
        i = rng.integers(0, 25)
        new = np.nan if rng.random() < 0.3 else rng.uniform(2.0, 9.0)
        body = np.nan if np.isnan(new) else rng.uniform(0.5, 2.0)
        occupancy.set(np.array([i]), np.array([new]), np.array([body]))
    return grid, centres, occupancy


@pytest.mark.parametrize("seed", range(3))
def test_way_out_grids_made_late_equal_those_kept_from_the_start(seed):
    grid, centres, late = random_occupancy(seed, make_ways_out_first=False)
    _, _, early = random_occupancy(seed, make_ways_out_first=True)
    assert early.ways_out_made and not late.ways_out_made
    for a, b in zip(early.ways_out(), late.ways_out()):
        np.testing.assert_array_equal(a, b)
    bodies = late.body_radius_m
    reach = np.sqrt(bodies**2 + grid.margin_m**2)
    np.testing.assert_array_equal(late.body_blocked, brute_force_blocked(grid, centres, reach))


def test_cores_can_be_taken_out_for_a_while_and_come_back():
    grid, centres, occupancy = random_occupancy(5, make_ways_out_first=False)
    before = occupancy.ways_out()[0].copy()
    held = np.flatnonzero(~np.isnan(occupancy.blocking_radius_m))[:3]
    cores = occupancy.blocking_radius_m - 0.5 * grid.margin_m
    cores[held] = np.nan
    expected = brute_force_blocked(grid, centres, np.where(cores >= 0, cores, np.nan))
    np.testing.assert_array_equal(occupancy.core_blocked_except(held), expected)
    np.testing.assert_array_equal(occupancy.ways_out()[0], before)
    assert not np.array_equal(expected, occupancy.core_blocked)


def test_counts_take_two_bytes_a_cell_and_four_beyond_65535_objects():
    grid = VoxelGrid((8.0, 8.0, 8.0), 2.0)
    assert Occupancy(grid, np.zeros((65_534, 3))).counts.dtype == np.uint16
    assert Occupancy(grid, np.zeros((65_535, 3))).counts.dtype == np.uint32


@pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="needs Linux /proc")
def test_a_lazy_grid_costs_memory_only_where_it_is_written():
    def resident_bytes():
        return int(Path("/proc/self/statm").read_text().split()[1]) * os.sysconf("SC_PAGE_SIZE")

    before = resident_bytes()
    grid = lazy_zeros((1000, 1000, 50), np.float64)  # 400 MB if committed
    grid[500, 500, ::7] = 1.0
    grid[0, 0, 0] = 2.0
    assert resident_bytes() - before < 16 * 2**20
    assert grid.sum() == 10.0 and grid.dtype == np.float64 and grid.flags.writeable
