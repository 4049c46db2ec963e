"""An episode's wall time against the raw MuJoCo stepping its flight needs, in one process.

Run: python benchmarks/physics_ratio.py [--seeds 10]

For each case (the oracle at N = 60, yolov8-aot-m0 at N = 60 and 240, default scenario) and
seeds 0..seeds-1: the world and its ground-truth decision are made first (a sweep shares them
among the agents of a seed), then the episode is flown as ``run_episode`` flies it (``Episode``,
``Autopilot``, ``navsim.episode.fly``) and timed from the episode's construction to its record.
Its sub-steps are the MuJoCo steps it took (MuJoCo's clock at the end over the timestep). The
same number of steps is then taken on the same world's model, from the start, by MuJoCo alone:
once in C (``mujoco.mj_step(model, data, nstep)``) and once as one ``mujoco.mj_step`` call per
step from Python. Printed per case: the medians over the seeds of the episode's time and of
its ratios to both, for the compiled loop (the default) and for every step in Python
(``compiled=False``), flown in the same process.
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco
import numpy as np

from navsim.episode import (
    Autopilot,
    Episode,
    fly,
    generated_truth_reference,
    generated_world,
)
from navsim.physics import Physics, physics_window
from navsim.study.scenario import DEFAULT_SCENARIO, load_scenario

CASES = (("oracle", 60), ("yolov8-aot-m0", 60), ("yolov8-aot-m0", 240))


def flown(scenario, agent, n, seed, compiled):
    """(wall seconds, MuJoCo steps taken) of one episode."""
    tic = time.perf_counter()
    episode = Episode(scenario, agent, n_objects=n, seed=seed)
    fly(episode, Autopilot(episode), compiled=compiled)
    wall = time.perf_counter() - tic
    return wall, round(episode.physics.time_s / scenario.drone.physics_timestep_s)


def raw_stepping(scenario, world, steps):
    """(seconds in C, seconds as Python calls) for ``steps`` MuJoCo steps on ``world``'s model."""
    start = np.asarray(scenario.world.start_m, dtype=float)
    times = []
    for in_c in (True, False):
        physics = Physics(world, scenario.drone, window_m=physics_window(world))
        physics.reset(start)
        model, data = physics.model, physics.data
        tic = time.perf_counter()
        if in_c:
            mujoco.mj_step(model, data, nstep=max(steps, 1))
        else:
            for _ in range(steps):
                mujoco.mj_step(model, data)
        times.append(time.perf_counter() - tic)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    args = parser.parse_args()
    spec = load_scenario(DEFAULT_SCENARIO)
    scenario = spec.scenario
    for name, n in CASES:  # warm-up: compiled kernels loaded, models built once
        flown(scenario, spec.agents[name], n, 999, True)
    print(f"{'agent':>14} {'N':>4} {'loop':>9} {'episode ms':>11} {'x mj_step C':>12} "
          f"{'x mj_step py':>13}")  # fmt: skip
    for name, n in CASES:
        agent = spec.agents[name]
        rows = {True: [], False: []}
        for seed in range(args.seeds):
            world = generated_world(scenario, n, seed)
            generated_truth_reference(scenario, n, seed)
            for compiled in (True, False):
                wall, steps = flown(scenario, agent, n, seed, compiled)
                in_c, in_python = raw_stepping(scenario, world, steps)
                rows[compiled].append((wall, wall / in_c, wall / in_python))
        for compiled in (True, False):
            walls, to_c, to_python = zip(*rows[compiled])
            loop = "compiled" if compiled else "python"
            wall, c, python = map(statistics.median, (walls, to_c, to_python))
            print(f"{name:>14} {n:>4} {loop:>9} {1e3 * wall:>11.1f} {c:>12.1f} {python:>13.1f}")


if __name__ == "__main__":
    main()
