"""The environment as RL libraries take it: Stable-Baselines3's checker and PPO without a
warning, and the examples of docs/rl.md run as written.

Stable-Baselines3 (and the torch it pulls in) is the ``rl`` extra, never a dependency: the tests
that need it skip where it is not installed.
"""

import re
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest

import navsim
from navsim.config import Scenario, ScoringConfig, WorldConfig
from navsim.gym import NavigateEnv

DOCS = Path(__file__).resolve().parents[1] / "docs" / "rl.md"

SMALL_WORLD = Scenario(
    world=WorldConfig(
        size_m=(30.0, 30.0, 12.0), start_m=(2.0, 15.0, 6.0), goal_m=(28.0, 15.0, 6.0)
    ),
    scoring=ScoringConfig(time_limit_s=30.0),
    name="small",
)
"""A 30 m x 30 m x 12 m volume, a 26 m mission, 30 s: the docs' small world."""


def example(marker: str) -> str:
    """The python code block of docs/rl.md after ``<!-- example: MARKER -->``."""
    text = DOCS.read_text()
    start = text.index(f"<!-- example: {marker} -->")
    return re.search(r"```python\n(.*?)```", text[start:], re.S).group(1)


def run_example(code: str) -> None:
    """Run a docs example as a script of its own."""
    exec(compile(code, str(DOCS), "exec"), {"__name__": "__docs__"})


@pytest.fixture
def sb3():
    """Stable-Baselines3, or a skip where it is not installed (the ``rl`` extra)."""
    return pytest.importorskip("stable_baselines3")


def test_every_python_block_of_the_page_is_an_example_a_test_runs():
    text = DOCS.read_text()
    markers = re.findall(r"<!-- example: (\w+) -->\n```python\n", text)
    assert len(re.findall(r"```python\n", text)) == len(markers)
    assert sorted(markers) == ["labels", "times", "train"]


@pytest.mark.parametrize("observation", ["objects", "occupancy"])
def test_stable_baselines3s_checker_gives_no_warning(sb3, observation):
    from stable_baselines3.common.env_checker import check_env

    env = gymnasium.make(navsim.ENV_ID, observation=observation)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning fails the test
        check_env(env.unwrapped)


def test_flattened_for_an_mlp_policy_it_passes_too(sb3):
    from stable_baselines3.common.env_checker import check_env

    env = gymnasium.wrappers.FlattenObservation(NavigateEnv(n_objects=15))
    assert env.observation_space.shape == (6 + 3 + 4 * 15 + 15 + 15,)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env)


def test_the_physical_action_units_draw_sb3s_action_space_warnings_only(sb3):
    from stable_baselines3.common.env_checker import check_env

    env = NavigateEnv(n_objects=15, action_units="mps2")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    assert caught and all("action space" in str(w.message) for w in caught), caught


@pytest.mark.parametrize("observation", ["objects", "occupancy"])
def test_ppo_trains_a_few_steps_on_a_small_world_without_a_warning(sb3, observation):
    env = gymnasium.make(navsim.ENV_ID, scenario=SMALL_WORLD, n_objects=5, observation=observation)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = sb3.PPO(
            "MultiInputPolicy", env, n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu"
        )  # fmt: skip
        model.learn(total_timesteps=64)
    assert model.num_timesteps == 64
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action)
    env.step(action)


def test_the_training_example_runs_as_written_with_fewer_steps(sb3, capsys):
    code, replaced = re.subn(r"^TIMESTEPS = .*$", "TIMESTEPS = 256", example("train"), flags=re.M)
    assert replaced == 1  # the only change: one rollout instead of eight
    run_example(code)
    printed = capsys.readouterr().out
    assert re.fullmatch(
        r"(goal|collision|timeout|stuck) after [0-9.]+ s, [0-9.]+ m flown\n", printed
    )


def test_the_labels_example_prints_each_observed_object_by_its_label_name(capsys):
    run_example(example("labels"))
    lines = capsys.readouterr().out.splitlines()
    env = NavigateEnv(n_objects=30)
    obs, _ = env.reset(seed=3)
    assert len(lines) == int(obs["mask"].sum()) > 0
    for line in lines:
        index, name = re.match(r"object (\d+): (\w+) at ", line).groups()
        assert name == env.label_names[int(obs["labels"][int(index)])]


def test_the_times_example_shows_the_arrival_within_the_last_step(capsys):
    run_example(example("times"))
    printed = capsys.readouterr().out
    text = DOCS.read_text()
    shown = re.search(r"<!-- output: times -->\n```text\n(.*?)```", text, re.S).group(1)
    assert printed == shown  # what the page says it prints
    found = re.fullmatch(
        r"goal: the last step ended at t_s = ([0-9.]+) s,\n"
        r"the drone reached the goal at time_s = ([0-9.]+) s\n",
        printed,
    )
    assert found, printed
    t_s, time_s = (float(x) for x in found.groups())
    assert t_s - 0.2 < time_s < t_s  # the arrival's sub-step, before the step ended
    assert np.isclose(time_s / 0.02, round(time_s / 0.02))
