import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from navsim.planner.search import astar

R2, R3 = math.sqrt(2), math.sqrt(3)


def grid_from(picture: str) -> np.ndarray:
    """A one-layer grid from rows of '.' (free) and '#' (blocked); row r is x = r, column is y."""
    rows = [line.strip() for line in picture.strip().splitlines()]
    return np.array([[c == "#" for c in row] for row in rows], dtype=bool)[:, :, None]


def cells(path):
    return [tuple(int(v) for v in c) for c in path]


def test_straight_corridor():
    blocked = grid_from(
        """
        #####
        .....
        #####
        """
    )
    result = astar(blocked, (1, 0, 0), (1, 4, 0))
    assert cells(result.path) == [(1, y, 0) for y in range(5)]
    assert result.cost == pytest.approx(4.0)


def test_forced_corridor_with_diagonal_steps():
    blocked = grid_from(
        """
        ..###
        ##.##
        ###..
        """
    )
    result = astar(blocked, (0, 0, 0), (2, 4, 0))
    assert cells(result.path) == [(0, 0, 0), (0, 1, 0), (1, 2, 0), (2, 3, 0), (2, 4, 0)]
    assert result.cost == pytest.approx(2 + 2 * R2)


def test_the_shorter_of_two_ways_around():
    blocked = grid_from(
        """
        .....
        .###.
        .###.
        .....
        .....
        """
    )
    # over the top costs 4 + 2 sqrt2; under the block the unique optimum costs 2 + 2 sqrt2
    result = astar(blocked, (2, 0, 0), (2, 4, 0))
    assert cells(result.path) == [(2, 0, 0), (3, 1, 0), (3, 2, 0), (3, 3, 0), (2, 4, 0)]
    assert result.cost == pytest.approx(2 + 2 * R2)


def test_through_the_hole_in_a_wall_3d():
    blocked = np.zeros((5, 5, 3), dtype=bool)
    blocked[2] = True
    blocked[2, 3, 1] = False
    result = astar(blocked, (0, 0, 0), (4, 0, 0), cell_m=2.0)
    assert (2, 3, 1) in cells(result.path)
    # to the hole and back: each leg is (2, 3, 1) cells, octile sqrt3 + sqrt2 + 1
    assert result.cost == pytest.approx(2 * (R3 + R2 + 1) * 2.0)


def test_diagonal_moves_in_3d_cost_sqrt3():
    blocked = np.zeros((4, 4, 4), dtype=bool)
    result = astar(blocked, (0, 0, 0), (3, 3, 3), cell_m=2.0)
    assert cells(result.path) == [(i, i, i) for i in range(4)]
    assert result.cost == pytest.approx(3 * R3 * 2.0)
    assert result.expansions == 3


def test_unreachable_goal_gives_none():
    blocked = grid_from(
        """
        ..#..
        ..#..
        ..#..
        """
    )
    assert astar(blocked, (0, 0, 0), (0, 4, 0)) is None


def test_blocked_goal_gives_none():
    blocked = np.zeros((3, 3, 1), dtype=bool)
    blocked[2, 2, 0] = True
    assert astar(blocked, (0, 0, 0), (2, 2, 0)) is None


def test_start_equals_goal():
    result = astar(np.zeros((3, 3, 3), dtype=bool), (1, 1, 1), (1, 1, 1))
    assert cells(result.path) == [(1, 1, 1)] and result.cost == 0.0


def test_blocked_start_leaves_by_the_cheapest_way_out():
    blocked = grid_from(
        """
        ......
        .###..
        .####.
        .###..
        ......
        """
    )
    # from (2, 3) the cheapest exits are (1, 4) and (3, 4) at sqrt2; (2, 5) costs 2. From the
    # exit A* goes over the top of the block: sqrt2 + 1 + 1 + sqrt2 + 1
    result = astar(blocked, (2, 3, 0), (2, 0, 0))
    assert result.escape_cells == 1
    exit_cell = cells(result.path)[1]
    assert exit_cell in [(1, 4, 0), (3, 4, 0)]
    assert not blocked[exit_cell]
    assert all(not blocked[c] for c in cells(result.path)[1:])
    assert result.cost == pytest.approx(R2 + R2 + 3 + R2)


def test_expansion_budget_bounds_the_search():
    blocked = np.zeros((20, 20, 1), dtype=bool)
    blocked[10, :19, 0] = True
    assert astar(blocked, (0, 0, 0), (19, 0, 0), max_expansions=10) is None
    assert astar(blocked, (0, 0, 0), (19, 0, 0)) is not None


def _dijkstra_cost(blocked, start, goal):
    shape = blocked.shape
    free = ~blocked.ravel()
    rows, cols, weights = [], [], []
    for flat in np.flatnonzero(free):
        x, y, z = np.unravel_index(flat, shape)
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dz in (-1, 0, 1):
                    if (dx, dy, dz) == (0, 0, 0):
                        continue
                    n = (x + dx, y + dy, z + dz)
                    if all(0 <= n[i] < shape[i] for i in range(3)) and not blocked[n]:
                        rows.append(flat)
                        cols.append(np.ravel_multi_index(n, shape))
                        weights.append(math.sqrt(dx * dx + dy * dy + dz * dz))
    graph = coo_matrix((weights, (rows, cols)), shape=(blocked.size, blocked.size)).tocsr()
    dist = dijkstra(graph, indices=np.ravel_multi_index(start, shape))
    return dist[np.ravel_multi_index(goal, shape)]


