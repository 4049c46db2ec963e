import json
import math

import numpy as np
import pytest
from conftest import make_world

from navsim.agents import Agent, resolve_agent
from navsim.config import PerceptionConfig, Scenario, ScoringConfig, WorldConfig
from navsim.dynamics import min_time_to_cover, stopping_distance
from navsim.episode import Trace, run_episode
from navsim.geometry import segment_deepening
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
    # every world with a witness path that keeps 0.5 m outside every true zone is completed
    for seed in range(40):
        result = run_episode(scenario, oracle, n_objects=n, seed=seed)
        assert not result.unsafe, (n, seed, result.max_intrusion_m)
        if result.truth_feasible:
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


def test_no_path_means_stuck_from_the_moment_it_comes_to_rest(scenario, oracle):
    # a wall of ood objects across the volume at x = 40: once the oracle sees it, no plan
    wall = [((40.0, y, z), 1.0, OOD) for y in range(0, 81, 8) for z in (4.0, 12.0, 20.0)]
    world = make_world(wall)
    trace = Trace()
    result = run_episode(scenario, oracle, n_objects=len(wall), seed=0, world=world, trace=trace)
    assert result.outcome == "stuck" and result.time_s == scenario.scoring.time_limit_s
    assert result.plan_failures >= 1 and not result.completed and not result.unsafe
    # re-derived from the trace: the first step at rest with no plan, after which none follows
    steps = trace.steps
    rest = next(k for k, s in enumerate(steps) if s["plan"] == -1 and np.linalg.norm(s["v"]) < 1e-9)
    assert rest == len(steps) - 1
    assert result.stuck_since_s == pytest.approx(steps[rest]["t"])
    assert 0 < result.stuck_since_s < 60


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


def test_a_blind_agent_collides_by_a_miss_and_intrudes_by_misclassification(scenario):
    world = make_world([((30.0, 40.0, 12.0), 1.0, ID)])
    result = run_episode(scenario, BLIND, n_objects=1, seed=0, world=world)
    assert result.collided and result.collision_cause == "missed"
    assert result.intrusion_cause == "misclassified"
    assert result.time_in_zones_misclassified_s == result.time_in_zones_s > 0
    assert result.min_zone_margin_m == pytest.approx(-result.max_intrusion_m)


def test_an_object_never_in_range_is_hit_unseen(oracle):
    blind_range = Scenario(perception=PerceptionConfig(range_m=0.5))
    world = make_world([((40.0, 40.0, 12.0), 1.0, ID)])
    result = run_episode(blind_range, oracle, n_objects=1, seed=0, world=world)
    assert result.collided and result.collision_cause == "unseen"
    assert result.intrusion_cause == "unseen"
    assert result.time_in_zones_unseen_s == result.time_in_zones_s


def test_an_obstacle_seen_inside_the_stopping_distance_is_hit_late(oracle):
    # seen 3 m from its centre (2 m from its surface) at full speed: braking takes 3.2 m
    short_range = Scenario(perception=PerceptionConfig(range_m=3.0))
    world = make_world([((40.0, 40.0, 12.0), 1.0, ID)])
    trace = Trace()
    result = run_episode(short_range, oracle, n_objects=1, seed=0, world=world, trace=trace)
    assert result.collided and result.collision_cause == "late"
    first_seen = next(s for s in trace.steps if s["labels"][0] != -1)
    speed = float(np.linalg.norm(first_seen["v"]))
    gap = np.linalg.norm(np.array(first_seen["p"]) - world.centres_m[0]) - 1.0 - 0.25
    assert stopping_distance(speed, short_range.drone) > gap
    # seen early enough, the same object is avoided
    assert not run_episode(Scenario(), oracle, n_objects=1, seed=0, world=world).collided


def trap_scenario():
    """The drone starts 4 m from a bg sphere it believes unknown (inside that 12 m zone) and
    2 m from the surface of a known object right on its cheapest way out (inside its 3 m
    zone too)."""
    scenario = Scenario(world=WorldConfig(start_m=(30.0, 40.0, 12.0)))
    world = make_world(
        [((26.0, 40.0, 12.0), 1.0, BG), ((33.0, 40.0, 12.0), 1.0, ID)], config=scenario.world
    )
    agent = Agent("bg-as-ood", three_way("bg-as-ood", np.array([[1, 0, 0], [0, 1, 0], [0, 1, 0]])))
    return scenario, world, agent


def test_a_trapped_drone_leaves_without_touching_the_obstacle_in_its_way():
    scenario, world, agent = trap_scenario()
    trace = Trace()
    result = run_episode(scenario, agent, n_objects=2, seed=0, world=world, trace=trace)
    assert result.completed and not result.collided
    assert result.escape_time_s > 0
    # the known object's surface kept at least the drone's radius plus the allowance
    assert result.min_dist_id_m >= scenario.drone.radius_m + scenario.planner.body_allowance_m
    # every intrusion is the trap's: inside the known object's zone from the start until out
    assert result.intrusion_cause == "trapped"
    assert result.time_in_zones_trapped_s == result.time_in_zones_s > 0
    assert result.time_in_zones_tracking_s == 0
    inside = [
        np.linalg.norm(np.array(s["p"]) - world.centres_m[1]) - 1.0 < 3.0 for s in trace.steps
    ]
    first_out = inside.index(False)
    assert all(inside[:first_out]) and not any(inside[first_out:])
    assert_plans_keep_bodies(trace, agent, scenario, world)


