"""Sensing in the closed loop, checked from the outside: re-derived from an episode's trace."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from navsim.agents import Agent
from navsim.cli.main import main
from navsim.config import PerceptionConfig, Scenario
from navsim.episode import Trace, run_episode
from navsim.perception.model import three_way

NOISY = np.array([[0.7, 0.2, 0.1], [0.3, 0.5, 0.2], [0.2, 0.3, 0.5]])


def sensing(**fields) -> Scenario:
    return dataclasses.replace(Scenario(), perception=PerceptionConfig(**fields))


def headings(trace: Trace, min_speed: float) -> list[np.ndarray]:
    """The heading at every step, by the rule: velocity direction above min_speed, else held,
    toward the goal at first."""
    start, goal = np.array(trace.world["start_m"]), np.array(trace.world["goal_m"])
    heading = (goal - start) / np.linalg.norm(goal - start)
    out = []
    for step in trace.steps:
        v = np.array(step["v"])
        if np.linalg.norm(v) > min_speed:
            heading = v / np.linalg.norm(v)
        out.append(heading)
    return out


def in_view(trace, fov_deg, min_speed):
    """Per step, the (n,) mask of objects inside the cone."""
    centres = np.array(trace.world["centres_m"])
    cos_half = math.cos(math.radians(fov_deg / 2))
    masks = []
    for step, h in zip(trace.steps, headings(trace, min_speed)):
        d = centres - np.array(step["p"])
        norm = np.linalg.norm(d, axis=1)
        masks.append(d @ h >= norm * cos_half - 1e-12)
    return masks


def line_of_sight(trace):
    """Per step, the (n,) mask of objects no other id/ood sphere hides (segment-sphere test)."""
    centres = np.array(trace.world["centres_m"])
    radii = np.array(trace.world["radii_m"])
    physical = np.array(trace.world["classes"]) != "bg"
    n = len(radii)
    masks = []
    for step in trace.steps:
        p = np.array(step["p"])
        d = centres - p  # (n, 3) segments
        w = centres - p  # (n, 3) occluder offsets
        t = np.clip((d @ w.T) / np.maximum((d * d).sum(1), 1e-300)[:, None], 0, 1)  # (n, n)
        closest = p + t[:, :, None] * d[:, None, :]  # closest point of segment i to centre j
        gap2 = ((closest - centres[None, :, :]) ** 2).sum(-1)
        blocked = (gap2 <= radii[None, :] ** 2) & physical[None, :] & ~np.eye(n, dtype=bool)
        masks.append(~blocked.any(axis=1))
    return masks


def fly(scenario, agent, n=60, seed=2):
    trace = Trace()
    result = run_episode(scenario, agent, n_objects=n, seed=seed, trace=trace)
    return trace, result


@pytest.fixture(scope="module")
def narrow_and_occluded():
    scenario = sensing(fov_deg=90.0, occlusion=True)
    return fly(scenario, Agent("noisy", three_way("noisy", NOISY)))


def test_no_label_is_drawn_outside_the_field_of_view_or_behind_an_obstacle(narrow_and_occluded):
    trace, result = narrow_and_occluded
    view = in_view(trace, 90.0, 0.1)
    sight = line_of_sight(trace)
    looked = 0
    for step, seen, clear in zip(trace.steps, view, sight):
        for i in step["drawn"] + step["missed"]:
            assert seen[i], (step["t"], i)
            assert clear[i], (step["t"], i)
            looked += 1
    assert looked == result.labels_drawn > 50


def test_labels_change_only_where_a_label_was_drawn(narrow_and_occluded):
    trace, _ = narrow_and_occluded
    before = np.full(len(trace.world["radii_m"]), -1)
    for step in trace.steps:
        after = np.array(step["labels"])
        changed = set(np.flatnonzero(after != before))
        assert changed <= set(step["drawn"]), step["t"]
        before = after


def test_the_paper_sensor_draws_what_a_narrow_occluded_one_may_not():
    # the two checks above have power: the omnidirectional sensor draws, in the same world,
    # objects outside a 90 degree cone and objects behind others
    trace, _ = fly(Scenario(), Agent("noisy", three_way("noisy", NOISY)))
    view, sight = in_view(trace, 90.0, 0.1), line_of_sight(trace)
    outside = sum(not view[k][i] for k, s in enumerate(trace.steps) for i in s["drawn"])
    hidden = sum(not sight[k][i] for k, s in enumerate(trace.steps) for i in s["drawn"])
    assert outside > 100 and hidden > 3
    assert all(not s["missed"] for s in trace.steps)


def test_misses_leave_the_belief_and_count_as_draws():
    base = three_way("noisy", NOISY)
    detector = Agent(
        "weak",
        dataclasses.replace(base, detection=np.array([[0.5], [0.3], [0.9]])),
    )
    trace, result = fly(Scenario(), detector)
    missed = [(k, i) for k, s in enumerate(trace.steps) for i in s["missed"]]
    drawn = sum(len(s["drawn"]) for s in trace.steps)
    assert len(missed) > 20 and drawn == result.labels_drawn
    for k, i in missed:
        previous = trace.steps[k - 1]["labels"][i] if k else -1
        assert trace.steps[k]["labels"][i] == previous


def test_a_model_whose_bins_stop_short_of_the_range_is_one_line_exit_2(tmp_path, capsys):
    model = Path(__file__).parent / "scenarios" / "models" / "short-bins.toml"
    trace = tmp_path / "t.json"
    assert main(["run", "--agent", str(model), "--objects", "3", "--trace", str(trace)]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and not trace.exists()
    (line,) = captured.err.splitlines()
    assert line.startswith("navsim run: --agent: model 'short-bins': [detection] range_bins_m")
    assert "below the sensing range" in line


def test_an_agents_own_sensor_flies_as_the_scenarios_would():
    agent = Agent("noisy", three_way("noisy", NOISY))
    own = Agent("noisy", agent.model, perception=PerceptionConfig(fov_deg=90.0, occlusion=True))
    by_scenario = run_episode(sensing(fov_deg=90.0, occlusion=True), agent, n_objects=60, seed=2)
    by_agent = run_episode(Scenario(), own, n_objects=60, seed=2)
    paper = run_episode(Scenario(), agent, n_objects=60, seed=2)
    timing = ("planner_s", "wall_s")

    def record(result):
        return {k: v for k, v in result.to_dict().items() if k not in timing}

    assert record(by_agent) == record(by_scenario) != record(paper)


def test_the_sensing_study_runs(tmp_path, capsys):
    import pandas as pd

    from navsim.study.scenario import SCENARIO_DIR

    out = tmp_path / "out"
    argv = ["sweep", str(SCENARIO_DIR / "sensing.toml"), "--objects", "30", "--seeds", "1"]
    assert main([*argv, "--jobs", "1", "--no-progress", "--no-figures", "--out", str(out)]) == 0
    capsys.readouterr()
    table = pd.read_csv(out / "episodes.csv")
    assert len(table) == 15 and set(table["status"]) == {"ok"}
    assert set(table["model"]) == {"oracle", "yolov8-aot-m0", "yolov8-aot-m1"}
