"""Planner and episode speed: the compiled A* against a plain heapq A* on the same maps.

Run: python benchmarks/planner_and_episode.py [--maps 10] [--episodes 20]

Maps are the ground-truth occupancy (what the oracle believes once it has seen everything) of
seeds 0..maps-1 at N = 15, 60 and 240; every map is planned start -> goal by both A*s, which
must agree on the cost. Episodes are oracle episodes at seeds 0..episodes-1, after one warm-up
episode (numba's compiled code loaded from cache).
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
from navsim.planner.search import astar
from navsim.world import generate_world

OFFSETS = [
    (dx, dy, dz, math.sqrt(dx * dx + dy * dy + dz * dz))
    for dx in (-1, 0, 1)
    for dy in (-1, 0, 1)
    for dz in (-1, 0, 1)
    if (dx, dy, dz) != (0, 0, 0)
]


def octile(a, b):
    d = sorted((abs(a[0] - b[0]), abs(a[1] - b[1]), abs(a[2] - b[2])), reverse=True)
    return math.sqrt(3) * d[2] + math.sqrt(2) * (d[1] - d[2]) + (d[0] - d[1])


def heapq_astar(blocked: np.ndarray, start, goal):
    """Textbook A* with heapq and dicts: the same graph, costs and heuristic."""
    if blocked[goal]:
        return None
    nx, ny, nz = blocked.shape
    free = ~blocked
    g = {start: 0.0}
    closed = set()
    heap = [(octile(start, goal), 0.0, start)]
    while heap:
        _, cost, node = heapq.heappop(heap)
        if node in closed:
            continue
        if node == goal:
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
            if new < g.get(nb, math.inf):
                g[nb] = new
                heapq.heappush(heap, (new + octile(nb, goal), new, nb))
    return None


def truth_map(scenario: Scenario, n: int, seed: int):
    world = generate_world(scenario.world, scenario.scoring, n, seed)
    grid = VoxelGrid(scenario.world.size_m, scenario.planner.cell_m)
    occupancy = Occupancy(grid, world.centres_m)
    occupancy.set(np.arange(n), world.zones_m + world.radii_m + grid.margin_m)
    blocked = occupancy.blocked
    start = grid.cell_of(np.array(scenario.world.start_m))
    goal = grid.cell_of(np.array(scenario.world.goal_m))
    blocked[start] = False  # plan from a free start so both A*s solve the same problem
    return blocked, start, goal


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

    print("planner: median ms per plan on the ground-truth maps (same maps, same run)")
    print(f"{'N':>5} {'maps':>5} {'found':>6} {'numba A*':>10} {'heapq A*':>10} {'ratio':>7}")
    for n in (15, 60, 240):
        fast, slow, found = [], [], 0
        for seed in range(args.maps):
            blocked, start, goal = truth_map(scenario, n, seed)
            result = astar(blocked, start, goal)
            reference = heapq_astar(blocked, start, goal)
            assert (result is None) == (reference is None)
            if result is not None:
                assert abs(result.cost - reference) < 1e-9
                found += 1
            problem = (blocked, start, goal)
            fast.append(time_call(lambda p=problem: astar(*p), 5))
            slow.append(time_call(lambda p=problem: heapq_astar(*p), 1))
        f, s = statistics.median(fast) * 1e3, statistics.median(slow) * 1e3
        print(f"{n:>5} {args.maps:>5} {found:>6} {f:>10.3f} {s:>10.2f} {s / f:>6.0f}x")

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
