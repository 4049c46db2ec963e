"""A Gymnasium environment on navsim's own loop: ``gymnasium.make("navsim/Navigate-v0")``.

The environment drives an ``navsim.episode.Episode`` (the same world, physics, sensor, belief
and ground-truth scorer as ``navsim run``, not a copy) with the policy's accelerations in place
of navsim's planner and tracker. ``reset(seed=s)`` flies the world of seed s; every argument
of ``make`` is optional (the paper scenario, the oracle, N = 30).

- **Action**: the acceleration to hold over one control step (m/s^2), clipped to the drone's
  limits: |a| <= ``drone.max_accel_mps2``, and scaled so that |v| <= ``drone.max_speed_mps``
  after the step. A drone at rest given exactly zero stays where it is. An action not of shape
  (3,), or NaN or infinite, is refused (ValueError), not clipped to something.
- **Observation** (a ``Dict``): ``state`` (position m, velocity m/s), ``goal`` (m), and the
  agent's belief, as ``observation="objects"`` (default): every object in world order with
  its centre and radius (``objects``, zeros where never observed), its believed label
  (``labels``, index into the model's label set, -1 never observed) and ``mask`` (observed);
  or as ``observation="occupancy"``: the belief's voxel occupancy (``occupancy``, 1: blocked).
- **Reward** (``Reward``, every weight configurable): ``progress`` per metre the drone came
  closer to the goal, minus ``step_cost`` per control step, minus ``zone_penalty`` per control
  step it ends inside a zone it believes in, minus ``collision_penalty`` on a collision, plus
  ``goal_bonus`` at the goal. The reward is the policy's signal only; the ground truth scores
  the episode, as always.
- ``terminated`` at the goal or a collision, ``truncated`` at the time limit or when the drone
  has made no progress for ``scoring.no_progress_s`` (the record's ``stuck``). At the end
  ``info["episode"]`` holds the episode record, scored against the ground truth exactly as
  ``navsim run`` scores it; the counters of navsim's own planner in it (replans, plan
  failures, ways out, guard brakes, planner time) are zero, since the policy planned.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, fields
from numbers import Integral, Real
from pathlib import Path

import gymnasium
import numpy as np
from gymnasium import spaces

from navsim import ENV_ID
from navsim.agents import Agent, resolve_agent
from navsim.config import Scenario
from navsim.dynamics import clip_norm
from navsim.episode import Episode
from navsim.perception.files import ModelFileError
from navsim.study.budget import MAX_OBJECTS
from navsim.study.scenario import DEFAULT_SCENARIO, load_scenario

OBSERVATIONS = ("objects", "occupancy")
_SLACK = 1e-9
"""Relative rounding slack of the limit checks: a command at a limit is not rescaled."""


@dataclass(frozen=True)
class Reward:
    """The environment's reward per control step (see the module docstring)."""

    progress: float = 1.0  # per metre closer to the goal
    step_cost: float = 0.01  # per control step
    zone_penalty: float = 0.1  # per control step ending inside a believed zone
    collision_penalty: float = 100.0  # once, at a collision
    goal_bonus: float = 10.0  # once, at the goal

    def __post_init__(self) -> None:
        """Refuse a weight that is not a finite number: NaN would poison every return."""
        for weight in fields(self):
            value = getattr(self, weight.name)
            if isinstance(value, bool) or not isinstance(value, Real):
                raise TypeError(
                    f"reward weight {weight.name} must be a number, got {type(value).__name__}"
                )
            if not math.isfinite(value):
                raise ValueError(f"reward weight {weight.name} must be finite, got {value!r}")


def _is_int(value: object) -> bool:
    """An integer (Python's or NumPy's), not a bool."""
    return isinstance(value, Integral) and not isinstance(value, (bool, np.bool_))


def _resolve(agent: str | os.PathLike | Agent, agents: dict[str, Agent]) -> Agent:
    """``agent`` as an Agent: itself, an agent of the scenario file, or a perception model."""
    if isinstance(agent, Agent):
        return agent
    if isinstance(agent, os.PathLike):
        agent = os.fspath(agent)
    if not isinstance(agent, str):
        raise TypeError(
            "agent must be an Agent, a perception model name or a model file's path, got "
            f"{type(agent).__name__}"
        )
    if agent in agents:
        return agents[agent]
    try:
        return resolve_agent(agent)
    except ModelFileError as exc:
        raise ValueError(f"agent {agent!r}: {'; '.join(exc.messages)}") from None
    except ValueError as exc:
        if not agents:
            raise
        raise ValueError(
            f"agent {agent!r} is no agent of the scenario file ({', '.join(agents)}) "
            f"and no perception model: {exc}"
        ) from None


