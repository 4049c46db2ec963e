"""Does the oracle complete every world whose ground truth admits a path? (docs/studies/paper.md)

Run: python benchmarks/oracle_completeness.py [--objects 15,30,60,90,120,180,240] [--seeds 40]

For each N of the default scenario, flies the oracle (perfect perception) over the seeds and
prints, per N: the worlds proven feasible (a witness path keeps scoring.feasibility_margin_m
outside every true zone, checked exactly), proven infeasible, undecided, and how many of the
feasible worlds the oracle completed, was unsafe in, and ended stuck or timed out in.
"""

from __future__ import annotations

import argparse

import joblib

from navsim.agents import resolve_agent
from navsim.episode import run_episode
from navsim.study.scenario import DEFAULT_SCENARIO, load_scenario


def fly(n: int, seed: int) -> dict:
    scenario = load_scenario(DEFAULT_SCENARIO).scenario
    record = run_episode(scenario, resolve_agent("oracle"), n_objects=n, seed=seed)
    return record.to_dict()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", default="15,30,60,90,120,180,240")
    parser.add_argument("--seeds", type=int, default=40)
    parser.add_argument("--jobs", type=int, default=-1)
    args = parser.parse_args()
    ns = [int(n) for n in args.objects.split(",")]
    cells = [(n, seed) for n in ns for seed in range(args.seeds)]
    rows = joblib.Parallel(n_jobs=args.jobs)(joblib.delayed(fly)(n, s) for n, s in cells)
    print(
        f"{'N':>4} {'feasible':>8} {'infeasible':>10} {'undecided':>9} {'completed':>9} "
        f"{'unsafe':>6} {'stuck':>5} {'timeout':>7}  not completed (seed: outcome)"
    )
    for n in ns:
        mine = [r for r in rows if r["n_objects"] == n]
        feasible = [r for r in mine if r["truth_feasible"] is True]
        done = sum(r["completed"] for r in feasible)
        missed = [f"{r['seed']}: {r['outcome']}" for r in feasible if not r["completed"]]
        print(
            f"{n:>4} {len(feasible):>8} {sum(r['truth_feasible'] is False for r in mine):>10} "
            f"{sum(r['truth_feasible'] is None for r in mine):>9} {done:>9} "
            f"{sum(r['unsafe'] for r in mine):>6} "
            f"{sum(r['outcome'] == 'stuck' for r in feasible):>5} "
            f"{sum(r['outcome'] == 'timeout' for r in feasible):>7}  {', '.join(missed)}"
        )


if __name__ == "__main__":
    main()
