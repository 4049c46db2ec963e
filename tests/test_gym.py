"""The Gymnasium environment: the checker, the limits, and navsim run reproduced through it."""

import subprocess
import sys

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import navsim
from navsim.agents import resolve_agent
from navsim.config import Scenario
from navsim.episode import Autopilot, run_episode
from navsim.gym import NavigateEnv

PILOT_FIELDS = ("replans", "plan_failures", "no_way_out", "escape_time_s", "guard_brakes")
TIMING = ("planner_s", "wall_s")


@pytest.mark.parametrize("observation", ["objects", "occupancy"])
def test_the_environment_passes_gymnasiums_checker(observation):
    env = gymnasium.make(navsim.ENV_ID, n_objects=15, observation=observation)
    with pytest.warns(UserWarning):  # about unbounded boxes and an unnormalized action only
        check_env(env.unwrapped)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)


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


def test_actions_are_clipped_to_the_drones_limits():
    env = NavigateEnv(n_objects=1)
    env.reset(seed=0)
    for _ in range(5):
        obs, *_ = env.step(np.array([100.0, 0.0, 0.0]))
    speed = np.linalg.norm(obs["state"][3:])
    assert speed == pytest.approx(5 * 2.5 * 0.2)  # full acceleration, not 100 m/s^2
    for _ in range(10):
        obs, *_ = env.step(np.array([100.0, 0.0, 0.0]))
    assert np.linalg.norm(obs["state"][3:]) <= 4.0 + 1e-9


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
    env = NavigateEnv(scenario=scenario, agent=agent, n_objects=n)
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
    _, moving, *_ = env.step(np.array([2.5, 0.0, 0.0]))  # toward the goal (+x)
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
