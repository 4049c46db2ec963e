"""Stuck means what it says, re-derived from traces: no livelock, no path the belief admits."""

import numpy as np
import pytest

from navsim.episode import REST_SPEED_MPS, Trace, run_episode
from navsim.planner.feasibility import decide, spheres_outside
from navsim.study.scenario import DEFAULT_SCENARIO, load_scenario

PAPER = load_scenario(DEFAULT_SCENARIO)
AGENTS = list(PAPER.run_agents)
FINER = (2.0, 1.0, 0.5, 0.25)
"""One level finer than the planner's finest lattice, for the check that it missed no path."""


def flown(agent, n, seed):
    trace = Trace()
    record = run_episode(PAPER.scenario, PAPER.agents[agent], n_objects=n, seed=seed, trace=trace)
    return record, trace


def positions(trace):
    return np.array([s["p"] for s in trace.steps]), np.array([s["t"] for s in trace.steps])


def believed_zones(trace, agent):
    """(centres, zone radius = clearance + radius) of what the last step's labels believe."""
    world = trace.world
    centres, radii = np.array(world["centres_m"]), np.array(world["radii_m"])
    labels = np.array(trace.steps[-1]["labels"])
    clearance = PAPER.agents[agent].model.clearance_array
    zones = np.where(labels >= 0, clearance[np.maximum(labels, 0)], np.nan) + radii
    return centres, zones


def test_a_drone_flying_at_full_acceleration_is_not_at_rest():
    # the issue's example: |v| was below 1e-9 at the start of the last step only
    record, trace = flown("binary-t025", 60, 12)
    assert record.stuck_since_s is None or record.stuck_since_s < 119.8
    if record.outcome == "stuck" and record.stuck_cause == "no_path":
        p, t = positions(trace)
        v = np.array([s["v"] for s in trace.steps])
        a = np.array([s["a"] for s in trace.steps])
        still = t >= record.stuck_since_s - 1e-9
        assert np.all(np.linalg.norm(v[still], axis=1) < REST_SPEED_MPS)
        dt = PAPER.scenario.drone.dt_s
        assert np.all(np.linalg.norm(a[still], axis=1) * dt < REST_SPEED_MPS)


def test_the_issues_livelock_ends_with_a_stated_outcome():
    # it moved less than 0.013 m over its last 60 s, on a way out, until the time limit
    record, trace = flown("binary-t025", 180, 16)
    assert record.outcome != "timeout"
    if record.outcome == "stuck":
        assert record.stuck_cause in ("no_path", "no_progress")


@pytest.mark.parametrize("n_objects", [120, 180, 240])
def test_no_stuck_drone_had_a_path_and_no_timeout_stood_still(n_objects):
    scenario, margin = PAPER.scenario, PAPER.scenario.scoring.feasibility_margin_m
    goal = np.array(scenario.world.goal_m)
    stuck = 0
    for seed in range(3):
        for agent in AGENTS:
            record, trace = flown(agent, n_objects, seed)
            p, t = positions(trace)
            if record.outcome == "timeout":
                # re-derived from the trajectory: it moved in its last 60 s
                then = np.searchsorted(t, t[-1] - 60.0)
                assert np.linalg.norm(p[-1] - p[then]) >= 0.5, (agent, seed)
            if record.outcome != "stuck":
                continue
            stuck += 1
            # what the labels at the end believe, each zone grown by the margin; a zone the
            # drone is already within binds only as far as it is (it may leave it)
            centres, zones = believed_zones(trace, agent)
            centres, radii = spheres_outside(p[-1], centres, zones, margin)
            verdict = decide(scenario.world.size_m, centres, radii, p[-1], goal,
                             scenario.world.goal_radius_m, cells_m=FINER)  # fmt: skip
            assert verdict.feasible is not True, (agent, seed, record.stuck_cause)
    assert stuck  # the dense worlds hold stuck drones to check
