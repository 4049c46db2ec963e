"""What the field of view and occlusion cost: N = 60 episodes with both on against the default.

Run: python benchmarks/sensing_cost.py [--episodes 20] [--repeats 3] [--agent oracle]

For seeds 0..episodes-1 it flies the agent at N = 60 twice per seed, under the default sensor
(omnidirectional, no occlusion) and under a 90 degree field of view with occlusion, in
alternation, each the best of --repeats runs, after one warm-up episode of each (numba's
compiled code loaded from cache). The two fly different trajectories, so it prints the ratio
of the median episode wall times (the target: at most 1.5) and, as a check on where the time
goes, the ratio of the median wall times per control step.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

from navsim.agents import resolve_agent
from navsim.config import PerceptionConfig, Scenario
from navsim.episode import run_episode

N_OBJECTS = 60
TARGET_RATIO = 1.5


def best_of(scenario: Scenario, agent, seed: int, repeats: int) -> tuple[float, int]:
    """(best wall seconds, control steps) of one episode."""
    best, steps = float("inf"), 0
    for _ in range(repeats):
        tic = time.perf_counter()
        result = run_episode(scenario, agent, n_objects=N_OBJECTS, seed=seed)
        best = min(best, time.perf_counter() - tic)
        steps = round(result.time_s / scenario.drone.dt_s)
    return best, max(steps, 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--agent", default="oracle")
    args = parser.parse_args()
    agent = resolve_agent(args.agent)
    default = Scenario()
    sensing = dataclasses.replace(
        default, perception=PerceptionConfig(fov_deg=90.0, occlusion=True)
    )
    for scenario in (default, sensing):  # warm-up: load the compiled kernels
        run_episode(scenario, agent, n_objects=N_OBJECTS, seed=0)
    rows = []
    for seed in range(args.episodes):
        rows.append((best_of(default, agent, seed, args.repeats),
                     best_of(sensing, agent, seed, args.repeats)))  # fmt: skip
    base = statistics.median(wall for (wall, _), _ in rows)
    sens = statistics.median(wall for _, (wall, _) in rows)
    base_step = statistics.median(wall / steps for (wall, steps), _ in rows)
    sens_step = statistics.median(wall / steps for _, (wall, steps) in rows)
    print(
        f"agent {args.agent}, N = {N_OBJECTS}, seeds 0..{args.episodes - 1}, best of {args.repeats}"
    )
    print(
        f"  default sensor           median episode {1e3 * base:7.1f} ms, "
        f"per control step {1e6 * base_step:6.1f} us"
    )
    print(f"  fov 90 deg + occlusion   median episode {1e3 * sens:7.1f} ms, "
          f"per control step {1e6 * sens_step:6.1f} us")  # fmt: skip
    ratio = sens / base
    verdict = "within" if ratio <= TARGET_RATIO else "OVER"
    print(f"  ratio (episode): {ratio:.2f}x ({verdict} the {TARGET_RATIO}x target)")
    print(f"  ratio (per control step): {sens_step / base_step:.2f}x")


if __name__ == "__main__":
    main()
