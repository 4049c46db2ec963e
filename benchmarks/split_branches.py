"""Which label mistakes lead to an unsafe episode: the measurement behind split's branching.

Run: python benchmarks/split_branches.py [--model FILE] [--objects 15] [--seeds 300]
     [--first-seed 7000000] [--jobs 2]

For each seed it flies the spine of ``navsim estimate --method split`` (every label right,
``navsim.perception.split``) and then every branch (one mistake at one draw, then the model)
of every draw of a known or unknown obstacle whose path came under 6 m and the drone under
16 m from its true zone, and counts the branches that ended unsafe, by the plan gap, the
zone gap and whether the object lay ahead (heading cosine >= 0). It prints those counts and
the totals of the groups ``navsim.study.estimate.BRANCHING`` names. The default model is
benchmarks/models/near-oracle-3e-3.toml; 300 seeds take about a minute on 2 cores.
"""

from __future__ import annotations

import argparse
import collections
from pathlib import Path

import numpy as np
from joblib import Parallel, delayed

ROOT = Path(__file__).resolve().parents[1]
PLAN_EDGES = (0.0, 1.0, 2.0, 3.0, 4.0, 6.0)
ZONE_EDGES = (2.0, 4.0, 6.0, 8.0, 12.0, 16.0)


def branches_of(model: str, n_objects: int, seed: int) -> list[tuple]:
    """(plan gap, zone gap, heading cosine, unsafe) per branch flown of one seed."""
    from navsim.agents import resolve_agent
    from navsim.config import Scenario
    from navsim.episode import run_episode
    from navsim.perception.split import Split

    agent, scenario = resolve_agent(model), Scenario()
    spine = Split()
    run_episode(scenario, agent, n_objects=n_objects, seed=seed, split=spine)
    out = []
    for b in range(spine.logged):
        c = int(spine.classes[b])
        zone, plan, ahead = (float(a[b]) for a in (spine.zone_gaps, spine.plan_gaps, spine.aheads))
        if c == 2 or not (plan < PLAN_EDGES[-1] and zone < ZONE_EDGES[-1]):
            continue
        for label in range(3):
            if label == c:
                continue
            branch = Split(target=b, label=label)
            record = run_episode(scenario, agent, n_objects=n_objects, seed=seed, split=branch)
            out.append((plan, zone, ahead, bool(record.unsafe)))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=str(ROOT / "benchmarks/models/near-oracle-3e-3.toml"))
    parser.add_argument("--objects", type=int, default=15)
    parser.add_argument("--seeds", type=int, default=300)
    parser.add_argument("--first-seed", type=int, default=7_000_000)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    per_seed = Parallel(n_jobs=args.jobs)(
        delayed(branches_of)(args.model, args.objects, seed) for seed in seeds
    )
    branches = [b for seed in per_seed for b in seed]
    print(f"{len(branches):,} branches of {args.seeds} seeds, "
          f"{sum(b[3] for b in branches):,} unsafe")  # fmt: skip
    for name, keep in (("ahead", lambda a: a >= 0), ("behind", lambda a: a < 0)):
        table = collections.Counter()
        unsafe = collections.Counter()
        for plan, zone, ahead, bad in branches:
            if keep(ahead):
                key = (np.searchsorted(PLAN_EDGES, plan, "right"),
                       np.searchsorted(ZONE_EDGES, zone, "right"))  # fmt: skip
                table[key] += 1
                unsafe[key] += bad
        print(f"object {name}: unsafe / branches, rows plan gap < {PLAN_EDGES} m, "
              f"columns zone gap < {ZONE_EDGES} m")  # fmt: skip
        for i in range(len(PLAN_EDGES)):
            cells = (f"{unsafe[(i, j)]:4d}/{table[(i, j)]:<5d}" for j in range(len(ZONE_EDGES)))
            print(f"  plan < {PLAN_EDGES[i]:4g}: " + " ".join(cells))
    groups = (
        ("path into the zone, ahead, drone < 6 m", lambda p, z, a: p < 0 and z < 6 and a >= 0),
        ("path 1-3 m from the zone, ahead, drone 2-8 m",
         lambda p, z, a: 1 <= p < 3 and 2 <= z < 8 and a >= 0),
        ("object behind", lambda p, z, a: a < 0),
        ("outside every rule of BRANCHING",
         lambda p, z, a: not ((p < 0 and z < 12 and a >= 0) or (p < 3 and z < 8 and a >= 0)
                              or (p < 2 and z < 4))),
    )  # fmt: skip
    for name, rule in groups:
        chosen = [b[3] for b in branches if rule(*b[:3])]
        print(f"{name}: {sum(chosen):,} unsafe of {len(chosen):,} branches")


if __name__ == "__main__":
    main()
