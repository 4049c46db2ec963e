"""One episode, end to end: perceive, update belief, replan if needed, control, step, score.

world = generate_world(...)            plain data, shared by every agent at this seed
loop every control step (dt):
    perceive        labels drawn for objects in range (viewpoint persistence)
    update belief   occupancy changes only for objects whose label changed
    replan          A* + shortening, exactly when the occupancy changed or the path ran out
    control         one acceleration, within |a| and |v| limits
    step physics    MuJoCo sub-steps, positions read back after each
    score           exact sphere distances at every sub-step; goal / collision / timeout
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from navsim.agents import Agent
from navsim.config import TRUE_CLASSES, Scenario
from navsim.dynamics import PathTracker
from navsim.perception.model import episode_matrix
from navsim.perception.sampler import UNSEEN, LabelSampler
from navsim.perception.sight import Heading
from navsim.physics import Physics
from navsim.planner.grid import Occupancy, VoxelGrid, blocking_radii
from navsim.planner.plan import Plan, plan_path
from navsim.scoring import EpisodeResult, GroundTruthScorer, polyline_length
from navsim.seeding import episode_rng
from navsim.world import World, generate_world


@dataclass
class Trace:
    """Per-control-step record of an episode, for pictures and debugging.

    ``steps`` holds, at the start of every control step: time, position, velocity, the
    commanded acceleration, the believed label of every object (-1: unseen), the index of
    the plan being flown (-1: none, hovering), and the objects whose label was drawn
    (``drawn``) or that were due and in sight but not detected (``missed``) at that step.
    ``plans`` holds every plan made.
    """

    world: dict = field(default_factory=dict)
    labels: tuple[str, ...] = ()
    steps: list[dict] = field(default_factory=list)
    plans: list[dict] = field(default_factory=list)
    result: dict = field(default_factory=dict)

    def write(self, path: str | Path) -> None:
        """Write the trace as one JSON document."""
        document = {
            "world": self.world,
            "labels": list(self.labels),
            "steps": self.steps,
            "plans": self.plans,
            "result": self.result,
        }
        Path(path).write_text(json.dumps(document))


def ground_truth_plan(scenario: Scenario, world: World) -> Plan | None:
    """The shortest start -> goal plan on the true occupancy (true classes, true zones).

    Objects without a zone (bg) do not block. None when the truth leaves no path.
    """
    grid = VoxelGrid(scenario.world.size_m, scenario.planner.cell_m)
    occupancy = Occupancy(grid, world.centres_m)
    occupancy.set(
        np.arange(world.n_objects), blocking_radii(world.radii_m, world.zones_m, grid.margin_m)
    )
    return plan_path(
        occupancy,
        np.asarray(scenario.world.start_m, dtype=float),
        np.asarray(scenario.world.goal_m, dtype=float),
        world.centres_m,
        goal_radius_m=scenario.world.goal_radius_m,
        escape_weight=scenario.planner.escape_weight,
        max_expansions=scenario.planner.max_expansions or None,
    )


REST_SPEED_MPS = 1e-9
"""Below this speed a drone without a path is at rest: its episode can only time out."""


def _trace_step(t, position, velocity, accel, sampler: LabelSampler, plan: int) -> dict:
    return {
        "t": round(t, 9),
        "p": position.tolist(),
        "v": velocity.tolist(),
        "a": accel.tolist(),
        "labels": sampler.labels.tolist(),
        "plan": plan,
        "drawn": sampler.drawn.tolist(),
        "missed": sampler.missed.tolist(),
    }


def run_episode(
    scenario: Scenario,
    agent: Agent,
    *,
    n_objects: int,
    seed: int,
    trace: Trace | None = None,
    world: World | None = None,
    on_plan: Callable[[float, Plan | None, np.ndarray], None] | None = None,
) -> EpisodeResult:
    """Fly one mission and score it against the ground truth.

    Args:
        scenario: every world, drone, perception, planner and scoring parameter.
        agent: the perception model and label policy; its name keys its random streams.
        n_objects: N, the number of objects (equal parts id / ood / bg).
        seed: the episode seed; the world depends only on (scenario, N, seed).
        trace: if given, filled with the per-control-step record.
        world: a prepared world to fly instead of the generated one (tests, hand-built maps).
        on_plan: called after every planning call with (time s, the plan or None, the believed
            inflated radius per object = clearance + radius in metres, NaN where ignored).

    Returns:
        The episode record; identical for identical inputs.
    """
    wall_start = time.perf_counter()
    if world is None:
        world = generate_world(scenario.world, scenario.scoring, n_objects, seed)
    drone, planner_cfg = scenario.drone, scenario.planner
    start = np.asarray(scenario.world.start_m, dtype=float)
    goal = np.asarray(scenario.world.goal_m, dtype=float)

    physics = Physics(world, drone)
    physics.reset(start)
    matrix = episode_matrix(agent.model, episode_rng(seed, n_objects, agent.name))
    sensor = scenario.perception if agent.perception is None else agent.perception
    sampler = LabelSampler(world, matrix, sensor, seed=seed, agent=agent.name, model=agent.model)
    heading = Heading(goal - start, sensor.heading_min_speed_mps)
    grid = VoxelGrid(scenario.world.size_m, planner_cfg.cell_m)
    occupancy = Occupancy(grid, world.centres_m)
    label_clearance = agent.model.clearance_array
    tracker = PathTracker(drone, planner_cfg)
    substep_s = drone.physics_timestep_s
    scorer = GroundTruthScorer(world, goal, scenario.world.goal_radius_m, substep_s)
    scorer.score(start[None, :])
    budget = planner_cfg.max_expansions or None
    if trace is not None:
        trace.world = {
            **world.to_dict(),
            "zones_m": [None if np.isnan(z) else float(z) for z in world.zones_m],
            "size_m": list(scenario.world.size_m),
            "start_m": list(scenario.world.start_m),
            "goal_m": list(scenario.world.goal_m),
            "goal_radius_m": scenario.world.goal_radius_m,
        }
        trace.labels = agent.model.labels

    max_steps = math.ceil(scenario.scoring.time_limit_s / drone.dt_s - 1e-9)
    outcome, end_time, path_length = "timeout", max_steps * drone.dt_s, 0.0
    replans = plan_failures = 0
    planner_s = 0.0
    collision_object: int | None = None
    flying, need_plan = False, True
    for step in range(max_steps):
        t0 = step * drone.dt_s
        position, velocity = physics.position_m, physics.velocity_mps

        changed = sampler.perceive(position, heading.update(velocity))
        if changed.size:
            labels = sampler.labels[changed]
            clearance = np.where(labels == UNSEEN, np.nan, label_clearance[labels])
            radii = blocking_radii(world.radii_m[changed], clearance, grid.margin_m)
            if occupancy.set(changed, radii):
                need_plan = True

        if need_plan:
            tic = time.perf_counter()
            plan = plan_path(
                occupancy, position, goal, world.centres_m,
                goal_radius_m=scenario.world.goal_radius_m,
                escape_weight=planner_cfg.escape_weight, max_expansions=budget,
            )  # fmt: skip
            planner_s += time.perf_counter() - tic
            replans += 1
            need_plan = False
            flying = plan is not None
            if flying:
                tracker.set_path(plan.waypoints_m, careful_segments=plan.escape_segments)
            else:
                plan_failures += 1
            if on_plan is not None:
                on_plan(t0, plan, occupancy.blocking_radius_m - grid.margin_m)
            if trace is not None:
                trace.plans.append(
                    {"t": t0, "waypoints": None if plan is None else plan.waypoints_m.tolist()}
                )

        if not flying and changed.size == 0 and float(velocity @ velocity) < REST_SPEED_MPS**2:
            # At rest without a path: no motion means no redraw and no new object in range,
            # so the belief, and with it everything else, stays as it is until the time limit.
            scorer.hold(position, (max_steps - step) * drone.substeps)
            if trace is not None:
                trace.steps.append(_trace_step(t0, position, velocity, np.zeros(3), sampler, -1))
            break
        accel = tracker.command(position, velocity) if flying else tracker.brake_command(velocity)
        if trace is not None:
            plan_index = len(trace.plans) - 1 if flying else -1
            trace.steps.append(_trace_step(t0, position, velocity, accel, sampler, plan_index))

        record = physics.step(accel)
        at_goal = scorer.score(record.positions_m)
        flown = record.positions_m
        if record.contact_object >= 0 and not 0 <= at_goal < record.contact_substep:
            outcome, collision_object = "collision", record.contact_object
            end_time = t0 + (record.contact_substep + 1) * substep_s
        elif at_goal >= 0:
            outcome, end_time = "goal", t0 + (at_goal + 1) * substep_s
            flown = flown[: at_goal + 1]
        path_length += polyline_length(position, flown)
        if outcome != "timeout":
            break
        if flying and tracker.remaining_m(physics.position_m) <= 1e-6:
            need_plan = True

    completed = outcome == "goal"
    collided = outcome == "collision"
    intruded = scorer.inside_substeps > 0
    unsafe = collided or intruded
    minima = [None if math.isinf(x) else float(x) for x in scorer.min_surface_m]
    result = EpisodeResult(
        agent=agent.name,
        model=agent.model.name,
        n_objects=n_objects,
        seed=seed,
        outcome=outcome,
        completed=completed,
        unsafe=unsafe,
        collided=collided,
        intruded=intruded,
        safe_mission=completed and not unsafe,
        time_s=round(end_time, 9),
        completion_time_s=round(end_time, 9) if completed else None,
        path_length_m=path_length,
        replans=replans,
        plan_failures=plan_failures,
        belief_changes=sampler.changes,
        labels_drawn=sampler.draws,
        min_dist_id_m=minima[0],
        min_dist_ood_m=minima[1],
        min_dist_bg_m=minima[2],
        max_intrusion_m=float(scorer.deepest_intrusion_m),
        time_in_zones_s=round(scorer.time_in_zones_s, 9),
        collision_object=collision_object,
        collision_class=None
        if collision_object is None
        else TRUE_CLASSES[int(world.classes[collision_object])],
        planner_s=planner_s,
        wall_s=time.perf_counter() - wall_start,
    )
    if trace is not None:
        trace.result = result.to_dict()
    return result