@settings(max_examples=120, deadline=None)
@given(
    shape=st.tuples(st.integers(2, 7), st.integers(2, 7), st.integers(1, 4)),
    density=st.floats(0.0, 0.5),
    seed=st.integers(0, 2**32 - 1),
)
def test_cost_equals_scipy_dijkstra_on_random_grids(shape, density, seed):
    rng = np.random.default_rng(seed)
    blocked = rng.random(shape) < density
    start = tuple(int(rng.integers(0, s)) for s in shape)
    goal = tuple(int(rng.integers(0, s)) for s in shape)
    blocked[start] = blocked[goal] = False
    result = astar(blocked, start, goal)
    expected = _dijkstra_cost(blocked, start, goal)
    if math.isinf(expected):
        assert result is None
        return
    assert result is not None
    assert result.cost == pytest.approx(expected, rel=1e-12)
    path = result.path
    assert cells(path[:1]) == [start] and cells(path[-1:]) == [goal]
    steps = np.diff(path, axis=0)
    assert np.all(np.abs(steps).max(axis=1) == 1)
    assert np.sum(np.linalg.norm(steps, axis=1)) == pytest.approx(result.cost, rel=1e-12)
    assert not blocked[tuple(path.T)].any()


@settings(max_examples=60, deadline=None)
@given(
    shape=st.tuples(st.integers(1, 9), st.integers(1, 9), st.integers(1, 9)),
    seed=st.integers(0, 2**32 - 1),
)
def test_empty_grid_cost_is_the_octile_distance(shape, seed):
    rng = np.random.default_rng(seed)
    start = tuple(int(rng.integers(0, s)) for s in shape)
    goal = tuple(int(rng.integers(0, s)) for s in shape)
    a, b, c = sorted((abs(s - g) for s, g in zip(start, goal)), reverse=True)
    result = astar(np.zeros(shape, dtype=bool), start, goal)
    assert result.cost == pytest.approx(R3 * c + R2 * (b - c) + (a - b), rel=1e-12)
    # octile is exact on an empty grid: A* walks (nearly) straight to the goal; only rounding
    # ties between equal-cost orders of the same moves can cost a side expansion
    assert len(result.path) - 1 <= result.expansions <= 2 * (len(result.path) - 1)


def test_bad_cells_are_rejected():
    with pytest.raises(ValueError, match="outside the grid"):
        astar(np.zeros((2, 2, 2), dtype=bool), (0, 0, 0), (2, 0, 0))


def test_the_planner_knows_nothing_of_mujoco():
    code = "import sys, navsim.planner; print('mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_escape_never_enters_avoided_cells():
    from navsim.planner.search import escape

    blocked = grid_from(
        """
        ......
        .####.
        .####.
        .####.
        ......
        """
    )
    avoid = np.zeros_like(blocked)
    avoid[1, 1:5, 0] = True  # no way up through the block's top row
    result = escape(blocked, np.array([(2, 1, 0)]), np.zeros(1), avoid=avoid)
    assert cells(result.path) == [(2, 1, 0), (2, 0, 0)]
    # from (2, 2): left along the row to (2, 0), the only way of cost 2
    result = escape(blocked, np.array([(2, 2, 0)]), np.zeros(1), avoid=avoid)
    assert not any(avoid[c] for c in cells(result.path))
    assert cells(result.path) == [(2, 2, 0), (2, 1, 0), (2, 0, 0)]
    assert result.cost == pytest.approx(2.0)
    avoid[3, :, 0] = True
    avoid[2, 0, 0] = avoid[2, 5, 0] = avoid[1, 0, 0] = avoid[1, 5, 0] = True
    assert escape(blocked, np.array([(2, 2, 0)]), np.zeros(1), avoid=avoid) is None


def test_plan_through_picks_the_exit_that_leads_on_not_the_nearest():
    from navsim.planner.search import escape, plan_through

    picture = """
        ##########
        #.bbbbb...
        ##########
        """
    rows = [line.strip() for line in picture.strip().splitlines()]
    blocked = np.array([[c != "." for c in row] for row in rows])[:, :, None]
    avoid = np.array([[c == "#" for c in row] for row in rows])[:, :, None]
    start = np.array([(1, 3, 0)])
    # the nearest free cell is the dead end (1, 1), two steps away
    assert cells(escape(blocked, start, np.zeros(1), avoid=avoid).path)[-1] == (1, 1, 0)
    result = plan_through(blocked, start, np.zeros(1), np.array([1, 9, 0]), avoid=avoid)
    assert cells(result.path) == [(1, y, 0) for y in range(3, 10)]
    assert result.escape_cells == 4 and result.cost == pytest.approx(6.0)
    # a heavier escape weight changes the choice, never the reported length
    weighted = plan_through(
        blocked, start, np.zeros(1), np.array([1, 9, 0]), avoid=avoid, escape_weight=3.0
    )
    assert weighted.cost == pytest.approx(6.0)
    avoid[1, 6, 0] = True  # the way on is cut: no plan
    assert plan_through(blocked, start, np.zeros(1), np.array([1, 9, 0]), avoid=avoid) is None


def test_astar_to_a_goal_region_reaches_its_nearest_free_cell():
    blocked = np.zeros((6, 6, 1), dtype=bool)
    goals = np.array([(5, 5, 0), (5, 2, 0), (2, 5, 0)])
    blocked[5, 2, 0] = True  # the nearest goal cell is blocked: the next nearest wins
    result = astar(blocked, (0, 0, 0), goals)
    assert cells(result.path)[-1] == (2, 5, 0)
    assert result.cost == pytest.approx(2 * R2 + 3)
