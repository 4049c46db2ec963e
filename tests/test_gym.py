"""The Gymnasium environment: the checker, the spaces, the limits, and navsim run reproduced
through it."""

import math
import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

import navsim
from navsim.agents import resolve_agent
from navsim.config import Scenario
from navsim.episode import Autopilot, run_episode
from navsim.gym import OBJECT_FEATURES, NavigateEnv
from navsim.world import BG, ID, OOD

PILOT_FIELDS = ("replans", "plan_failures", "no_way_out", "escape_time_s", "guard_brakes")
TIMING = ("planner_s", "wall_s")


@pytest.mark.parametrize("observation", ["objects", "occupancy"])
def test_the_environment_passes_gymnasiums_checker_without_a_warning(observation):
    env = gymnasium.make(navsim.ENV_ID, observation=observation)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning fails the test
        check_env(env.unwrapped)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)


def test_the_physical_action_units_warn_only_about_the_action_space():
    env = gymnasium.make(navsim.ENV_ID, n_objects=15, action_units="mps2")
    assert env.action_space == spaces.Box(-2.5, 2.5, shape=(3,), dtype=np.float64)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert caught and all("action space" in str(w.message) for w in caught), caught


def test_the_default_spaces_are_float32_a_unit_action_and_flat_observations():
    env = NavigateEnv(n_objects=7)
    assert env.action_space == spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
    shapes = {key: space.shape for key, space in env.observation_space.spaces.items()}
    assert shapes == {"state": (6,), "goal": (3,), "objects": (28,), "labels": (7,), "mask": (7,)}
    for space in env.observation_space.spaces.values():
        assert isinstance(space, spaces.Box) and space.dtype == np.float32
        assert np.isfinite(space.low).all() and np.isfinite(space.high).all()
    occupancy = NavigateEnv(n_objects=7, observation="occupancy")
    assert occupancy.occupancy_shape == (40, 40, 12)  # the paper's volume at 2 m
    assert occupancy.observation_space["occupancy"].shape == (40 * 40 * 12,)


def test_defaults_are_the_paper_scenario_the_oracle_and_thirty_objects():
    env = gymnasium.make(navsim.ENV_ID).unwrapped
    assert isinstance(env, NavigateEnv)
    assert env.agent.name == "oracle" and env.n_objects == 30
    assert env.scenario.name == "paper"
    obs, info = env.reset(seed=4)
    np.testing.assert_array_equal(obs["state"][:3], env.scenario.world.start_m)
    assert info["seed"] == 4 and obs["mask"].sum() > 0  # objects within 30 m at the start
    again, _ = env.reset(seed=4)
    assert all(np.array_equal(obs[k], again[k]) for k in obs)


def one_step_from_rest(action, action_units: str = "normalized") -> tuple[np.ndarray, float]:
    """The velocity change over the first control step under ``action`` (m/s), and dt (s)."""
    env = NavigateEnv(n_objects=1, action_units=action_units)
    env.reset(seed=0)
    before = env.episode.physics.velocity_mps.copy()
    env.step(action)
    return env.episode.physics.velocity_mps - before, env.scenario.drone.dt_s


@pytest.mark.parametrize(
    ("action", "fraction"),
    [
        ((1.0, 0.0, 0.0), (1.0, 0.0, 0.0)),  # full acceleration along x
        ((0.0, -0.5, 0.0), (0.0, -0.5, 0.0)),  # half of it, backwards along y
        ((0.0, 0.0, 0.25), (0.0, 0.0, 0.25)),
        ((1.0, 1.0, 1.0), tuple([1 / math.sqrt(3)] * 3)),  # a corner: the norm limit, same way
        ((40.0, 0.0, 0.0), (1.0, 0.0, 0.0)),  # beyond the box: clipped to the limit
    ],
)
def test_a_normalized_action_is_a_fraction_of_the_acceleration_limit(action, fraction):
    accel = 2.5  # drone.max_accel_mps2, m/s^2
    change, dt = one_step_from_rest(np.array(action, dtype=np.float32))
    # the double integrator's velocity is exact: dv = a dt, a = action * max_accel (norm-clipped)
    np.testing.assert_allclose(change, np.array(fraction) * accel * dt, rtol=0, atol=1e-12)


