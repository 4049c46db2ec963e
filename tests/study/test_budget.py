"""Work too large to start: estimates checked against what an episode really allocates."""

import json
import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest

import navsim.study.budget as budget
from navsim.cli.main import main
from navsim.config import Scenario, WorldConfig
from navsim.study.budget import estimate_episode, gib, work_problem


def test_the_per_cell_bytes_are_the_planner_arrays_an_episode_makes():
    from navsim.planner.grid import Occupancy, VoxelGrid
    from navsim.planner.search import _Workspace

    grid = VoxelGrid((40.0, 30.0, 20.0), 2.0)
    cells = math.prod(grid.shape)
    occupancy = Occupancy(grid, np.zeros((60, 3)))
    counts = [occupancy.counts, *occupancy.ways_out()]
    workspaces = [_Workspace(cells), _Workspace(cells)]  # A* and the way out
    arrays = counts + [a for ws in workspaces for a in ws.arrays()]
    assert sum(a.nbytes for a in arrays) == budget.PLANNER_BYTES_PER_CELL * cells
    assert _Workspace.bytes_per_cell == budget.WORKSPACE_BYTES
    assert occupancy.counts.itemsize == budget.COUNT_BYTES


RESIDENT = """
import json, os
import numpy as np
from navsim.agents import resolve_agent
from navsim.config import Scenario, WorldConfig
from navsim.episode import run_episode
from navsim.world import OOD, World

def status(field):
    for line in open("/proc/self/status"):
        if line.startswith(field + ":"):
            return int(line.split()[1]) * 1024

oracle = resolve_agent("oracle")
run_episode(Scenario(), oracle, n_objects=60, seed=1)  # load the compiled kernels
config = WorldConfig(size_m=(322.0, 318.0, 94.0))
# a shell of unknown obstacles around the goal: no path, so the searches visit every cell
rng = np.random.default_rng(0)
directions = rng.normal(size=(60, 3))
directions /= np.linalg.norm(directions, axis=1)[:, None]
centres = np.array(config.goal_m) + 16.0 * directions
world = World(config, centres, np.ones(60), np.full(60, OOD, dtype=np.int8), np.full(60, 12.0))
with open("/proc/self/clear_refs", "w") as refs:
    refs.write("5")  # the peak resident size starts again from the current one
before = status("VmRSS")
result = run_episode(Scenario(world=config), oracle, n_objects=60, seed=1, world=world)
print(json.dumps({"peak": status("VmHWM") - before, "kept": status("VmRSS") - before,
                  "truth_feasible": result.truth_feasible, "outcome": result.outcome}))
"""


@pytest.mark.skipif(not os.access("/proc/self/clear_refs", os.W_OK), reason="needs Linux /proc")
def test_an_episode_whose_searches_visit_every_cell_stays_under_the_estimate():
    # a volume 64 times the paper's: 161 x 159 x 47 cells, 53 MB per search workspace
    scenario = Scenario(world=WorldConfig(size_m=(322.0, 318.0, 94.0)))
    estimate = estimate_episode(scenario, 60)
    assert estimate.grid_shape == (161, 159, 47) and estimate.cells == 161 * 159 * 47
    done = subprocess.run([sys.executable, "-c", RESIDENT], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    measured = json.loads(done.stdout.strip().splitlines()[-1])
    assert measured["outcome"] == "stuck" and not measured["truth_feasible"]
    # what every visited cell writes is really there, kept in the workspace after the episode
    # (g, parent, two stamps and its heap slot: 24 bytes; the heap arrays fill only as deep as
    # the heap grows), and the episode's peak stays under the estimate
    visited = (8 + 4 * 4) * estimate.cells
    assert 0.9 * visited <= measured["kept"] <= measured["peak"] <= estimate.bytes


def test_the_paper_scenario_fits_and_its_estimate_is_small():
    estimate = estimate_episode(Scenario(), 240)
    assert estimate.cells == 40 * 40 * 12
    # the 2 m grid (19,200 cells, 94 bytes each) and 240 objects, the 1 m and 0.5 m lattices
    # (153,600 and 1,228,800 cells, a count grid and a workspace: 46 bytes each) and a 0.5 m
    # feasibility window (56 bytes a cell): 134 MB if every cell of every grid were touched
    fine = (2 + 44) * (153_600 + 1_228_800) + (44 + 8 + 4) * 1_228_800
    assert estimate.bytes == 94 * 19_200 + 1_000 * 240 + fine
    assert work_problem(Scenario(), [15, 240], workers=2, available_bytes=2**31) is None


def test_a_kilometre_volume_is_refused_with_its_size():
    huge = Scenario(world=WorldConfig(size_m=(8000.0, 8000.0, 24.0)))
    problem = work_problem(huge, [60])
    cells = 4000 * 4000 * 12
    assert problem.startswith(f"the planner grid is 4000 x 4000 x 12 = {cells:,} cells ")
    # its fine lattices are past FINE_MAX_CELLS (not used); a feasibility window is at most that
    needs = budget.PLANNER_BYTES_PER_CELL * cells + budget.FEASIBILITY_BYTES_PER_CELL * 2_000_000
    assert f"an episode needs about {gib(needs)}" in problem
    assert problem.endswith("or --allow-large starts it anyway")


def test_a_million_objects_are_refused():
    problem = work_problem(Scenario(), [15, 1_000_000])
    assert problem.startswith("N = 1,000,000 objects is more than the 100,000 checked")


def test_more_workers_than_the_memory_holds_are_refused():
    per_worker = budget.PROCESS_BYTES + estimate_episode(Scenario(), 60).bytes
    fits = math.floor(4 * 2**30 / per_worker)
    assert work_problem(Scenario(), [60], workers=fits, available_bytes=4 * 2**30) is None
    problem = work_problem(Scenario(), [60], workers=fits + 1, available_bytes=4 * 2**30)
    assert problem.startswith(f"{fits + 1} workers need about ")
    assert "4.0 GiB is available: fewer --jobs" in problem


def test_commands_refuse_before_any_work_and_allow_large_overrides(monkeypatch, capsys, tmp_path):
    start = time.monotonic()
    assert main(["run", "--objects", "1000000"]) == 2
    assert time.monotonic() - start < 10  # no world of a million objects was made
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("navsim run: N = 1,000,000 objects")

    monkeypatch.setattr(budget, "MAX_OBJECTS", 10)  # a lower limit, to override cheaply
    assert main(["run", "--objects", "15", "--seed", "1"]) == 2
    assert "N = 15 objects is more than the 10 checked" in capsys.readouterr().err
    assert main(["run", "--objects", "15", "--seed", "1", "--allow-large"]) == 0
    assert "oracle  N=15  seed=1" in capsys.readouterr().out

    out = tmp_path / "out"
    sweep = ["sweep", "--agents", "oracle", "--objects", "15", "--seeds", "1", "--out", str(out)]
    assert main([*sweep, "--no-progress"]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("navsim sweep: N = 15 objects") and not out.exists()
    assert main([*sweep, "--no-progress", "--no-figures", "--allow-large", "--jobs", "1"]) == 0


@pytest.mark.parametrize(
    ("n", "text"), [(0, "0.00 GiB"), (2**29, "0.50 GiB"), (3 * 2**30, "3.0 GiB")]
)
def test_gib(n, text):
    assert gib(n) == text
