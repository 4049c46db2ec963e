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

import functools
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from navsim.agents import Agent
from navsim.config import TRUE_CLASSES, Scenario
from navsim.dynamics import CONTACT_MARGIN_M, PathTracker, braking_clears
from navsim.geometry import segment_clearance, segment_deepening
from navsim.perception.model import episode_matrix
from navsim.perception.sampler import UNSEEN, LabelSampler
from navsim.perception.sight import Heading
from navsim.physics import Physics, physics_window
from navsim.planner.grid import Occupancy, VoxelGrid, belief_radii
from navsim.planner.plan import Plan, plan_path
from navsim.scoring import (
    OBSTACLE,
    TRAVERSABLE,
    EpisodeResult,
    GroundTruthScorer,
    min_completion_time_s,
    polyline_length,
)
from navsim.scoring import UNSEEN as BELIEF_UNSEEN
from navsim.seeding import episode_rng
from navsim.world import World, scenario_world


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
    occupancy = Occupancy(grid, world.centres_m, world.index)
    occupancy.set(
        np.arange(world.n_objects),
        *belief_radii(world.radii_m, world.zones_m, _body_m(scenario), grid.margin_m),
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


def truth_reference(scenario: Scenario, world: World) -> tuple[float | None, float | None]:
    """(length m, T* s) of the shortened ground-truth plan; (None, None) where it has no path.

    T* is the reference time of SCT: the fastest a double integrator could complete the
    mission along that path (``navsim.scoring.min_completion_time_s``).
    """
    plan = ground_truth_plan(scenario, world)
    if plan is None:
        return None, None
    length = float(np.linalg.norm(np.diff(plan.waypoints_m, axis=0), axis=1).sum())
    fastest = min_completion_time_s(
        plan.waypoints_m, np.asarray(scenario.world.goal_m, dtype=float),
        scenario.world.goal_radius_m, max_accel_mps2=scenario.drone.max_accel_mps2,
        max_speed_mps=scenario.drone.max_speed_mps,
    )  # fmt: skip
    return length, fastest


@functools.lru_cache(maxsize=512)
def generated_truth_reference(
    scenario: Scenario, n_objects: int, seed: int
) -> tuple[float | None, float | None]:
    """``truth_reference`` of the generated world of (scenario, N, seed).

    Cached per process: every agent at a seed shares it.
    """
    return truth_reference(scenario, generated_world(scenario, n_objects, seed))


@functools.lru_cache(maxsize=2)
def generated_world(scenario: Scenario, n_objects: int, seed: int) -> World:
    """The world of (scenario, N, seed), shared: nothing may write to its arrays.

    Cached per process for the last two: a sweep flies every agent of a seed in a row, and they
    share the world, its spatial index and its physics model.
    """
    return scenario_world(scenario, n_objects, seed)


def _body_m(scenario: Scenario) -> float:
    return scenario.drone.radius_m + scenario.planner.body_allowance_m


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
        world = generated_world(scenario, n_objects, seed)
        truth_m, truth_s = generated_truth_reference(scenario, n_objects, seed)
    else:
        truth_m, truth_s = truth_reference(scenario, world)
    drone, planner_cfg = scenario.drone, scenario.planner
    start = np.asarray(scenario.world.start_m, dtype=float)
    goal = np.asarray(scenario.world.goal_m, dtype=float)
    centres = np.ascontiguousarray(world.centres_m, dtype=np.float64).reshape(-1, 3)

    physics = Physics(world, drone, window_m=physics_window(world))
    physics.reset(start)
    matrix = episode_matrix(agent.model, episode_rng(seed, n_objects, agent.name))
    sensor = scenario.perception if agent.perception is None else agent.perception
    sampler = LabelSampler(world, matrix, sensor, seed=seed, agent=agent.name, model=agent.model)
    heading = Heading(goal - start, sensor.heading_min_speed_mps)
    grid = VoxelGrid(scenario.world.size_m, planner_cfg.cell_m)
    occupancy = Occupancy(grid, world.centres_m, world.index)
    # believed standoff per label, from the surface to the drone's centre (NaN: traversable)
    label_zone = agent.model.clearance_array + scenario.scoring.centre_offset_m(drone.radius_m)
    body_m = _body_m(scenario)
    contact_m = world.radii_m + drone.radius_m
    guard_m = np.full(world.n_objects, np.nan)  # believed bodies the tracker keeps out of
    believed_zone_m = np.full(world.n_objects, np.nan)  # believed zones about the centres
    late = np.zeros(world.n_objects, dtype=bool)  # believed an obstacle too late to stop
    any_late = False  # late.any(), kept up to date
    tracker = PathTracker(drone, planner_cfg, world.index)
    reach_m = 0.0  # at least every believed body and zone radius: what the guards look for
    substep_s = drone.physics_timestep_s
    scorer = GroundTruthScorer(
        world, goal, scenario.world.goal_radius_m, substep_s, drone, planner_cfg.speed_gain
    )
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
    stuck_since: float | None = None
    replans = plan_failures = no_way_out = escape_steps = 0
    planner_s = 0.0
    collision_object: int | None = None
    flying, need_plan, from_inside = False, True, False
    planned_at = start
    leaving: tuple[int, int, int] | None = None  # exit cell of a way out with no way on
    for step in range(max_steps):
        t0 = step * drone.dt_s
        position, velocity = physics.position_m, physics.velocity_mps

        # perceive, then update the belief: occupancy, bodies, what the scorer knows
        changed = sampler.perceive(position, heading.update(velocity))
        if changed.size:
            labels = sampler.labels[changed]
            seen = labels != UNSEEN
            zone = np.where(seen, label_zone[labels], np.nan)
            if occupancy.set(changed, *belief_radii(world.radii_m[changed], zone, body_m,
                                                     grid.margin_m)):  # fmt: skip
                # a way out with no way on is flown to its end, where the drone plans again,
                # unless its exit is no longer free
                need_plan = leaving is None or occupancy.is_blocked(leaving)
            obstacle = ~np.isnan(zone)
            newly = changed[obstacle & np.isnan(guard_m[changed])]
            guard_m[changed] = np.where(obstacle, contact_m[changed] + CONTACT_MARGIN_M, np.nan)
            believed_zone_m[changed] = zone + world.radii_m[changed]
            if obstacle.any():
                reach_m = max(reach_m, float(np.nanmax(believed_zone_m[changed])),
                              float(np.nanmax(guard_m[changed])))  # fmt: skip
            late[newly] = ~braking_clears(position, velocity, centres[newly], contact_m[newly],
                                          drone, planner_cfg.speed_gain)  # fmt: skip
            if flying and newly.size and not need_plan:
                # a new body inside blocked cells leaves the occupancy as it was, but it may
                # lie across a way out being flown: then the path is blocked
                need_plan = _crosses(tracker.remaining_chain(position), centres[newly],
                                     world.radii_m[newly] + body_m)  # fmt: skip
            late[changed[~obstacle]] = False
            any_late = bool(late.any())
            codes = np.where(seen, np.where(obstacle, OBSTACLE, TRAVERSABLE), BELIEF_UNSEEN)
            scorer.believe(changed, codes, zone, position, velocity)
        if step == 0:
            scorer.score(start[None, :])  # the start, under the first belief
        scorer.review(position, velocity)
        if any_late:
            was = np.flatnonzero(late)
            late[was] = ~braking_clears(
                position, velocity, centres[was], contact_m[was], drone, planner_cfg.speed_gain
            )
            any_late = bool(late.any())

        at_rest = not flying and float(velocity @ velocity) < REST_SPEED_MPS**2
        if at_rest and not np.array_equal(position, planned_at):
            need_plan = True  # braking has moved it since its last try: try once more here
        if need_plan:
            planned_at = position
            tic = time.perf_counter()
            plan = plan_path(
                occupancy, position, goal, centres,
                goal_radius_m=scenario.world.goal_radius_m,
                escape_weight=planner_cfg.escape_weight, max_expansions=budget,
                tracking_allowance_m=planner_cfg.body_allowance_m,
            )  # fmt: skip
            planner_s += time.perf_counter() - tic
            replans += 1
            need_plan = False
            flying = plan is not None
            leaving = None
            if flying:
                if not plan.reaches_goal:
                    leaving = grid.cell_of(plan.waypoints_m[-1])
                tracker.set_path(plan.waypoints_m, careful_segments=plan.escape_segments)
                from_inside = _inside_a_zone(occupancy, position)
            else:
                plan_failures += 1
                no_way_out += occupancy.is_blocked(grid.cell_of(position))
            if on_plan is not None:
                on_plan(t0, plan, occupancy.blocking_radius_m - grid.margin_m)
            if trace is not None:
                trace.plans.append(_trace_plan(t0, plan))

        if at_rest and not flying and changed.size == 0:
            # At rest without a path, tried from here: no motion means no redraw and no new
            # object in range, so the belief, and with it everything else, stays as it is
            # until the time limit.
            scorer.hold(position, (max_steps - step) * drone.substeps)
            outcome, stuck_since = "stuck", round(t0, 9)
            if trace is not None:
                trace.steps.append(_trace_step(t0, position, velocity, np.zeros(3), sampler, -1))
            break
        bodies = (centres, guard_m)
        if flying:
            accel = tracker.command(position, velocity, bodies, believed_zone_m, reach_m)
            escape_steps += tracker.last_careful
        else:
            accel = tracker.brake_command(velocity, position, bodies, believed_zone_m, reach_m)
        if trace is not None:
            plan_index = len(trace.plans) - 1 if flying else -1
            trace.steps.append(_trace_step(t0, position, velocity, accel, sampler, plan_index))

        record = physics.step(accel)
        escaping = flying and tracker.last_careful and from_inside
        at_goal = scorer.score(record.positions_m, escaping=escaping)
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
    by_cause = scorer.time_by_cause_s()
    collision_cause = None
    if collision_object is not None:
        label = int(sampler.labels[collision_object])
        if label == UNSEEN:
            collision_cause = "unseen"
        elif np.isnan(guard_m[collision_object]):
            collision_cause = "missed"
        else:
            collision_cause = "late" if late[collision_object] else "planner"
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
        stuck_since_s=stuck_since,
        path_length_m=path_length,
        replans=replans,
        plan_failures=plan_failures,
        no_way_out=no_way_out,
        escape_time_s=round(escape_steps * drone.dt_s, 9),
        guard_brakes=tracker.guard_brakes,
        belief_changes=sampler.changes,
        labels_drawn=sampler.draws,
        min_dist_id_m=minima[0],
        min_dist_ood_m=minima[1],
        min_dist_bg_m=minima[2],
        min_zone_margin_m=None
        if math.isinf(scorer.min_zone_margin_m)
        else float(scorer.min_zone_margin_m),
        max_intrusion_m=float(scorer.deepest_intrusion_m),
        time_in_zones_s=round(scorer.time_in_zones_s, 9),
        time_in_zones_unseen_s=by_cause["unseen"],
        time_in_zones_misclassified_s=by_cause["misclassified"],
        time_in_zones_late_s=by_cause["late"],
        time_in_zones_trapped_s=by_cause["trapped"],
        time_in_zones_tracking_s=by_cause["tracking"],
        intrusion_cause=scorer.first_intrusion_cause,
        collision_object=collision_object,
        collision_class=None
        if collision_object is None
        else TRUE_CLASSES[int(world.classes[collision_object])],
        collision_cause=collision_cause,
        truth_feasible=truth_m is not None,
        truth_path_m=truth_m,
        truth_min_time_s=truth_s,
        planner_s=planner_s,
        wall_s=time.perf_counter() - wall_start,
    )
    if trace is not None:
        trace.result = result.to_dict()
    return result


def _inside_a_zone(occupancy: Occupancy, position: np.ndarray) -> bool:
    """True when the drone's centre is inside a believed zone (blocking radius - margin)."""
    index = occupancy.index
    near = index.near_point(position, occupancy.max_blocking_radius_m)
    zones = occupancy.blocking_radii[near] - occupancy.grid.margin_m
    return segment_clearance(position, position, index.centres_m[near], zones) < 0.0


def _crosses(chain_m: np.ndarray, centres_m: np.ndarray, radii_m: np.ndarray) -> bool:
    """True when a segment of the chain goes deeper into one of the spheres than it starts."""
    return any(
        segment_deepening(a, b, centres_m, radii_m) < 0.0 for a, b in zip(chain_m[:-1], chain_m[1:])
    )


def _trace_plan(t: float, plan: Plan | None) -> dict:
    if plan is None:
        return {"t": t, "waypoints": None}
    return {
        "t": t,
        "waypoints": plan.waypoints_m.tolist(),
        "escape_segments": plan.escape_segments,
        "reaches_goal": plan.reaches_goal,
    }
