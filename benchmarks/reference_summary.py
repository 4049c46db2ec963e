"""The numbers docs/studies/paper.md quotes from the default sweep (results/reference/paper).

Run: python benchmarks/reference_summary.py [FOLDER]

Prints, from the folder's episodes.csv: feasibility per N, the oracle's completion of the
feasible worlds, the outcomes and stuck causes, every collision with its cause, the timeouts
that stood still, and the rates the comparison with the paper uses.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd


def main() -> None:
    folder = Path(sys.argv[1] if len(sys.argv) > 1 else "results/reference/paper")
    e = pd.read_csv(folder / "episodes.csv")
    oracle = e[e["agent"] == "oracle"]
    print("N  feasible  infeasible  undecided  oracle completed (of feasible)  oracle unsafe")
    for n, g in oracle.groupby("n_objects"):
        feasible = g["truth_feasible"] == True  # noqa: E712
        print(f"{n:>3} {feasible.sum():>9} {(g['truth_feasible'] == False).sum():>11} "  # noqa: E712
              f"{g['truth_feasible'].isna().sum():>10} {g[feasible]['completed'].sum():>13}"
              f"/{feasible.sum():<3} {g['unsafe'].sum():>30}")  # fmt: skip
    print("outcomes:", e["outcome"].value_counts().to_dict())
    print("stuck causes:", e["stuck_cause"].value_counts().to_dict(),
          "proven:", int(e["stuck_proven"].fillna(False).astype(bool).sum()))  # fmt: skip
    hits = e[e["outcome"] == "collision"]
    print(f"collisions: {len(hits)}")
    for _, r in hits.iterrows():
        print(f"  {r['agent']} N={r['n_objects']} seed={r['seed']}: {r['collision_class']} "
              f"{r['collision_cause']}")  # fmt: skip
    print("timeouts:", int((e["outcome"] == "timeout").sum()))
    table = e.groupby(["agent", "n_objects"])[["completed", "unsafe", "safe_mission"]].mean()
    pd.set_option("display.width", 200)
    for metric in ("completed", "unsafe", "safe_mission"):
        print(f"\n{metric} rate")
        print(table[metric].unstack().round(2).to_string())
    flown = e.assign(flight=e["time_s"].where(e["outcome"] != "stuck", e["stuck_since_s"]))
    share = flown.groupby("agent")["escape_time_s"].sum() / flown.groupby("agent")["flight"].sum()
    print("\nshare of flight on ways out:", share.round(2).to_dict())


if __name__ == "__main__":
    main()
