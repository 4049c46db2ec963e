"""A Gymnasium environment on navsim's own loop: ``gymnasium.make("navsim/Navigate-v0")``.

The environment drives an ``navsim.episode.Episode`` (the same world, physics, sensor, belief
and ground-truth scorer as ``navsim run``, not a copy) with the policy's accelerations in place
of navsim's planner and tracker. ``reset(seed=s)`` flies the world of seed s; every argument
of ``make`` is optional (the paper scenario, the oracle, N = 30).

- **Action**: the acceleration to hold over one control step (m/s^2), clipped to the drone's
  limits: |a| <= ``drone.max_accel_mps2``, and scaled so that |v| <= ``drone.max_speed_mps``
  after the step. A drone at rest given exactly zero stays where it is.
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

from dataclasses import dataclass
from pathlib import Path

import gymnasium
import numpy as np
from gymnasium import spaces

from navsim import ENV_ID
from navsim.agents import Agent, resolve_agent
from navsim.config import Scenario
from navsim.dynamics import clip_norm
from navsim.episode import Episode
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


class NavigateEnv(gymnasium.Env):
    """Fly one mission per episode through navsim's world, belief and scorer.

    Args:
        scenario: a ``Scenario``, or a scenario file's path (default: the shipped paper.toml).
        agent: an agent of that scenario file, or a perception model name or path (default:
            the oracle).
        n_objects: N, the objects of each world (default: 30).
        observation: ``"objects"`` (default) or ``"occupancy"``.
        reward: the reward's weights (default: ``Reward()``).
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
        agents: dict[str, Agent] = {}
        if not isinstance(scenario, Scenario):
            spec = load_scenario(DEFAULT_SCENARIO if scenario is None else scenario)
            scenario, agents = spec.scenario, spec.agents
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {OBSERVATIONS}, got {observation!r}")
        if not isinstance(n_objects, int) or n_objects < 1:
            raise ValueError(f"n_objects must be an integer >= 1, got {n_objects!r}")
        self.scenario = scenario
        self.agent = (
            agent if isinstance(agent, Agent) else agents.get(agent) or resolve_agent(agent)
        )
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
        """Start the mission in the world of ``seed`` (one drawn from the env's stream if None)."""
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
        """Hold ``action`` (clipped to the limits) for one control step."""
        episode = self.episode
        if episode is None or episode.done:
            raise RuntimeError("step() after the episode ended: call reset() first")
        drone = self.scenario.drone
        accel = np.asarray(action, dtype=np.float64).reshape(3)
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
