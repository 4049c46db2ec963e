"""Work too large to start: estimates checked against what an episode really allocates."""

import math
import time
import tracemalloc

import pytest

import navsim.study.budget as budget
from navsim.agents import resolve_agent
from navsim.cli.main import main
from navsim.config import Scenario, WorldConfig
from navsim.episode import run_episode
from navsim.study.budget import estimate_episode, gib, work_problem

ORACLE = resolve_agent("oracle")
MODELS = [resolve_agent(n).model for n in ("oracle", "binary-t025", "yolov8-aot-m1")]


def test_the_estimate_bounds_what_an_episode_allocates():
    # a volume 64 times the paper's: the planner grid dominates, as in the refused cases; its
    # shape is used by no other test, so the search workspaces (kept per shape) are new
    scenario = Scenario(world=WorldConfig(size_m=(322.0, 318.0, 94.0)))
    run_episode(Scenario(), ORACLE, n_objects=60, seed=1)  # compile and load the kernels first
    tracemalloc.start()
    try:
        run_episode(scenario, ORACLE, n_objects=60, seed=1)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    estimate = estimate_episode(scenario, 60, [ORACLE.model])
    assert estimate.grid_shape == (161, 159, 47) and estimate.cells == 161 * 159 * 47
    # numpy's allocations (MuJoCo's own are not traced) stay under the estimate, and the
    # counted grids are really there: the count grids, one workspace and a blocked grid
    one_workspace = (2 * 4 + 8 * 8 + 1) * estimate.cells
    assert 0.99 * one_workspace <= peak <= estimate.bytes


def test_the_paper_scenario_fits_and_its_estimate_is_small():
    estimate = estimate_episode(Scenario(), 240, MODELS)
    assert estimate.cells == 40 * 40 * 12
    assert estimate.bytes < 5 * 2**20
    assert work_problem(Scenario(), [15, 240], MODELS, workers=2, available_bytes=2**31) is None


def test_a_kilometre_volume_is_refused_with_its_size():
    huge = Scenario(world=WorldConfig(size_m=(8000.0, 8000.0, 24.0)))
    problem = work_problem(huge, [60], MODELS)
    cells = 4000 * 4000 * 12
    assert problem.startswith(f"the planner grid is 4000 x 4000 x 12 = {cells:,} cells ")
    assert f"an episode needs about {gib(budget.PLANNER_BYTES_PER_CELL * cells)}" in problem
    assert problem.endswith("or --allow-large starts it anyway")


def test_a_million_objects_are_refused():
    problem = work_problem(Scenario(), [15, 1_000_000], MODELS)
    assert problem.startswith("N = 1,000,000 objects is more than the 10,000 checked")


def test_more_workers_than_the_memory_holds_are_refused():
    per_worker = budget.PROCESS_BYTES + estimate_episode(Scenario(), 60, MODELS).bytes
    fits = math.floor(4 * 2**30 / per_worker)
    assert work_problem(Scenario(), [60], MODELS, workers=fits, available_bytes=4 * 2**30) is None
    problem = work_problem(Scenario(), [60], MODELS, workers=fits + 1, available_bytes=4 * 2**30)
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
