"""Wall time of the default sweep (scenarios/paper.toml: 1,960 episodes) on this machine.

Run: python benchmarks/sweep_wall.py [--integrator rk4 euler] [--jobs N] [--seeds K]
     [--scenario FILE]

To compare with an earlier commit in one session: check it out elsewhere (``git worktree add
/tmp/base COMMIT``) and run this script with ``PYTHONPATH=/tmp/base`` and ``--scenario
/tmp/base/scenarios/paper.toml``, then as usual, one after the other on an idle machine.

Each integrator runs the full paper grid into a fresh temporary folder through the same code
path as `navsim sweep` (loky workers, SQLite store, CSV exports), so the figure includes worker
start-up and the store. Prints wall seconds, episodes per second and the summed per-episode
CPU time (from the store's wall_s column), whose ratio to the wall time is the parallel speed-up.
"""

from __future__ import annotations

import argparse
import re
import sqlite3
import tempfile
import time
from pathlib import Path

from navsim.study.scenario import DEFAULT_SCENARIO, load_scenario, with_overrides
from navsim.study.sweep import run_sweep


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--integrator", nargs="+", default=["rk4", "euler"])
    parser.add_argument("--jobs", type=int, default=None)
    parser.add_argument("--seeds", type=int, default=None)
    parser.add_argument("--scenario", default=str(DEFAULT_SCENARIO))
    args = parser.parse_args()
    text = Path(args.scenario).read_text()
    print(f"{'integrator':>10} {'episodes':>9} {'wall s':>8} {'ep/s':>7} {'sum episode s':>14}")
    for integrator in args.integrator:
        with tempfile.TemporaryDirectory() as tmp:
            scenario = Path(tmp) / "paper.toml"
            scenario.write_text(re.sub(r'integrator = "\w+"', f'integrator = "{integrator}"', text))
            spec = with_overrides(load_scenario(scenario), seeds=args.seeds)
            tic = time.perf_counter()
            outcome = run_sweep(spec, Path(tmp) / "out", jobs=args.jobs, progress=False)
            wall = time.perf_counter() - tic
            with sqlite3.connect(Path(tmp) / "out" / "results.sqlite") as db:
                summed = db.execute("SELECT SUM(wall_s) FROM episodes").fetchone()[0]
            print(
                f"{integrator:>10} {outcome.ran:>9} {wall:>8.1f} {outcome.ran / wall:>7.1f} "
                f"{summed:>14.1f}"
            )


if __name__ == "__main__":
    main()
