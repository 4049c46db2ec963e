"""A Gymnasium environment on navsim's own loop: ``gymnasium.make("navsim/Navigate-v0")``.

The environment drives an ``navsim.episode.Episode`` (the same world, physics, sensor, belief
and ground-truth scorer as ``navsim run``, not a copy) with the policy's accelerations in place
of navsim's planner and tracker. ``reset(seed=s)`` flies the world of seed s; every argument
of ``make`` is optional (the paper scenario, the oracle, N = 30). Its spaces are the ones RL
libraries take as they are: Gymnasium's and Stable-Baselines3's ``check_env`` pass without a
warning, and SB3's ``MultiInputPolicy`` takes the observation (``docs/rl.md``).

- **Action** (``action_units="normalized"``, default): a float32 ``Box(-1, 1, (3,))``, the
  acceleration to hold over one control step in units of the drone's limit: a = action *
  ``drone.max_accel_mps2`` (m/s^2). With ``action_units="mps2"``: a float64 ``Box(-A, A,
  (3,))`` of the acceleration itself (m/s^2, A = ``drone.max_accel_mps2``), the
  environment's original action space. Either way the acceleration is then clipped to the
  drone's limits: scaled down to |a| <= ``drone.max_accel_mps2`` (so a corner such as
  (1, 1, 1) keeps its direction at the limit), and so that |v| <= ``drone.max_speed_mps``
  after the step. A drone at rest given exactly zero stays where it is. An action not of shape (3,),
  or NaN or infinite, is refused (ValueError), not clipped to something.
- **Observation** (a ``Dict`` of 1-D float32 ``Box`` es with finite bounds, in physical units):

  - ``state`` (6,): position (m, x y z), then velocity (m/s); the position lies within
    ``reach_m`` of the start on each axis, the velocity within +-``drone.max_speed_mps``.
  - ``goal`` (3,): the goal point (m), inside the volume [0, ``world.size_m``].

  and the agent's belief, as ``observation="objects"`` (default), for the N objects in world
  order (object i is the same object at every step):

  - ``objects`` (4 N,): per object, its centre (m, x y z) then radius (m), object i at
    ``[4 i : 4 i + 4]`` (``obs["objects"].reshape(N, 4)``); zeros where never observed.
  - ``labels`` (N,): its believed label, an index into ``label_names`` (the model's labels,
    e.g. ``("id", "ood", "bg")``), -1 where not observed (never, or forgotten).
  - ``mask`` (N,): 1 where observed (``labels >= 0``), else 0.

  or as ``observation="occupancy"``: ``occupancy`` (nx ny nz,): the belief's voxel occupancy
  (1: blocked, 0: free), the grid of ``occupancy_shape`` (cells of ``planner.cell_m``, cell
  (i, j, k) spanning [i, i + 1) * cell_m on x and so on) flattened in C order
  (``obs["occupancy"].reshape(env.unwrapped.occupancy_shape)``).
- **Reward** (``Reward``, every weight configurable): ``progress`` per metre the drone came
  closer to the goal, minus ``step_cost`` per control step, minus ``zone_penalty`` per control
  step it ends inside a zone it believes in, minus ``collision_penalty`` on a collision, plus
  ``goal_bonus`` at the goal. The reward is the policy's signal only; the ground truth scores
  the episode, as always.
- ``terminated`` at the goal or a collision, ``truncated`` at the time limit or when the drone
  has made no progress for ``scoring.no_progress_s`` (the record's ``stuck``).
- **Info**: ``reset`` gives ``{"seed": s}``, the world's seed. ``step`` gives ``t_s``, the
  simulated time at the end of the control step just flown (s; step count * ``drone.dt_s``,
  not rounded). At the end ``info["episode"]`` holds the episode record, scored against the
  ground truth exactly as ``navsim run`` scores it; its ``time_s`` is when the episode ended,
  rounded to 1e-9 s: at a goal or a collision the physics sub-step of the arrival or the
  contact (``drone.physics_timestep_s``), up to one control step before the last ``t_s``; at
  the time limit or stuck, the last ``t_s``. The counters of navsim's own planner in it
  (replans, plan failures, ways out, guard brakes, planner time) are zero, since the policy
  planned.

The observation is float32: a position is rounded to about 4 micrometres at 80 m. The exact
float64 state is ``env.unwrapped.episode.physics`` (``position_m``, ``velocity_mps``).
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
"""The belief an observation holds: objects with labels (default) or voxel occupancy."""
ACTION_UNITS = ("normalized", "mps2")
"""An action's units: a fraction of ``drone.max_accel_mps2`` (default), or m/s^2."""
OBJECT_FEATURES = ("x_m", "y_m", "z_m", "radius_m")
"""The features of each object in ``obs["objects"]``, in order (4 per object)."""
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
        action_units: ``"normalized"`` (default): an action in [-1, 1]^3, times
            ``drone.max_accel_mps2``; or ``"mps2"``: the acceleration in m/s^2.

    Attributes:
        label_names: the believed labels' names, ``labels[i] == k`` meaning
            ``label_names[k]`` (the agent's model's labels, e.g. ``("id", "ood", "bg")``).
        reach_m: how far from the start the drone can be on each axis (m): the observation's
            position bound, ``drone.max_speed_mps`` times the time limit plus one step.
        occupancy_shape: the voxel grid's cells per axis (nx, ny, nz), for
            ``observation="occupancy"`` (None for ``"objects"``).

    Raises:
        TypeError: an argument of the wrong type (the message names it).
        ValueError: a value out of range, an unknown agent, observation or action unit (named
            likewise); ``ScenarioError`` (a ValueError) for a scenario file that cannot be used.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        scenario: Scenario | str | Path | None = None,
        agent: str | Agent = "oracle",
        n_objects: int = 30,
        observation: str = "objects",
        reward: Reward | None = None,
        action_units: str = "normalized",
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
        _check_choice("observation", observation, OBSERVATIONS)
        if reward is not None and not isinstance(reward, Reward):
            raise TypeError(
                f"reward must be a navsim.gym.Reward or None, got {type(reward).__name__}"
            )
        _check_choice("action_units", action_units, ACTION_UNITS)
        agents: dict[str, Agent] = {}
        if not isinstance(scenario, Scenario):
            spec = load_scenario(DEFAULT_SCENARIO if scenario is None else scenario)
            scenario, agents = spec.scenario, spec.agents
        self.scenario = scenario
        self.agent = _resolve(agent, agents)
        self.n_objects = n_objects
        self.observation = observation
        self.action_units = action_units
        self.reward_weights = reward or Reward()
        self.label_names: tuple[str, ...] = tuple(self.agent.model.labels)
        self.episode: Episode | None = None
        drone, world = scenario.drone, scenario.world
        limit = drone.max_accel_mps2
        if action_units == "normalized":
            self.action_space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        else:
            self.action_space = spaces.Box(-limit, limit, shape=(3,), dtype=np.float64)
        # the farthest the drone can fly from the start: the speed limit holds at every
        # sub-step, over the time limit's steps; one step more leaves room for rounding
        steps = math.ceil(scenario.scoring.time_limit_s / drone.dt_s - 1e-9) + 1
        self.reach_m = float(drone.max_speed_mps * steps * drone.dt_s)
        start = np.asarray(world.start_m, dtype=np.float64)
        size = np.asarray(world.size_m, dtype=np.float64)
        speed = np.full(3, drone.max_speed_mps)
        state = _box(np.concatenate([start - self.reach_m, -speed]),
                     np.concatenate([start + self.reach_m, speed]))  # fmt: skip
        belief: dict[str, spaces.Box] = {}
        self.occupancy_shape: tuple[int, int, int] | None = None
        if observation == "objects":
            per_object = np.array([*size, world.radius_range_m[1]])
            belief = {
                "objects": _box(np.zeros(4 * n_objects), np.tile(per_object, n_objects)),
                "labels": _box(
                    np.full(n_objects, -1.0), np.full(n_objects, len(self.label_names) - 1.0)
                ),
                "mask": _box(np.zeros(n_objects), np.ones(n_objects)),
            }
        else:
            from navsim.planner.grid import VoxelGrid

            shape = VoxelGrid(world.size_m, scenario.planner.cell_m).shape
            self.occupancy_shape = shape
            cells = math.prod(shape)
            belief = {"occupancy": _box(np.zeros(cells), np.ones(cells))}
        self.observation_space = spaces.Dict(
            {"state": state, "goal": _box(np.zeros(3), size), **belief}
        )

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, np.ndarray], dict]:
        """Start the mission in the world of ``seed`` (one drawn from the env's stream if None).

        Returns:
            The first observation, and ``{"seed": s}``, the seed of the world flown.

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

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        """Hold ``action`` (scaled to m/s^2, then clipped to the limits) for one control step.

        Returns:
            The observation, the reward, ``terminated``, ``truncated`` and the info: ``t_s``
            (s) and, at the end, ``episode`` (the record).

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
        units = (
            "an acceleration in units of drone.max_accel_mps2"
            if self.action_units == "normalized"
            else "an acceleration in m/s^2"
        )
        try:
            accel = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError(
                f"action must be 3 numbers ({units}), got {type(action).__name__}"
            ) from None
        if accel.shape != (3,):
            raise ValueError(f"action must be of shape (3,) ({units}), got shape {accel.shape}")
        if not np.isfinite(accel).all():
            raise ValueError(f"action must be finite ({units}), got {accel.tolist()}")
        if self.action_units == "normalized":
            accel = accel * drone.max_accel_mps2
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
        """The drone's distance to the goal point (m)."""
        return float(np.linalg.norm(self.episode.physics.position_m - self.episode.goal_m))

    def _in_believed_zone(self) -> bool:
        """The drone is inside a zone of its belief."""
        belief, position = self.episode.belief, self.episode.physics.position_m
        zones = getattr(belief, "zone_m", None)
        if zones is None or not np.isfinite(zones).any():
            return False
        distances = np.linalg.norm(belief.centres_m - position, axis=1)
        with np.errstate(invalid="ignore"):
            return bool(np.any(distances < zones))

    def _observe(self) -> dict[str, np.ndarray]:
        """The observation of the episode's present state (new arrays, float32)."""
        episode = self.episode
        physics = episode.physics
        state = np.concatenate([physics.position_m, physics.velocity_mps])
        observation = {"state": state, "goal": episode.goal_m}
        if self.observation == "occupancy":
            observation["occupancy"] = episode.belief.occupancy.blocked.ravel()
        else:
            labels = episode.sensor.labels
            seen = labels >= 0
            world = episode.world
            objects = np.zeros((self.n_objects, 4))
            objects[seen, :3] = world.centres_m[seen]
            objects[seen, 3] = world.radii_m[seen]
            observation.update(objects=objects.ravel(), labels=labels, mask=seen)
        spaces_ = self.observation_space.spaces
        # float32 copies, held within the bounds (which the flight stays within but for
        # rounding: the speed limit holds up to 1e-9 of it)
        return {
            key: np.clip(np.asarray(value, dtype=np.float32), spaces_[key].low, spaces_[key].high)
            for key, value in observation.items()
        }


def _box(low: np.ndarray, high: np.ndarray) -> spaces.Box:
    """A float32 ``Box`` of these bounds."""
    return spaces.Box(np.asarray(low, dtype=np.float32), np.asarray(high, dtype=np.float32),
                      dtype=np.float32)  # fmt: skip


def _check_choice(name: str, value: object, choices: tuple[str, ...]) -> None:
    """Refuse ``value`` unless it is one of ``choices`` (TypeError, ValueError naming ``name``)."""
    if not isinstance(value, str):
        raise TypeError(f"{name} must be one of {choices}, got {type(value).__name__}")
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")


__all__ = ["ACTION_UNITS", "ENV_ID", "OBJECT_FEATURES", "OBSERVATIONS", "NavigateEnv", "Reward"]
