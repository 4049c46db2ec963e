"""Episode wall time and peak memory against world size and against N, as ratios.

Run: python benchmarks/world_scale.py [--agents oracle yolov8-aot-m0] [--repeats 3]
                                      [--sizes 80 160 320 640 1000] [--objects 15 30 60 120 240]

World size: L x L x 24 m boxes (1000 x 1000 x 60 m for L = 1000) at the paper's density of
N = 30 in its 80 x 80 x 24 m box (N = 30 V / 153,600 m^3; the 1 km box has N = 11,700), start
(2, L/2, H/2), goal (L - 2, L/2, H/2), time limit 1.5 L seconds (120 s at 80 m), seed 0. Against
N: the paper's 80 m box at each N, seed 0.

Every configuration runs in its own process, so its peak resident memory (ru_maxrss: the whole
process, interpreter and compiled kernels included) is its own. Each process first warms up
(numba's compiled kernels loaded from its cache: one small and one windowed world), then flies
the reference, the paper's N = 60 oracle episode (the median over seeds 0-9), and the
configuration's episode, each --repeats times with every cache cleared (world, ground truth,
physics model), keeping the fastest of each. The ratio is the configuration's time over the
reference's measured in the same process, so it holds however loaded the machine is. The 1 km
oracle row is the issue's target: at most 40 times the reference, at most 300 MB resident.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import resource
import statistics
import subprocess
import sys
import time

TARGET_RATIO = 40.0
TARGET_MB = 300.0
PAPER_VOLUME_M3 = 80.0 * 80.0 * 24.0
PAPER_DENSITY_N = 30


def box(side_m: float) -> tuple[float, float, float]:
    return (side_m, side_m, 60.0 if side_m >= 1000 else 24.0)


def density_n(side_m: float) -> int:
    """N at the paper's density of 30 objects in its box; the issue's 11,700 at 1 km."""
    if side_m == 1000:
        return 11_700
    x, y, z = box(side_m)
    return round(PAPER_DENSITY_N * x * y * z / PAPER_VOLUME_M3)


def scenario_for(side_m: float):
    from navsim.config import Scenario, ScoringConfig, WorldConfig

    x, y, z = box(side_m)
    world = WorldConfig(
        size_m=(x, y, z), start_m=(2.0, y / 2, z / 2), goal_m=(x - 2.0, y / 2, z / 2)
    )
    return dataclasses.replace(
        Scenario(), world=world, scoring=ScoringConfig(time_limit_s=1.5 * side_m)
    )


def fly(scenario, agent, n: int, seed: int, repeats: int):
    """(fastest wall seconds, the record) of an episode, every cache cleared before each."""
    from navsim import episode, physics

    best, result = float("inf"), None
    for _ in range(repeats):
        episode.generated_world.cache_clear()
        episode.generated_truth_reference.cache_clear()
        physics._WHOLE_MODELS.clear()
        tic = time.perf_counter()
        result = episode.run_episode(scenario, agent, n_objects=n, seed=seed)
        best = min(best, time.perf_counter() - tic)
    return best, result


def measure(side_m: float, n: int, agent_name: str, repeats: int) -> dict:
    """In this process: warm up, fly the reference and the configuration."""
    from navsim.agents import resolve_agent
    from navsim.config import Scenario
    from navsim.episode import run_episode

    oracle, agent = resolve_agent("oracle"), resolve_agent(agent_name)
    for warm_agent in [oracle] if agent_name == "oracle" else [oracle, agent]:
        run_episode(Scenario(), warm_agent, n_objects=60, seed=1)
        run_episode(scenario_for(240.0), warm_agent, n_objects=1000, seed=1)
    reference = statistics.median(fly(Scenario(), oracle, 60, s, repeats)[0] for s in range(10))
    wall, result = fly(scenario_for(side_m), agent, n, 0, repeats)
    return {
        "reference_s": reference,
        "wall_s": wall,
        "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "outcome": result.outcome,
        "sim_s": result.time_s,
        "replans": result.replans,
        "planner_s": result.planner_s,
    }


def run_child(side_m: float, n: int, agent: str, repeats: int) -> dict:
    command = [sys.executable, __file__, "--child", str(side_m), str(n), agent, str(repeats)]
    done = subprocess.run(command, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", nargs="+", default=["oracle", "yolov8-aot-m0"])
    parser.add_argument("--sizes", nargs="+", type=float, default=[80, 160, 320, 640, 1000])
    parser.add_argument("--objects", nargs="+", type=int, default=[15, 30, 60, 120, 240])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        side, n, agent, repeats = args.child
        print(json.dumps(measure(float(side), int(n), agent, int(repeats))))
        return

    header = (
        f"{'agent':>14} {'world m':>9} {'N':>6} {'outcome':>8} {'sim s':>7} {'replans':>7} "
        f"{'wall s':>7} {'x ref':>6} {'x 80 m':>7} {'peak MB':>8}"
    )
    for agent in args.agents:
        print(f"\n{agent}: world size at the paper's density (N = 30 per 80 x 80 x 24 m)")
        print(header)
        rows = [(side, density_n(side), run_child(side, density_n(side), agent, args.repeats))
                for side in args.sizes]  # fmt: skip
        base = rows[0][2]["wall_s"] / rows[0][2]["reference_s"]
        for side, n, row in rows:
            ratio = row["wall_s"] / row["reference_s"]
            print(
                f"{agent:>14} {side:>9.0f} {n:>6} {row['outcome']:>8} {row['sim_s']:>7.1f} "
                f"{row['replans']:>7} {row['wall_s']:>7.3f} {ratio:>6.1f} {ratio / base:>7.1f} "
                f"{row['peak_mb']:>8.0f}"
            )
            if side == 1000 and agent == "oracle":
                verdict = (
                    "within" if ratio <= TARGET_RATIO and row["peak_mb"] <= TARGET_MB else "OVER"
                )
                print(
                    f"  target: 1 km oracle at most {TARGET_RATIO:.0f}x the N = 60 oracle episode "
                    f"and {TARGET_MB:.0f} MB: {ratio:.1f}x, {row['peak_mb']:.0f} MB ({verdict})"
                )
        print(f"\n{agent}: N in the paper's 80 x 80 x 24 m box")
        print(header)
        for n in args.objects:
            row = run_child(80.0, n, agent, args.repeats)
            ratio = row["wall_s"] / row["reference_s"]
            print(
                f"{agent:>14} {80:>9.0f} {n:>6} {row['outcome']:>8} {row['sim_s']:>7.1f} "
                f"{row['replans']:>7} {row['wall_s']:>7.3f} {ratio:>6.1f} {'':>7} "
                f"{row['peak_mb']:>8.0f}"
            )
    print(
        "\nx ref: wall time over the paper's N = 60 oracle episode (median of seeds 0-9) in the "
        "same process; x 80 m: over the 80 m row's ratio."
    )


if __name__ == "__main__":
    main()