def test_the_physical_units_take_the_acceleration_itself():
    in_mps2, dt = one_step_from_rest(np.array([1.25, 0.0, -1.25]), action_units="mps2")
    normalized, _ = one_step_from_rest(np.array([0.5, 0.0, -0.5], dtype=np.float32))
    np.testing.assert_allclose(in_mps2, [1.25 * dt, 0.0, -1.25 * dt], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(in_mps2, normalized)


@pytest.mark.parametrize(("action_units", "push"), [("normalized", 40.0), ("mps2", 100.0)])
def test_actions_are_clipped_to_the_drones_limits(action_units, push):
    env = NavigateEnv(n_objects=1, action_units=action_units)
    env.reset(seed=0)
    for _ in range(5):
        obs, *_ = env.step(np.array([push, 0.0, 0.0]))
    speed = np.linalg.norm(obs["state"][3:])
    assert speed == pytest.approx(5 * 2.5 * 0.2)  # full acceleration, no more
    for _ in range(10):
        obs, *_ = env.step(np.array([push, 0.0, 0.0]))
    assert np.linalg.norm(env.episode.physics.velocity_mps) <= 4.0 * (1 + 1e-9)
    assert env.observation_space.contains(obs)


def test_the_observation_layout_and_the_label_names():
    env = NavigateEnv(n_objects=30)
    assert env.label_names == ("id", "ood", "bg") and OBJECT_FEATURES[3] == "radius_m"
    obs, _ = env.reset(seed=4)
    assert all(value.dtype == np.float32 for value in obs.values())
    world, labels = env.episode.world, env.episode.sensor.labels
    seen = labels >= 0
    assert seen.any() and not seen.all()
    np.testing.assert_array_equal(obs["labels"], labels)
    np.testing.assert_array_equal(obs["mask"], seen)
    objects = obs["objects"].reshape(30, 4)  # object i at [4 i : 4 i + 4]
    np.testing.assert_array_equal(objects[seen, :3], world.centres_m[seen].astype(np.float32))
    np.testing.assert_array_equal(objects[seen, 3], world.radii_m[seen].astype(np.float32))
    assert not objects[~seen].any()  # zeros where never observed
    # the oracle labels every object as what it is: label_names[labels[i]] is its true class
    names = {ID: "id", OOD: "ood", BG: "bg"}
    for i in np.flatnonzero(seen):
        assert env.label_names[int(obs["labels"][i])] == names[int(world.classes[i])]
    np.testing.assert_array_equal(obs["goal"], env.scenario.world.goal_m)
    assert NavigateEnv(agent="binary-t075", n_objects=3).label_names == ("object", "none")


def test_the_occupancy_observation_is_the_belief_grid_flattened_in_c_order():
    env = NavigateEnv(n_objects=30, observation="occupancy")
    obs, _ = env.reset(seed=4)
    grid = obs["occupancy"].reshape(env.occupancy_shape)
    np.testing.assert_array_equal(grid, env.episode.belief.occupancy.blocked)
    assert grid.any()


def test_the_same_seed_and_actions_give_the_same_observations():
    actions = np.random.default_rng(0).uniform(-1, 1, size=(40, 3)).astype(np.float32)

    def flight() -> list:
        env = NavigateEnv(n_objects=30)
        steps = [env.reset(seed=7)[0]]
        for action in actions:
            obs, reward, terminated, truncated, _ = env.step(action)
            steps.append({**obs, "reward": reward})
            if terminated or truncated:
                break
        return steps

    first, second = flight(), flight()
    assert len(first) == len(second)
    for a, b in zip(first, second, strict=True):
        assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def test_info_t_s_is_the_step_end_and_the_records_time_s_the_arrival():
    env = NavigateEnv(n_objects=1)
    env.reset(seed=0)
    dt = env.scenario.drone.dt_s
    for k in range(1, 1000):
        _, _, terminated, truncated, info = env.step(np.array([1.0, 0.0, 0.0], dtype=np.float32))
        assert info["t_s"] == k * dt
        if terminated or truncated:
            break
    record = info["episode"]
    assert record["outcome"] == "goal"
    # the arrival, at the physics sub-step, within the last control step
    assert info["t_s"] - dt < record["time_s"] <= info["t_s"]
    substeps = (record["time_s"] - (info["t_s"] - dt)) / env.scenario.drone.physics_timestep_s
    assert substeps == pytest.approx(round(substeps), abs=1e-6)


def fly(env: NavigateEnv, seed: int):
    """navsim's own planner and tracker as the policy, through the environment."""
    env.reset(seed=seed)
    pilot = Autopilot(env.episode)
    rewards = []
    while True:
        accel = pilot.act()
        action = np.zeros(3) if accel is None else accel
        _, reward, terminated, truncated, info = env.step(action)
        rewards.append(reward)
        pilot.after_step()
        if terminated or truncated:
            return info["episode"], pilot.finish(), terminated, rewards


@pytest.mark.parametrize(
    ("agent", "n", "seed", "outcome"),
    [
        ("oracle", 30, 1, "goal"),
        ("frcnn-aot-m0", 180, 0, "collision"),
        ("binary-t075", 60, 37, "collision"),
        ("oracle", 120, 4, "stuck"),
    ],
)
def test_the_autopilot_through_the_environment_reproduces_navsim_run(agent, n, seed, outcome):
    scenario = Scenario()
    # the planner's accelerations as they are: the physical action units
    env = NavigateEnv(scenario=scenario, agent=agent, n_objects=n, action_units="mps2")
    record, pilot, terminated, rewards = fly(env, seed)
    expected = run_episode(scenario, resolve_agent(agent), n_objects=n, seed=seed).to_dict()
    assert expected["outcome"] == outcome
    assert terminated == (outcome in ("goal", "collision"))
    for field, value in expected.items():
        if field in TIMING:
            continue
        if field in PILOT_FIELDS:
            assert record[field] == 0  # the environment cannot know who planned
            continue
        assert record[field] == value, field
    assert pilot.replans == expected["replans"]
    assert pilot.plan_failures == expected["plan_failures"]
    assert round(pilot.escape_steps * scenario.drone.dt_s, 9) == expected["escape_time_s"]
    if outcome == "goal":
        assert rewards[-1] > 5  # the goal bonus
    if outcome == "collision":
        assert rewards[-1] < -50  # the collision penalty


def test_the_reward_counts_progress_and_believed_zones():
    env = NavigateEnv(n_objects=15)
    env.reset(seed=2)
    _, first, *_ = env.step(np.zeros(3))
    assert first == pytest.approx(-env.reward_weights.step_cost)  # at rest: only the cost
    _, moving, *_ = env.step(np.array([1.0, 0.0, 0.0]))  # full acceleration toward the goal (+x)
    assert moving > 0


@pytest.mark.parametrize(
    "imports",
    [
        "import navsim; import gymnasium",
        "import gymnasium; import navsim",
        "import navsim; from gymnasium import spaces; import gymnasium",
        "import navsim.gym; import gymnasium",
    ],
)
def test_the_environment_is_registered_whichever_is_imported_first(imports):
    code = f"{imports}; print(navsim.ENV_ID in gymnasium.registry)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "True"


def test_the_command_line_imports_neither_gymnasium_nor_numpy_to_start():
    code = "import navsim.cli.main, sys; print(sorted({'gymnasium', 'numpy'} & set(sys.modules)))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"
