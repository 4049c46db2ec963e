"""Bad arguments to the Python API: a TypeError or ValueError naming the argument, before any
work, never an internal error; the environment still passes Gymnasium's checker."""

import math
import warnings

import gymnasium
import numpy as np
import pytest
from conftest import SMALL
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st

import navsim
from navsim.agents import resolve_agent
from navsim.config import Scenario
from navsim.episode import Episode, run_episode
from navsim.gym import NavigateEnv, Reward
from navsim.study.budget import MAX_OBJECTS
from navsim.study.scenario import load_scenario
from navsim.study.sweep import run_sweep

ORACLE = resolve_agent("oracle")


def _refused(error: type[Exception], name: str, call) -> str:
    """Assert ``call()`` raises exactly ``error`` in one line naming ``name``; the message."""
    with pytest.raises((TypeError, ValueError)) as caught:
        call()
    assert (
        type(caught.value) is error or error is ValueError and isinstance(caught.value, ValueError)
    ), repr(caught.value)
    message = str(caught.value)
    assert name in message and "\n" not in message, message
    return message


# keyword arguments of NavigateEnv -> (exception, the name its message holds)
ENV_CASES = {
    "scenario-int": ({"scenario": 5}, TypeError, "scenario"),
    "scenario-dict": ({"scenario": {"world": {}}}, TypeError, "scenario"),
    "agent-int": ({"agent": 5}, TypeError, "agent"),
    "agent-none": ({"agent": None}, TypeError, "agent"),
    "agent-unknown": ({"agent": "nobody"}, ValueError, "agent"),
    "agent-unknown-of-a-scenario": (
        {"agent": "nobody", "scenario": Scenario()},
        ValueError,
        "agent",
    ),
    "n-objects-bool": ({"n_objects": True}, TypeError, "n_objects"),
    "n-objects-float": ({"n_objects": 15.0}, TypeError, "n_objects"),
    "n-objects-text": ({"n_objects": "15"}, TypeError, "n_objects"),
    "n-objects-negative": ({"n_objects": -1}, ValueError, "n_objects"),
    "n-objects-zero": ({"n_objects": 0}, ValueError, "n_objects"),
    "n-objects-beyond-the-limit": ({"n_objects": MAX_OBJECTS + 1}, ValueError, "n_objects"),
    "n-objects-huge": ({"n_objects": 10**12}, ValueError, "n_objects"),
    "observation-int": ({"observation": 5}, TypeError, "observation"),
    "observation-array": ({"observation": np.array(["objects"])}, TypeError, "observation"),
    "observation-unknown": ({"observation": "pixels"}, ValueError, "observation"),
    "reward-dict": ({"reward": {"progress": 1.0}}, TypeError, "reward"),
    "reward-number": ({"reward": 1.0}, TypeError, "reward"),
    "action-units-int": ({"action_units": 1}, TypeError, "action_units"),
    "action-units-none": ({"action_units": None}, TypeError, "action_units"),
    "action-units-list": ({"action_units": ["mps2"]}, TypeError, "action_units"),
    "action-units-unknown": ({"action_units": "newtons"}, ValueError, "action_units"),
    "action-units-case": ({"action_units": "MPS2"}, ValueError, "action_units"),
}


@pytest.mark.parametrize("case", sorted(ENV_CASES))
def test_a_bad_constructor_argument_is_refused_naming_it(case):
    kwargs, error, name = ENV_CASES[case]
    _refused(error, name, lambda: gymnasium.make(navsim.ENV_ID, **kwargs))


