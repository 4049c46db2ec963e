"""A planner and a controller of one's own, flown through run_episode and through a sweep."""

import numpy as np
import pytest

from navsim.agents import resolve_agent
from navsim.config import Scenario
from navsim.episode import run_episode
from navsim.stages import (
    Belief,
    Controller,
    GuardedTracker,
    LabelSensor,
    Planner,
    Sensor,
    Stages,
    VoxelBelief,
    VoxelPlanner,
)
from navsim.study.scenario import DEFAULT_SCENARIO, load_scenario, with_overrides
from navsim.study.store import ResultStore, StoreMismatch
from navsim.study.sweep import run_sweep

TIMING = ("planner_s", "wall_s")


class NoWayOut(VoxelPlanner):
    """navsim's planner, except that a drone in a blocked cell hovers instead of leaving."""

    def plan(self, belief, position_m, goal_m):
        if belief.occupancy.blocked[belief.grid.cell_of(position_m)]:
            return None
        return super().plan(belief, position_m, goal_m)


class Hover:
    """A controller that never moves: every command is zero."""

    on_way_out = False

    def __init__(self, scenario):
        del scenario

    def command(self, state, plan):
        return np.zeros(3)

    def path_left_m(self, state):
        return 1.0

    def path_ahead_m(self, state):
        return state.position_m[None, :]


def rows(folder):
    store = ResultStore(folder)
    try:
        table = store.episodes()
    finally:
        store.close()
    return table.drop(columns=[*TIMING, "finished_at"]).sort_values(["agent", "n_objects", "seed"])


def test_navsims_own_stages_meet_the_protocols():
    scenario = Scenario()
    from navsim.world import generate_world

    world = generate_world(scenario.world, scenario.scoring, 15, 0)
    agent = resolve_agent("oracle")
    belief = VoxelBelief(scenario, agent, world)
    assert isinstance(LabelSensor(scenario, agent, world, n_objects=15, seed=0), Sensor)
    assert isinstance(belief, Belief)
    assert isinstance(VoxelPlanner(scenario), Planner)
    assert isinstance(GuardedTracker(scenario, belief), Controller)
    assert isinstance(Hover(scenario), Controller) and isinstance(NoWayOut(scenario), Planner)


def test_a_controller_of_ones_own_flies_the_loop():
    scenario = Scenario()
    record = run_episode(
        scenario, resolve_agent("oracle"), n_objects=30, seed=1, controller=Hover(scenario)
    )
    # it plans (navsim's planner) but never moves: at rest, seeing nothing new, after t = 0,
    # with a plan it does not fly: the episode ends when it has made no progress for 60 s
    assert record.replans >= 1 and record.path_length_m == 0.0
    assert record.outcome == "stuck" and record.stuck_cause == "no_progress"
    assert record.stuck_since_s == pytest.approx(0.2) and record.time_s == pytest.approx(60.0)
    assert not record.unsafe


def test_a_planner_of_ones_own_flies_through_a_sweep_in_its_own_store(tmp_path):
    spec = with_overrides(
        load_scenario(DEFAULT_SCENARIO), agents=["yolov8-aot-m1"], objects=[60], seeds=4
    )
    own = Stages("no-way-out", planner=NoWayOut)
    one = run_sweep(spec, tmp_path / "one", jobs=1, progress=False, stages=own)
    two = run_sweep(spec, tmp_path / "two", jobs=2, progress=False, stages=own)
    assert one.errors == two.errors == 0 and one.ran == two.ran == 4
    mine, again = rows(tmp_path / "one"), rows(tmp_path / "two")
    assert mine.reset_index(drop=True).equals(again.reset_index(drop=True))
    # the same scenario with navsim's planner is another key: never mixed into that folder
    with pytest.raises(StoreMismatch):
        run_sweep(spec, tmp_path / "one", jobs=1, progress=False)
    run_sweep(spec, tmp_path / "navsim", jobs=1, progress=False)
    default = rows(tmp_path / "navsim")
    assert set(mine["scenario_hash"]).isdisjoint(default["scenario_hash"])
    # a drone that may not leave a blocked cell never flies a way out, and hovers where the
    # default planner would have left: it ends stuck at least as often
    assert (mine["escape_time_s"] == 0).all() and (default["escape_time_s"] > 0).any()
    assert (mine["outcome"] == "stuck").sum() >= (default["outcome"] == "stuck").sum()
    assert mine["path_length_m"].tolist() != default["path_length_m"].tolist()
