"""Which label mistakes lead to an unsafe episode: the measurement behind split's branching.

Run: python benchmarks/split_branches.py [--model FILE] [--objects 15] [--seeds 300]
     [--first-seed 7000000] [--jobs 2]

For each seed it flies the spine of ``navsim estimate --method split`` (every label right,
``navsim.perception.split``) and then every branch (one mistake at one draw, then the model)
of every draw of a known or unknown obstacle whose path came under 6 m and the drone under
16 m from its true zone, and counts the branches that ended unsafe, by the plan gap, the
zone gap and whether the object lay ahead (heading cosine >= 0). It prints those counts and
the totals by the rule of ``navsim.study.estimate.BRANCHING`` that picks each branch. Each
branch reads its numbers after the mistake shifted as split flies it (``split_shift``). The
default model is benchmarks/models/near-oracle-3e-3.toml; 300 seeds take about a minute on 2
cores.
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
    from navsim.seeding import split_shift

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
            shift = split_shift(seed, n_objects, agent.name, b, label)  # as split flies it
            branch = Split(target=b, label=label, shift=shift)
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
    # the same branches grouped by the rule of BRANCHING that picks them (COLD: none)
    from navsim.study.estimate import BRANCHING, COLD, branch_probability

    names = [f"plan gap < {p:g} m, zone gap < {z:g} m, heading cosine >= {a:g} (chance {c:g})"
             for p, z, a, c in BRANCHING] + [f"no rule (chance {COLD:g})"]  # fmt: skip
    tiers = collections.defaultdict(list)
    for plan, zone, ahead, bad in branches:
        tier = next((k for k, (p, z, a, _) in enumerate(BRANCHING)
                     if plan < p and zone < z and ahead >= a), len(BRANCHING))  # fmt: skip
        assert branch_probability(1, zone, plan, ahead) == ([*BRANCHING, (0, 0, 0, COLD)])[tier][3]
        tiers[tier].append(bad)
    for k, name in enumerate(names):
        print(f"{name}: {sum(tiers[k]):,} unsafe of {len(tiers[k]):,} branches")


if __name__ == "__main__":
    main()