def test_an_agent_file_that_cannot_be_used_is_one_line_naming_agent(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\n[matrix]\nrows = "no"\n')
    _refused(ValueError, "agent", lambda: NavigateEnv(scenario=Scenario(), agent=str(bad)))


@pytest.mark.parametrize(
    ("weights", "error"),
    [
        ({"progress": math.nan}, ValueError),
        ({"step_cost": math.inf}, ValueError),
        ({"collision_penalty": -math.inf}, ValueError),
        ({"goal_bonus": "10"}, TypeError),
        ({"zone_penalty": None}, TypeError),
        ({"progress": True}, TypeError),
    ],
)
def test_a_reward_weight_that_is_not_a_finite_number_is_refused(weights, error):
    (field,) = weights
    message = _refused(error, "reward", lambda: Reward(**weights))
    assert field in message


def test_valid_arguments_of_other_integer_types_are_taken_as_ints():
    env = NavigateEnv(scenario=Scenario(), n_objects=np.int64(3), reward=Reward(goal_bonus=10))
    assert env.n_objects == 3 and type(env.n_objects) is int
    _, info = env.reset(seed=np.int32(5))
    assert info["seed"] == 5


@pytest.fixture(scope="module", params=["normalized", "mps2"])
def env(request) -> NavigateEnv:
    return NavigateEnv(scenario=Scenario(), n_objects=3, action_units=request.param)


@pytest.mark.parametrize(
    ("kwargs", "error", "name"),
    [
        ({"seed": -1}, ValueError, "seed"),
        ({"seed": 1.5}, TypeError, "seed"),
        ({"seed": "0"}, TypeError, "seed"),
        ({"seed": True}, TypeError, "seed"),
        ({"seed": 0, "options": 5}, TypeError, "options"),
        ({"seed": 0, "options": [("a", 1)]}, TypeError, "options"),
    ],
)
def test_a_bad_reset_argument_is_refused_naming_it(env, kwargs, error, name):
    _refused(error, name, lambda: env.reset(**kwargs))


@pytest.mark.parametrize(
    ("action", "error"),
    [
        ([math.nan, 0.0, 0.0], ValueError),
        ([0.0, math.inf, 0.0], ValueError),
        (np.array([0.0, 0.0, -np.inf]), ValueError),
        ([0.0, 0.0], ValueError),
        (np.zeros((3, 1)), ValueError),
        (np.zeros((1, 3)), ValueError),
        (0.0, ValueError),
        (None, ValueError),
        ("abc", TypeError),
        ({"x": 1.0}, TypeError),
        ([1.0, "up", 0.0], TypeError),
    ],
)
def test_a_bad_action_is_refused_and_leaves_the_episode_as_it_was(env, action, error):
    obs, _ = env.reset(seed=0)
    _refused(error, "action", lambda: env.step(action))
    assert env.episode.step_index == 0
    after, *_ = env.step(np.zeros(3))  # the episode goes on from where it was
    np.testing.assert_array_equal(after["state"], obs["state"])


@pytest.mark.parametrize("observation", ["objects", "occupancy"])
def test_the_environment_still_passes_gymnasiums_checker_without_a_warning(observation):
    env = gymnasium.make(navsim.ENV_ID, n_objects=15, observation=observation)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)


# keyword arguments of run_episode -> (exception, the name its message holds)
EPISODE_CASES = {
    "scenario-path": ({"scenario": str(SMALL)}, TypeError, "scenario"),
    "agent-name": ({"agent": "oracle"}, TypeError, "agent"),
    "n-objects-negative": ({"n_objects": -3}, ValueError, "n_objects"),
    "n-objects-float": ({"n_objects": 3.0}, TypeError, "n_objects"),
    "n-objects-bool": ({"n_objects": False}, TypeError, "n_objects"),
    "seed-negative": ({"seed": -1}, ValueError, "seed"),
    "seed-text": ({"seed": "0"}, TypeError, "seed"),
    "seed-none": ({"seed": None}, TypeError, "seed"),
    "world-dict": ({"world": {}}, TypeError, "world"),
    "trace-list": ({"trace": []}, TypeError, "trace"),
    "planner-object": ({"planner": object()}, TypeError, "planner"),
    "controller-object": ({"controller": object()}, TypeError, "controller"),
    "on-plan-int": ({"on_plan": 5}, TypeError, "on_plan"),
}


