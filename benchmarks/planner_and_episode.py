"""Planner and episode speed: the compiled A* against a plain heapq A* on the same maps.

Run: python benchmarks/planner_and_episode.py [--maps 10] [--episodes 20]

The maps are the planning problems the oracle really solves: every A* call (from a free start
cell) of its episodes at seeds 0..maps-1 at N = 15, 60 and 240, with the belief occupancy of
that moment and the goal region. Each is planned by both A*s, which must agree on the cost.
Episodes are oracle episodes at seeds 0..episodes-1, after one warm-up episode (numba's
compiled code loaded from cache).
"""

from __future__ import annotations

import argparse
import heapq
import math
import statistics
import time

import numpy as np

from navsim.agents import resolve_agent
from navsim.config import Scenario
from navsim.episode import run_episode
from navsim.planner.grid import Occupancy, VoxelGrid
from navsim.planner.plan import goal_region
from navsim.planner.search import astar
from navsim.world import generate_world

OFFSETS = [
    (dx, dy, dz, math.sqrt(dx * dx + dy * dy + dz * dz))
    for dx in (-1, 0, 1)
    for dy in (-1, 0, 1)
    for dz in (-1, 0, 1)
    if (dx, dy, dz) != (0, 0, 0)
]


def box_octile(cell, lo, hi):
    """Octile distance from a cell to the goal cells' bounding box (the compiled A*'s)."""
    d = sorted(
        (max(lo[i] - cell[i], 0, cell[i] - hi[i]) for i in range(3)),
        reverse=True,
    )
    return math.sqrt(3) * d[2] + math.sqrt(2) * (d[1] - d[2]) + (d[0] - d[1])


def heapq_astar(blocked: np.ndarray, start, goals):
    """Textbook A* with heapq and dicts: the same graph, costs, goal set and heuristic."""
    goals = {tuple(int(v) for v in g) for g in goals if not blocked[tuple(g)]}
    if not goals:
        return None
    lo = [min(g[i] for g in goals) for i in range(3)]
    hi = [max(g[i] for g in goals) for i in range(3)]
    nx, ny, nz = blocked.shape
    free = ~blocked
    g_cost = {start: 0.0}
    closed = set()
    heap = [(box_octile(start, lo, hi), 0.0, start)]
    while heap:
        _, cost, node = heapq.heappop(heap)
        if node in closed:
            continue
        if node in goals:
            return cost
        closed.add(node)
        x, y, z = node
        for dx, dy, dz, step in OFFSETS:
            nb = (x + dx, y + dy, z + dz)
            if not (0 <= nb[0] < nx and 0 <= nb[1] < ny and 0 <= nb[2] < nz):
                continue
            if not free[nb] or nb in closed:
                continue
            new = cost + step
            if new < g_cost.get(nb, math.inf):
                g_cost[nb] = new
                heapq.heappush(heap, (new + box_octile(nb, lo, hi), new, nb))
    return None


def episode_problems(scenario: Scenario, n: int, seeds: int):
    """(blocked, start cell, goal cells) of every A* call from a free cell in oracle episodes."""
    agent = resolve_agent("oracle")
    grid = VoxelGrid(scenario.world.size_m, scenario.planner.cell_m)
    goal = np.array(scenario.world.goal_m)
    goals = goal_region(grid, goal, scenario.world.goal_radius_m)
    problems = []
    for seed in range(seeds):
        world = generate_world(scenario.world, scenario.scoring, n, seed)

        def record(t, plan, inflated, world=world):
            if plan is None:
                return
            occupancy = Occupancy(grid, world.centres_m)
            occupancy.set(np.arange(world.n_objects), inflated + grid.margin_m)
            start = grid.cell_of(plan.waypoints_m[0])
            if not occupancy.blocked[start]:
                problems.append((occupancy.blocked, start, goals))

        run_episode(scenario, agent, n_objects=n, seed=seed, world=world, on_plan=record)
    return problems


def time_call(fn, repeats):
    best = []
    for _ in range(repeats):
        tic = time.perf_counter()
        fn()
        best.append(time.perf_counter() - tic)
    return statistics.median(best)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=20)
    args = parser.parse_args()
    scenario = Scenario()
    astar(np.zeros((2, 2, 2), dtype=bool), (0, 0, 0), (1, 1, 1))  # load the compiled code

    print("planner: median ms per plan over the oracle's planning problems (same run)")
    print(f"{'N':>5} {'plans':>6} {'found':>6} {'numba A*':>10} {'heapq A*':>10} {'ratio':>7}")
    for n in (15, 60, 240):
        fast, slow, found = [], [], 0
        problems = episode_problems(scenario, n, args.maps)
        for blocked, start, goals in problems:
            result = astar(blocked, start, goals)
            reference = heapq_astar(blocked, start, goals)
            assert (result is None) == (reference is None)
            if result is not None:
                assert abs(result.cost - reference) < 1e-9
                found += 1
            problem = (blocked, start, goals)
            fast.append(time_call(lambda p=problem: astar(*p), 5))
            slow.append(time_call(lambda p=problem: heapq_astar(*p), 1))
        f, s = statistics.median(fast) * 1e3, statistics.median(slow) * 1e3
        print(f"{n:>5} {len(problems):>6} {found:>6} {f:>10.3f} {s:>10.2f} {s / f:>6.0f}x")

    print("\nepisode: oracle wall time after warm-up")
    agent = resolve_agent("oracle")
    run_episode(scenario, agent, n_objects=60, seed=0)
    print(f"{'N':>5} {'episodes':>9} {'median ms':>10} {'p90 ms':>8} {'median sim s':>13}")
    for n in (15, 60, 240):
        walls, sims = [], []
        for seed in range(args.episodes):
            result = run_episode(scenario, agent, n_objects=n, seed=seed)
            walls.append(result.wall_s * 1e3)
            sims.append(result.time_s)
        p90 = float(np.percentile(walls, 90))
        print(
            f"{n:>5} {args.episodes:>9} {statistics.median(walls):>10.1f} {p90:>8.1f} "
            f"{statistics.median(sims):>13.1f}"
        )


if __name__ == "__main__":
    main()