class NavigateEnv(gymnasium.Env):
    """Fly one mission per episode through navsim's world, belief and scorer.

    Args:
        scenario: a ``Scenario``, or a scenario file's path (default: the shipped paper.toml).
        agent: an agent of that scenario file, or a perception model name or path (default:
            the oracle).
        n_objects: N, the objects of each world (default: 30), from 1 to
            ``navsim.study.budget.MAX_OBJECTS`` (the most ``navsim run`` starts unasked).
        observation: ``"objects"`` (default) or ``"occupancy"``.
        reward: the reward's weights (default: ``Reward()``).

    Raises:
        TypeError: an argument of the wrong type (the message names it).
        ValueError: a value out of range, an unknown agent or observation (named likewise);
            ``ScenarioError`` (a ValueError) for a scenario file that cannot be used.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        scenario: Scenario | str | Path | None = None,
        agent: str | Agent = "oracle",
        n_objects: int = 30,
        observation: str = "objects",
        reward: Reward | None = None,
    ) -> None:
        super().__init__()
        if not isinstance(scenario, (Scenario, str, os.PathLike, type(None))):
            raise TypeError(
                "scenario must be a Scenario, a scenario file's path or None, got "
                f"{type(scenario).__name__}"
            )
        if not _is_int(n_objects):
            raise TypeError(f"n_objects must be an integer, got {type(n_objects).__name__}")
        if not 1 <= n_objects <= MAX_OBJECTS:
            raise ValueError(
                f"n_objects must be from 1 to {MAX_OBJECTS:,} (navsim.study.budget.MAX_OBJECTS, "
                f"the most navsim run starts without --allow-large), got {n_objects!r}"
            )
        n_objects = int(n_objects)  # a NumPy integer too
        if not isinstance(observation, str):
            raise TypeError(
                f"observation must be one of {OBSERVATIONS}, got {type(observation).__name__}"
            )
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {OBSERVATIONS}, got {observation!r}")
        if reward is not None and not isinstance(reward, Reward):
            raise TypeError(
                f"reward must be a navsim.gym.Reward or None, got {type(reward).__name__}"
            )
        agents: dict[str, Agent] = {}
        if not isinstance(scenario, Scenario):
            spec = load_scenario(DEFAULT_SCENARIO if scenario is None else scenario)
            scenario, agents = spec.scenario, spec.agents
        self.scenario = scenario
        self.agent = _resolve(agent, agents)
        self.n_objects = n_objects
        self.observation = observation
        self.reward_weights = reward or Reward()
        self.episode: Episode | None = None
        drone = scenario.drone
        limit = drone.max_accel_mps2
        self.action_space = spaces.Box(-limit, limit, shape=(3,), dtype=np.float64)
        unbounded = {"low": -np.inf, "high": np.inf, "dtype": np.float64}
        belief: dict[str, spaces.Space] = {}
        if observation == "objects":
            n_labels = len(self.agent.model.labels)
            belief = {
                "objects": spaces.Box(shape=(n_objects, 4), **unbounded),
                "labels": spaces.Box(-1, n_labels - 1, shape=(n_objects,), dtype=np.int64),
                "mask": spaces.MultiBinary(n_objects),
            }
        else:
            from navsim.planner.grid import VoxelGrid

            shape = VoxelGrid(scenario.world.size_m, scenario.planner.cell_m).shape
            belief = {"occupancy": spaces.MultiBinary(shape)}
        self.observation_space = spaces.Dict(
            {
                "state": spaces.Box(shape=(6,), **unbounded),
                "goal": spaces.Box(shape=(3,), **unbounded),
                **belief,
            }
        )

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start the mission in the world of ``seed`` (one drawn from the env's stream if None).

        Raises:
            TypeError: ``seed`` is not an integer or None, ``options`` not a dict or None.
            ValueError: ``seed`` is negative.
        """
        if seed is not None:
            if not _is_int(seed):
                raise TypeError(f"seed must be an integer >= 0 or None, got {type(seed).__name__}")
            if seed < 0:
                raise ValueError(f"seed must be an integer >= 0 or None, got {seed!r}")
            seed = int(seed)
        if options is not None and not isinstance(options, dict):
            raise TypeError(f"options must be a dict or None, got {type(options).__name__}")
        super().reset(seed=seed)
        del options
        episode_seed = int(self.np_random.integers(0, 2**31 - 1)) if seed is None else int(seed)
        self.episode = Episode(
            self.scenario, self.agent, n_objects=self.n_objects, seed=episode_seed
        )
        self.episode.perceive()
        self._distance = self._goal_distance()
        return self._observe(), {"seed": episode_seed}

    def step(self, action):
        """Hold ``action`` (clipped to the limits) for one control step.

        Raises:
            TypeError: ``action`` is not numbers.
            ValueError: ``action`` is not of shape (3,), or not finite (NaN or infinite is
                refused, not clipped to something).
            RuntimeError: the episode has ended, or none was started (``reset``).
        """
        episode = self.episode
        if episode is None or episode.done:
            raise RuntimeError("step() after the episode ended: call reset() first")
        drone = self.scenario.drone
        try:
            accel = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError(
                f"action must be 3 numbers (an acceleration in m/s^2), got {type(action).__name__}"
            ) from None
        if accel.shape != (3,):
            raise ValueError(
                f"action must be of shape (3,) (an acceleration in m/s^2), got shape {accel.shape}"
            )
        if not np.isfinite(accel).all():
            raise ValueError(
                f"action must be finite (an acceleration in m/s^2), got {accel.tolist()}"
            )
        # a command already within the limits (up to rounding) is held as given
        if float(accel @ accel) > (drone.max_accel_mps2 * (1 + _SLACK)) ** 2:
            accel = clip_norm(accel, drone.max_accel_mps2)
        velocity = episode.state.velocity_mps
        after = velocity + accel * drone.dt_s
        if float(after @ after) > (drone.max_speed_mps * (1 + _SLACK)) ** 2:
            accel = clip_norm((clip_norm(after, drone.max_speed_mps) - velocity) / drone.dt_s,
                              drone.max_accel_mps2)  # fmt: skip
        episode.step(accel)
        terminated = episode.outcome in ("goal", "collision")
        truncated = not terminated and episode.done
        if not episode.done:
            episode.perceive()
        weights = self.reward_weights
        distance = self._goal_distance()
        reward = weights.progress * (self._distance - distance) - weights.step_cost
        self._distance = distance
        if self._in_believed_zone():
            reward -= weights.zone_penalty
        if episode.outcome == "collision":
            reward -= weights.collision_penalty
        elif episode.outcome == "goal":
            reward += weights.goal_bonus
        info = {"t_s": episode.step_index * drone.dt_s}
        if terminated or truncated:
            info["episode"] = episode.result().to_dict()
        return self._observe(), float(reward), terminated, truncated, info

    def _goal_distance(self) -> float:
        return float(np.linalg.norm(self.episode.physics.position_m - self.episode.goal_m))

    def _in_believed_zone(self) -> bool:
        belief, position = self.episode.belief, self.episode.physics.position_m
        zones = getattr(belief, "zone_m", None)
        if zones is None or not np.isfinite(zones).any():
            return False
        distances = np.linalg.norm(belief.centres_m - position, axis=1)
        with np.errstate(invalid="ignore"):
            return bool(np.any(distances < zones))

    def _observe(self) -> dict:
        episode = self.episode
        physics = episode.physics
        state = np.concatenate([physics.position_m, physics.velocity_mps])
        observation = {"state": state, "goal": episode.goal_m.copy()}
        if self.observation == "occupancy":
            observation["occupancy"] = episode.belief.occupancy.blocked.astype(np.int8)
            return observation
        labels = episode.sensor.labels.astype(np.int64).copy()
        seen = labels >= 0
        world = episode.world
        objects = np.zeros((self.n_objects, 4))
        objects[seen, :3] = world.centres_m[seen]
        objects[seen, 3] = world.radii_m[seen]
        observation.update(objects=objects, labels=labels, mask=seen.astype(np.int8))
        return observation


__all__ = ["ENV_ID", "OBSERVATIONS", "NavigateEnv", "Reward"]