def assert_plans_keep_bodies(trace, agent, scenario, world):
    """Every plan, against the belief it was made under (the trace's labels at its time),
    keeps r + drone radius + allowance from every believed obstacle's centre up to the goal
    ball, or, starting closer, comes no closer."""
    body_m = scenario.drone.radius_m + scenario.planner.body_allowance_m
    labels_at = {round(s["t"], 6): np.array(s["labels"]) for s in trace.steps}
    clearance = agent.model.clearance_array
    goal = np.array(scenario.world.goal_m)
    checked = 0
    for plan in trace.plans:
        if plan["waypoints"] is None:
            continue
        labels = labels_at[round(plan["t"], 6)]
        obstacle = (labels >= 0) & ~np.isnan(clearance[np.maximum(labels, 0)])
        bodies = np.where(obstacle, world.radii_m + body_m, np.nan)
        chain = np.array(plan["waypoints"])
        inside_goal = np.linalg.norm(chain - goal, axis=1) <= scenario.world.goal_radius_m
        end = int(np.argmax(inside_goal)) + 1 if inside_goal.any() else len(chain)
        for a, b in zip(chain[: end - 1], chain[1:end]):
            assert segment_deepening(a, b, world.centres_m, bodies) >= -1e-9, (plan["t"], a, b)
        checked += 1
    assert checked > 0


@pytest.mark.parametrize("n", [120, 240])
@pytest.mark.parametrize("agent_name", ["yolov8-aot-m1", "frcnn-aot-m0", "binary-t025"])
def test_dense_worlds_every_plan_keeps_the_body_constraint(scenario, n, agent_name):
    agent = resolve_agent(agent_name)
    escapes = 0
    for seed in range(3):
        world = generate_world(scenario.world, scenario.scoring, n, seed)
        trace = Trace()
        result = run_episode(scenario, agent, n_objects=n, seed=seed, world=world, trace=trace)
        assert result.collision_cause != "planner", (agent_name, n, seed)
        assert_plans_keep_bodies(trace, agent, scenario, world)
        escapes += sum(bool(p.get("escape_segments") or p.get("fine")) for p in trace.plans)
    assert escapes > 0  # ways out, or plans on the fine lattices near zones, were exercised


def test_zones_to_the_drones_surface_are_kept_by_the_oracle_and_scored_wider(oracle):
    surface = Scenario(scoring=ScoringConfig(zone_to="surface"))
    for seed in range(8):
        result = run_episode(surface, oracle, n_objects=60, seed=seed)
        assert not result.unsafe, seed
        if result.min_zone_margin_m is not None:
            assert result.min_zone_margin_m >= 0
    # the same hand-built pass scored both ways: the surface rule is one drone radius wider
    world = make_world([((40.0, 46.5, 12.0), 1.0, OOD)])
    centre = run_episode(Scenario(), BLIND, n_objects=1, seed=0, world=world)
    wide = make_world([((40.0, 46.5, 12.0), 1.0, OOD)], zones=[12.25])
    grown = run_episode(surface, BLIND, n_objects=1, seed=0, world=wide)
    assert grown.max_intrusion_m == pytest.approx(centre.max_intrusion_m + 0.25, abs=1e-6)


@pytest.mark.parametrize(
    ("agent_name", "n", "seed"),
    [("oracle", 1200, 0), ("binary-t075", 1200, 1), ("yolov8-aot-m0", 900, 2)],
)
def test_an_episode_that_looks_only_nearby_is_the_episode_that_tests_every_object(
    monkeypatch, agent_name, n, seed
):
    from navsim import physics, spatial
    from navsim.world import World

    side = 300.0
    config = WorldConfig(size_m=(side, side, 24.0), start_m=(2.0, 150.0, 12.0),
                         goal_m=(298.0, 150.0, 12.0))  # fmt: skip
    scenario = Scenario(world=config, scoring=ScoringConfig(time_limit_s=150.0))
    world = generate_world(config, scenario.scoring, n, seed)
    agent = resolve_agent(agent_name)
    nearby = Trace()
    result = run_episode(scenario, agent, n_objects=n, seed=seed, world=world, trace=nearby)
    assert not world.index.whole and physics.physics_window(world) is not None
    # every query tests every object and one MuJoCo model holds every object
    monkeypatch.setattr(spatial, "INDEX_MIN_OBJECTS", 10**9)
    monkeypatch.setattr(physics, "WINDOW_MIN_OBJECTS", 10**9)
    every = World(world.config, world.centres_m, world.radii_m, world.classes, world.zones_m)
    all_trace = Trace()
    reference = run_episode(scenario, agent, n_objects=n, seed=seed, world=every, trace=all_trace)
    assert every.index.whole and physics.physics_window(every) is None
    assert record(result) == record(reference)
    assert nearby.steps == all_trace.steps and nearby.plans == all_trace.plans
    assert result.replans > 5 and result.belief_changes > 50