@pytest.mark.parametrize("case", sorted(EPISODE_CASES))
def test_a_bad_episode_argument_is_refused_naming_it(case):
    changes, error, name = EPISODE_CASES[case]
    kwargs = {"scenario": Scenario(), "agent": ORACLE, "n_objects": 3, "seed": 0, **changes}
    _refused(error, name, lambda: run_episode(**kwargs))
    if not {"planner", "controller", "on_plan"} & set(changes):
        _refused(error, name, lambda: Episode(**kwargs))


@pytest.fixture(scope="module")
def spec():
    return load_scenario(SMALL)


SWEEP_CASES = {
    "spec-scenario": ({"spec": Scenario()}, TypeError, "spec"),
    "folder-int": ({"folder": 5}, TypeError, "folder"),
    "folder-a-file": ({"folder": "{tmp}/afile"}, ValueError, "folder"),
    "jobs-zero": ({"jobs": 0}, ValueError, "jobs"),
    "jobs-negative": ({"jobs": -1}, ValueError, "jobs"),
    "jobs-float": ({"jobs": 2.0}, TypeError, "jobs"),
    "jobs-bool": ({"jobs": True}, TypeError, "jobs"),
    "backend-unknown": ({"backend": "spark"}, ValueError, "backend"),
    "backend-int": ({"backend": 1}, TypeError, "backend"),
    "scheduler-int": ({"scheduler": 8786}, TypeError, "scheduler"),
    "progress-text": ({"progress": "no"}, TypeError, "progress"),
    "command-list": ({"command": ["navsim"]}, TypeError, "command"),
    "timeout-zero": ({"episode_timeout_s": 0}, ValueError, "episode_timeout_s"),
    "timeout-nan": ({"episode_timeout_s": math.nan}, ValueError, "episode_timeout_s"),
    "timeout-infinite": ({"episode_timeout_s": math.inf}, ValueError, "episode_timeout_s"),
    "timeout-text": ({"episode_timeout_s": "60"}, TypeError, "episode_timeout_s"),
    "recompute-int": ({"recompute": 1}, TypeError, "recompute"),
    "stages-object": ({"stages": object()}, TypeError, "stages"),
}


@pytest.mark.parametrize("case", sorted(SWEEP_CASES))
def test_a_bad_sweep_argument_is_refused_naming_it_before_anything_is_written(case, spec, tmp_path):
    changes, error, name = SWEEP_CASES[case]
    (tmp_path / "afile").write_text("a file\n")
    kwargs = {"spec": spec, "folder": tmp_path / "out", "jobs": 1, "progress": False}
    for key, value in changes.items():
        kwargs[key] = value.format(tmp=tmp_path) if isinstance(value, str) else value
    _refused(error, name, lambda: run_sweep(kwargs.pop("spec"), kwargs.pop("folder"), **kwargs))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


ARGUMENT_VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.lists(st.integers(), max_size=3),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=2),
)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    name=st.sampled_from(
        ["scenario", "agent", "n_objects", "observation", "reward", "action_units"]
    ),
    value=ARGUMENT_VALUES,
)
def test_any_constructor_argument_builds_or_is_refused_naming_it(name, value):
    try:
        env = NavigateEnv(**{name: value})
    except (TypeError, ValueError) as exc:
        message = str(exc)
        assert name in message and "\n" not in message, message
        return
    assert env.observation_space is not None  # accepted: a valid value of its domain
    if name == "n_objects":
        assert isinstance(value, int) and 1 <= value <= MAX_OBJECTS


@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    weight=st.sampled_from(
        ["progress", "step_cost", "zone_penalty", "collision_penalty", "goal_bonus"]
    ),  # fmt: skip
    value=ARGUMENT_VALUES,
)
def test_any_reward_weight_is_finite_or_refused_naming_it(weight, value):
    try:
        reward = Reward(**{weight: value})
    except (TypeError, ValueError) as exc:
        message = str(exc)
        assert weight in message and "\n" not in message, message
        return
    assert math.isfinite(getattr(reward, weight))
