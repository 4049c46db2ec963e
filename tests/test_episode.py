import json
import math

import numpy as np
import pytest
from conftest import make_world

from navsim.agents import Agent, resolve_agent
from navsim.dynamics import min_time_to_cover
from navsim.episode import Trace, ground_truth_plan, run_episode
from navsim.perception.model import three_way
from navsim.world import BG, ID, OOD, generate_world

TIMING = ("planner_s", "wall_s")
BLIND = Agent("blind", three_way("blind", np.tile([0.0, 0.0, 1.0], (3, 1))))
NOISY = Agent(
    "noisy", three_way("noisy", np.array([[0.7, 0.2, 0.1], [0.3, 0.5, 0.2], [0.2, 0.3, 0.5]]))
)


def record(result):
    return {k: v for k, v in result.to_dict().items() if k not in TIMING}


@pytest.fixture(scope="module")
def oracle():
    return resolve_agent("oracle")


def test_empty_world_time_is_within_ten_percent_of_the_minimum(scenario, oracle):
    result = run_episode(scenario, oracle, n_objects=0, seed=0)
    start, goal = np.array(scenario.world.start_m), np.array(scenario.world.goal_m)
    distance = np.linalg.norm(goal - start) - scenario.world.goal_radius_m
    best = min_time_to_cover(distance, scenario.drone.max_accel_mps2, scenario.drone.max_speed_mps)
    assert result.outcome == "goal" and result.safe_mission
    assert best <= result.time_s <= 1.1 * best
    assert result.path_length_m == pytest.approx(distance, abs=0.1)


@pytest.mark.parametrize("n", [15, 30, 60, 90, 120, 180, 240])
def test_oracle_is_never_unsafe_and_completes_what_the_truth_allows(scenario, oracle, n):
    for seed in range(40):
        result = run_episode(scenario, oracle, n_objects=n, seed=seed)
        assert not result.unsafe, (n, seed, result.max_intrusion_m)
        if n <= 30:
            world = generate_world(scenario.world, scenario.scoring, n, seed)
            if ground_truth_plan(scenario, world) is not None:
                assert result.completed, (n, seed, result.outcome)


def test_blind_agent_flies_into_an_id_object_and_collides(scenario):
    world = make_world([((30.0, 40.0, 12.0), 1.0, ID), ((15.0, 40.0, 12.0), 1.0, BG)])
    result = run_episode(scenario, BLIND, n_objects=2, seed=0, world=world)
    assert result.outcome == "collision" and result.collided and result.unsafe
    assert result.collision_object == 0 and result.collision_class == "id"
    assert not result.completed and not result.safe_mission
    # it flew straight through the bg object first, and into the id zone before the contact
    assert result.min_dist_bg_m < 0
    # contact comes when the centre is one drone radius (0.25 m) from the surface
    assert result.intruded and 3.0 - 0.25 - 0.02 < result.max_intrusion_m < 3.0 - 0.25 + 0.1
    assert result.time_s < 10.0


def test_blind_agent_passes_through_background_to_the_goal(scenario):
    world = make_world([((30.0, 40.0, 12.0), 1.5, BG), ((50.0, 40.0, 12.0), 1.0, BG)])
    result = run_episode(scenario, BLIND, n_objects=2, seed=0, world=world)
    assert result.outcome == "goal" and result.safe_mission
    assert result.min_dist_bg_m < -1.0


def test_intrusion_without_collision_is_unsafe(scenario):
    # an ood object 5 m off the straight line: inside its 12 m zone, never touched
    world = make_world([((40.0, 46.5, 12.0), 1.0, OOD)])
    result = run_episode(scenario, BLIND, n_objects=1, seed=0, world=world)
    assert result.completed and not result.collided
    assert result.intruded and result.unsafe and not result.safe_mission
    assert result.min_dist_ood_m == pytest.approx(5.5, abs=0.05)
    assert result.max_intrusion_m == pytest.approx(12.0 - 5.5, abs=0.05)
    # the 12 m zone spans sqrt(13^2 - 6.5^2) either side of x = 40, flown at 4 m/s
    assert result.time_in_zones_s == pytest.approx(2 * math.sqrt(13**2 - 6.5**2) / 4.0, abs=0.1)


def test_no_path_means_hover_until_the_time_limit(scenario, oracle):
    # a wall of ood objects across the volume at x = 40: once the oracle sees it, no plan
    wall = [((40.0, y, z), 1.0, OOD) for y in range(0, 81, 8) for z in (4.0, 12.0, 20.0)]
    world = make_world(wall)
    result = run_episode(scenario, oracle, n_objects=len(wall), seed=0, world=world)
    assert result.outcome == "timeout" and result.time_s == scenario.scoring.time_limit_s
    assert result.plan_failures >= 1 and not result.completed and not result.unsafe


def test_same_seed_gives_identical_records(scenario):
    first = run_episode(scenario, NOISY, n_objects=60, seed=7)
    again = run_episode(scenario, NOISY, n_objects=60, seed=7)
    assert json.dumps(record(first)) == json.dumps(record(again))
    assert first.labels_drawn > 0


def test_agents_at_one_seed_fly_the_same_world_but_see_it_differently(scenario, oracle):
    a = run_episode(scenario, NOISY, n_objects=30, seed=2)
    b = run_episode(scenario, oracle, n_objects=30, seed=2)
    assert record(a) != record(b)


def test_trace_holds_every_control_step(scenario, tmp_path):
    trace = Trace()
    result = run_episode(scenario, NOISY, n_objects=30, seed=4, trace=trace)
    path = tmp_path / "trace.json"
    trace.write(path)
    document = json.loads(path.read_text())
    assert document["result"]["outcome"] == result.outcome
    assert len(document["world"]["radii_m"]) == 30
    steps = document["steps"]
    dt = scenario.drone.dt_s
    assert [s["t"] for s in steps[:3]] == pytest.approx([0.0, dt, 2 * dt])
    assert all(len(s["labels"]) == 30 for s in steps)
    assert len(document["plans"]) == result.replans
    speeds = [np.linalg.norm(s["v"]) for s in steps]
    accels = [np.linalg.norm(s["a"]) for s in steps]
    assert max(speeds) <= 4.0 + 1e-9 and max(accels) <= 2.5 + 1e-9
