"""Where the default sweep's episode time goes, by part, from a profile of a slice of it.

Run: python benchmarks/where_time_goes.py [--seeds 4]

Flies seeds 0..seeds-1 of the default scenario's grid (every N, every agent) in one process
under cProfile and sums each function's own time into the parts below, by the file (or the
function) it is in; a function of none (numpy's, a builtin) passes its time to its callers.
A part's share is of the whole profiled time. cProfile's own overhead
falls on Python code (many calls), so the Python parts read a little larger than they are.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

from navsim.episode import run_episode
from navsim.study.scenario import DEFAULT_SCENARIO, load_scenario

PARTS = (
    ("the planner: searches, ways out, shortening", ("navsim/planner/search.py",
     "navsim/planner/plan.py", "navsim/planner/shorten.py")),
    ("occupancy counts: the 2 m grid at label changes, the fine lattices when planned on",
     ("navsim/planner/grid.py",)),
    ("the compiled steady steps (MuJoCo's sub-steps included)", ("navsim/loop.py",)),
    ("ground-truth decisions and stuck proofs", ("navsim/planner/feasibility.py",)),
    ("object streams (seeding, numbers taken ahead)", ("navsim/seeding.py", "_take_ahead",
     "numpy/random", "_ufunc_config")),
)  # fmt: skip


REST = "the rest: Python at label changes, episode set-up, the loop's hand-overs"


def part_of(function: tuple) -> str | None:
    """The part a profiled function (file, line, name) belongs to, or None."""
    filename, _, name = function
    where = f"{filename}:{name}"
    for part, keys in PARTS:
        if any(key in where for key in keys):
            return part
    return None


def credit(stats: dict, function: tuple, seconds: float, shares: dict, depth: int = 0) -> None:
    """Give ``seconds`` of ``function`` to its part, or share them among its callers.

    A function of no part (numpy's, a builtin, a helper) passes its time up to its callers
    in proportion to the time it spent for each, until a function of a part takes it.
    """
    part = part_of(function)
    callers = stats[function][4]
    if part is None and callers and depth < 12:
        total = sum(edge[2] for edge in callers.values()) or 1.0
        for caller, edge in callers.items():
            credit(stats, caller, seconds * edge[2] / total, shares, depth + 1)
        return
    shares[part or REST] = shares.get(part or REST, 0.0) + seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=4)
    args = parser.parse_args()
    spec = load_scenario(DEFAULT_SCENARIO)
    scenario = spec.scenario
    run_episode(scenario, spec.agents[spec.baseline or "oracle"], n_objects=30, seed=999)
    profile = cProfile.Profile()
    tic = time.perf_counter()
    profile.enable()
    for n in spec.objects:
        for seed in range(args.seeds):
            for agent in spec.agents.values():
                run_episode(scenario, agent, n_objects=n, seed=seed)
    profile.disable()
    wall = time.perf_counter() - tic
    stats = pstats.Stats(profile).stats
    shares: dict[str, float] = {}
    for function, (_, _, own, _, _) in stats.items():
        credit(stats, function, own, shares)
    total = sum(shares.values())
    episodes = len(spec.objects) * args.seeds * len(spec.agents)
    print(f"{episodes} episodes, {wall:.1f} s under the profiler")
    for name, seconds in sorted(shares.items(), key=lambda item: -item[1]):
        print(f"{100 * seconds / total:5.1f} %  {seconds:6.2f} s  {name}")


if __name__ == "__main__":
    main()
