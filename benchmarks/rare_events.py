"""Rare events: navsim estimate's importance sampling against brute-force Monte Carlo.

Run: python benchmarks/rare_events.py [--store FOLDER] [--jobs 2] [--out FILE.json]

For each case (a model of benchmarks/models/, N = 15, the event unsafe) it runs, through the
``navsim estimate`` command with ``--json``:

- the brute-force reference: plain Monte Carlo over seeds 0 .. REFERENCE - 1, enough episodes
  for about +-20% at the rate expected (96 / p: the 95% half-width of a rate p from n
  episodes is 1.96 sqrt(p (1 - p) / n));
- the cross-entropy method with the chosen settings (``CE``) on seeds from 4,000,000 on, so
  its worlds are neither the reference's nor those the settings were chosen on; and, to show
  what they change, the same with every draw tilted from the model alone (``CE_ALL_DRAWS``);
- first-mistake splitting (``SPLIT``) on 3,000 seeds from 8,000,000 on (its branching rule was
  chosen on seeds from 5,000,000 and 7,000,000: ``benchmarks/split_branches.py``); its
  episodes are all its flights.

It prints, per estimate, the probability and its interval, whether the reference lies in it,
whether the estimate lies in the reference's interval, the two-sample z of their difference
(each standard error taken as a quarter of its 95% interval's width: |z| < 1.96 is agreement
within both uncertainties), the episodes used and the plain Monte Carlo equivalent of its
standard error, and writes them to --out. The references take about an hour on 2 cores:
--store keeps every episode (a rerun at the same commit reads them back), and --references
names a file of them: read when it exists (with the commit they were flown at), else
written, so the estimates can be rerun at a later commit without flying the references
again. Then the cost of a weighted episode:
yolov8-aot-m0 at N = 60, seeds 0-9, each flown without a tilt and with a tilt equal to the
model (weight 1, every label drawn through the proposal), alternating, after a warm-up; the
ratio of the median wall times (the target: at most 1.1).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "benchmarks" / "models"
CASES = [
    {"model": "near-oracle-3e-3", "objects": 15, "event": "unsafe", "reference": 15_000},
    {"model": "near-oracle-3e-4", "objects": 15, "event": "unsafe", "reference": 100_000},
]
# --once --defensive 0.3: the settings chosen by trying --within (12 to 26 m), --once and
# --defensive on near-oracle-3e-3 on seeds from 1,000,000 and 3,000,000 (the defensive mixture
# bounds every weight by 1 / 0.3, which the distance gate alone did not keep from degenerating
# on fresh seeds); the estimates here fly seeds none of those tries used
CE = ["--method", "ce", "--rounds", "5", "--round-episodes", "200", "--episodes", "2000",
      "--once", "--defensive", "0.3", "--first-seed", "4000000"]  # fmt: skip
CE_ALL_DRAWS = ["--method", "ce", "--rounds", "5", "--round-episodes", "200", "--episodes",
                "2000", "--first-seed", "2000000"]  # fmt: skip
SPLIT = ["--method", "split", "--episodes", "3000", "--first-seed", "8000000"]
TARGET_COST_RATIO = 1.1


def navsim_estimate(case: dict, extra: list[str], store: Path, jobs: int) -> dict:
    """One ``navsim estimate --json`` run of ``case``."""
    model = MODELS / f"{case['model']}.toml"
    command = [
        sys.executable, "-m", "navsim", "estimate", "--agent", str(model),
        "--objects", str(case["objects"]), "--event", case["event"], "--jobs", str(jobs),
        "--out", str(store), "--json", *extra,
    ]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, check=True)
    return json.loads(done.stdout)


def weighted_cost(seeds: int = 10) -> float:
    """Median wall time of a tilted (Q = P) episode over that of a plain one."""
    from navsim.agents import resolve_agent
    from navsim.config import Scenario
    from navsim.episode import run_episode
    from navsim.perception.proposal import tilt_for

    agent = resolve_agent("yolov8-aot-m0")
    scenario = Scenario()
    run_episode(scenario, agent, n_objects=60, seed=0)  # warm-up: kernels loaded
    plain, tilted = [], []
    for seed in range(seeds):
        for times, tilt in ((plain, None), (tilted, tilt_for(agent.model, agent.model))):
            tic = time.perf_counter()
            run_episode(scenario, agent, n_objects=60, seed=seed, tilt=tilt)
            times.append(time.perf_counter() - tic)
    return statistics.median(tilted) / statistics.median(plain)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", default="rare-events-store", help="episode store folder")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes")
    folder = ROOT / "results" / "reference" / "rare-events"
    parser.add_argument("--out", default=str(folder / "validation.json"))
    parser.add_argument("--references", default=str(folder / "references.json"))
    args = parser.parse_args()
    store = Path(args.store)
    store.mkdir(parents=True, exist_ok=True)
    commit = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short=12", "HEAD"], capture_output=True,
        text=True,
    ).stdout.strip()  # fmt: skip
    references = Path(args.references)
    known = json.loads(references.read_text()) if references.exists() else {"commit": commit}
    rows = []
    for case in CASES:
        reference = known.get(case["model"])
        if reference is None or reference["episodes"] != case["reference"]:
            reference = known[case["model"]] = navsim_estimate(
                case, ["--method", "mc", "--episodes", str(case["reference"])], store, args.jobs
            )
            known["commit"] = commit
            references.parent.mkdir(parents=True, exist_ok=True)
            references.write_text(json.dumps(known, indent=2) + "\n")
        p = reference["probability"]
        print(f"{case['model']} N = {case['objects']} {case['event']}: reference {p:.3g} "
              f"[{reference['ci95'][0]:.3g}, {reference['ci95'][1]:.3g}] from "
              f"{reference['episodes']:,} episodes", flush=True)  # fmt: skip
        row = {**case, "reference": reference, "reference_commit": known["commit"], "estimates": {}}
        for name, extra in (("ce", CE), ("ce-all-draws", CE_ALL_DRAWS), ("split", SPLIT)):
            result = navsim_estimate(case, extra, store, args.jobs)
            low, high = result["ci95"]
            equivalent = result["mc_equivalent_episodes"]
            ratio = None if equivalent is None else equivalent / result["episodes"]
            result["reference_inside"] = low <= p <= high
            ref_low, ref_high = reference["ci95"]
            result["inside_reference"] = ref_low <= result["probability"] <= ref_high
            spread = math.hypot((high - low) / 3.92, (ref_high - ref_low) / 3.92)
            result["z_vs_reference"] = (result["probability"] - p) / spread
            result["fewer_than_mc"] = ratio
            row["estimates"][name] = result
            shown = "-" if ratio is None else f"{ratio:.3g}x"
            inside = "inside" if low <= p <= high else "OUTSIDE"
            inside += (
                f", estimate {'inside' if result['inside_reference'] else 'OUTSIDE'} the "
                f"reference's, z {result['z_vs_reference']:+.2f}"
            )
            spread = "seeds" if name == "split" else "ESS"
            print(f"  {name:>12}: {result['probability']:.3g} [{low:.3g}, {high:.3g}], "
                  f"reference {inside}; {result['episodes']:,} episodes, {spread} "
                  f"{result['ess']:.0f}; plain MC would need {shown} as many",
                  flush=True)  # fmt: skip
        rows.append(row)
    ratio = weighted_cost()
    verdict = "ok" if ratio <= TARGET_COST_RATIO else "above the target"
    print(f"weighted episode cost: {ratio:.3f}x an unweighted one (target <= "
          f"{TARGET_COST_RATIO}: {verdict})")  # fmt: skip
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        json.dumps({"commit": commit, "cases": rows, "weighted_cost_ratio": ratio}, indent=2) + "\n"
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
