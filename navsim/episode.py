"""One episode, end to end: perceive, update belief, replan if needed, control, step, score.

world = generate_world(...)            plain data, shared by every agent at this seed
loop every control step (dt):
    perceive        Episode.perceive: the sensor's labels, the belief they make, the scorer told
    decide          Autopilot.decide: replan when the belief or the path asks for it;
                    Autopilot.command: the controller's acceleration, within |a| and |v| limits
    step physics    Episode.step: MuJoCo sub-steps, positions read back after each
    score           exact sphere distances at every sub-step; goal / collision / stuck / timeout

The stages are seams (``navsim.stages``): a planner or a controller of your own flies the same
loop (``run_episode(..., planner=..., controller=...)``), and so does a learned policy through
the Gymnasium environment (``navsim.gym``), which calls ``Episode`` directly.
"""

from __future__ import annotations

import functools
import json
import math
import numbers
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numba
import numpy as np

from navsim import kernels, loop, scoring
from navsim.agents import Agent
from navsim.config import TRUE_CLASSES, Scenario
from navsim.dynamics import braking_clears
from navsim.geometry import segment_deepening
from navsim.loop import (
    COMMANDED,
    ENDED,
    FROM_START,
    OBSERVED,
    REST_SPEED_MPS,
    START,
    TOUCHED,
    Handover,
)
from navsim.perception.proposal import Tilt
from navsim.perception.sampler import UNSEEN
from navsim.perception.split import Split
from navsim.physics import Physics, StepRecord, physics_window
from navsim.planner.feasibility import (
    decide,
    proven_disconnected,
    smallest_gap_m,
    spheres_outside,
)
from navsim.planner.plan import Plan
from navsim.scoring import (
    OBSTACLE,
    EpisodeResult,
    GroundTruthScorer,
    flagged_ids,
    min_completion_time_s,
    polyline_length,
)
from navsim.stages import (
    Belief,
    BeliefUpdate,
    Controller,
    DroneState,
    GuardedTracker,
    LabelSensor,
    Planner,
    Sensor,
    VoxelBelief,
    VoxelPlanner,
)
from navsim.world import World, scenario_world

kernels.drop_stale()  # before any kernel loads: none made from other sources (navsim.kernels)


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


@dataclass(frozen=True)
class TruthReference:
    """Whether the ground truth admits a path, and the path that shows it.

    Attributes:
        feasible: True when a witness path keeps ``scoring.feasibility_margin_m`` outside every
            true zone, False when an outer bound proves that none does, None when undecided
            (``navsim.planner.feasibility``).
        witness_m: (K, 3) the witness, from the start into the goal ball; None unless feasible.
        path_m: its length (SPL's shortest path), metres.
        margin_m: its smallest distance to a true zone, metres (at least the margin asked).
        min_time_s: T*, SCT's reference time: the fastest a double integrator could complete
            the mission along it (``navsim.scoring.min_completion_time_s``).
    """

    feasible: bool | None
    witness_m: np.ndarray | None = None
    path_m: float | None = None
    margin_m: float | None = None
    min_time_s: float | None = None


def true_spheres(world: World) -> tuple[np.ndarray, np.ndarray]:
    """(centres, zone radius = object radius + true zone) of the objects with a zone (id, ood)."""
    zoned = np.flatnonzero(~np.isnan(world.zones_m))
    return world.centres_m[zoned], world.radii_m[zoned] + world.zones_m[zoned]


def truth_reference(scenario: Scenario, world: World) -> TruthReference:
    """Decide the ground truth's feasibility from the start (``TruthReference``).

    Every true zone is grown by ``scoring.feasibility_margin_m``; the witness is checked
    exactly against all of them and the box, and T* is taken along it.
    """
    centres, zones = true_spheres(world)
    goal = np.asarray(scenario.world.goal_m, dtype=float)
    decision = decide(
        scenario.world.size_m, centres, zones + scenario.scoring.feasibility_margin_m,
        np.asarray(scenario.world.start_m, dtype=float), goal, scenario.world.goal_radius_m,
    )  # fmt: skip
    witness = decision.witness_m
    if witness is None:
        return TruthReference(decision.feasible)
    fastest = min_completion_time_s(
        witness, goal, scenario.world.goal_radius_m, max_accel_mps2=scenario.drone.max_accel_mps2,
        max_speed_mps=scenario.drone.max_speed_mps,
    )  # fmt: skip
    return TruthReference(True, witness, decision.length_m, smallest_gap_m(witness, centres, zones),
                          fastest)  # fmt: skip


@functools.lru_cache(maxsize=512)
def generated_truth_reference(scenario: Scenario, n_objects: int, seed: int) -> TruthReference:
    """``truth_reference`` of the generated world of (scenario, N, seed).

    It depends on the world only, never on the agent: cached per process, so every agent at a
    seed flown by one worker shares one decision.
    """
    return truth_reference(scenario, generated_world(scenario, n_objects, seed))


@functools.lru_cache(maxsize=2)
def generated_world(scenario: Scenario, n_objects: int, seed: int) -> World:
    """The world of (scenario, N, seed), shared: nothing may write to its arrays.

    Cached per process for the last two: a sweep flies every agent of a seed in a row, and they
    share the world, its spatial index and its physics model.
    """
    return scenario_world(scenario, n_objects, seed)


STUCK_CAUSES = ("no_path", "no_progress")
"""Why a drone ended stuck: at rest without a plan, seeing nothing new (``no_path``), or still
within ``scoring.no_progress_m`` of where it was ``scoring.no_progress_s`` before
(``no_progress``)."""


class Episode:
    """One mission in the world of (scenario, N, seed): everything but the decisions.

    It owns the ground truth (world, MuJoCo physics), the sensor, the belief and the scorer,
    and advances one control step at a time: ``perceive`` at the step's start, then ``step``
    with the acceleration to hold over it. Whoever chooses the accelerations (navsim's
    ``Autopilot``, a user's planner and controller, a learned policy through
    ``navsim.gym``) is scored alike. The record (``result``) describes what the drone did;
    the planner's own counters come from the driver.

    Args:
        scenario: every world, drone, perception, planner and scoring parameter.
        agent: the perception model and label policy; its name keys its random streams.
        n_objects: N, the number of objects (equal parts id / ood / bg).
        seed: the episode seed; the world depends only on (scenario, N, seed).
        trace: if given, filled with the per-control-step record.
        world: a prepared world to fly instead of the generated one (tests, hand-built maps).
        sensor: what observes the world (default: ``LabelSensor``).
        belief: what the labels make of it (default: ``VoxelBelief``).
        tilt: draw the default sensor's perception from this proposal and fill in the
            episode's weight (``navsim.perception.proposal``); None: from the model.
        split: take this splitting flight's labels in the default sensor
            (``navsim.perception.split``); None: those drawn.

    Raises:
        TypeError: an argument of the wrong type; ValueError: ``n_objects`` or ``seed`` < 0
            (the message names the argument; nothing is built).
    """

    def __init__(
        self,
        scenario: Scenario,
        agent: Agent,
        *,
        n_objects: int,
        seed: int,
        trace: Trace | None = None,
        world: World | None = None,
        sensor: Sensor | None = None,
        belief: Belief | None = None,
        tilt: Tilt | None = None,
        split: Split | None = None,
    ) -> None:
        for name, value, kind in (
            ("scenario", scenario, Scenario),
            ("agent", agent, Agent),
            ("trace", trace, (Trace, type(None))),
            ("world", world, (World, type(None))),
        ):
            if not isinstance(value, kind):
                what = getattr(kind, "__name__", None) or f"{kind[0].__name__} or None"
                raise TypeError(f"{name} must be a {what}, got {type(value).__name__}")
        for name, value in (("n_objects", n_objects), ("seed", seed)):
            if not isinstance(value, numbers.Integral) or isinstance(value, (bool, np.bool_)):
                raise TypeError(
                    f"{name} must be an integer >= 0, got {type(value).__name__} {value!r}"
                )
            if value < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
        self.wall_start = time.perf_counter()
        self.scenario, self.agent = scenario, agent
        self.n_objects, self.seed = n_objects, seed
        if world is None:
            world = generated_world(scenario, n_objects, seed)
            self.truth = generated_truth_reference(scenario, n_objects, seed)
        else:
            self.truth = truth_reference(scenario, world)
        self.world, self.trace = world, trace
        drone = scenario.drone
        self.start_m = np.asarray(scenario.world.start_m, dtype=float)
        self.goal_m = np.asarray(scenario.world.goal_m, dtype=float)
        self.physics = Physics(world, drone, window_m=physics_window(world))
        self.physics.reset(self.start_m)
        self.sensor = sensor or LabelSensor(
            scenario, agent, world, n_objects=n_objects, seed=seed, tilt=tilt, split=split
        )
        self.belief = belief or VoxelBelief(scenario, agent, world)
        self.scorer = GroundTruthScorer(
            world, self.goal_m, scenario.world.goal_radius_m, drone.physics_timestep_s, drone,
            scenario.planner.speed_gain,
        )  # fmt: skip
        self._centres = np.ascontiguousarray(world.centres_m, dtype=np.float64).reshape(-1, 3)
        self._contact_m = world.radii_m + drone.radius_m
        self._late = np.zeros(world.n_objects, dtype=bool)  # an obstacle believed too late
        self._late_ids = np.empty(0, dtype=np.int64)  # np.flatnonzero(self._late), kept up to date
        self.max_steps = math.ceil(scenario.scoring.time_limit_s / drone.dt_s - 1e-9)
        self.step_index = 0
        self.outcome = "timeout"
        self.end_time_s = self.max_steps * drone.dt_s
        self.path_length_m = 0.0
        self.belief_changes = 0  # labels changed (drawn anew or forgotten), over the episode
        self.collision_object: int | None = None
        self.rest_since_s: float | None = None  # at rest, seeing nothing new, since then
        self.stuck_cause: str | None = None
        self._saw_nothing = True  # no label changed at this step's perception
        self._starts = np.empty((self.max_steps + 1, 3))  # the position at each step's start
        self._starts[0] = self.start_m
        self._window = round(scenario.scoring.no_progress_s / drone.dt_s)
        self.update = BeliefUpdate.nothing()
        self.state = DroneState(0.0, self.start_m.copy(), np.zeros(3))
        self._at_rest = True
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

    @property
    def done(self) -> bool:
        """The mission ended (goal or collision) or the time limit came."""
        return self.outcome != "timeout" or self.step_index >= self.max_steps

    def perceive(self, *, observed: np.ndarray | None = None) -> BeliefUpdate:
        """Start a control step: observe, update the belief, tell the scorer what is believed.

        ``observed``: the objects whose label changed, where the sensor has already observed
        this step (``navsim.loop``); None observes now.
        """
        physics, drone = self.physics, self.scenario.drone
        t0 = self.step_index * drone.dt_s
        position, velocity = physics.position_m, physics.velocity_mps
        state = self.state = DroneState(t0, position, velocity)
        self._at_rest = float(velocity @ velocity) < REST_SPEED_MPS**2
        changed = self.sensor.observe(state) if observed is None else observed
        self.belief_changes += changed.size
        update = self.update = self.belief.update(changed, self.sensor.labels)
        was = self._late_ids  # late before this update: reviewed below, the new ones just now
        if update.indices.size:
            newly = update.new_obstacles
            self._late[newly] = ~braking_clears(position, velocity, self._centres[newly],
                                                self._contact_m[newly], drone,
                                                self.scenario.planner.speed_gain)  # fmt: skip
            self._late[update.indices[update.codes != OBSTACLE]] = False
            self._late_ids = flagged_ids(self._late, was, update.indices)
            was = was[self._late[was]]
            self.scorer.believe(update.indices, update.codes, update.zones_m, position, velocity)
        if self.step_index == 0:
            self.scorer.score(self.start_m[None, :])  # the start, under the first belief
        self.scorer.review(position, velocity)
        if was.size:
            self._late[was] = ~braking_clears(
                position, velocity, self._centres[was], self._contact_m[was], drone,
                self.scenario.planner.speed_gain,
            )  # fmt: skip
            self._late_ids = self._late_ids[self._late[self._late_ids]]
        self._saw_nothing = changed.size == 0
        return update

    @property
    def at_rest(self) -> bool:
        """The drone's speed at this step's start is below ``REST_SPEED_MPS``."""
        return self._at_rest

    def step(
        self, accel_mps2: np.ndarray, *, plan_index: int = -1, record: StepRecord | None = None
    ) -> None:
        """Hold ``accel_mps2`` over this control step and score it; end at a goal or a collision.

        A drone at rest given exactly no acceleration stays exactly where it is (stepping
        MuJoCo would move it by its residual 1e-16 m/s); its position is scored for every
        sub-step. ``plan_index`` is the trace's index of the plan flown (-1: none); ``record``
        is the physics of this step where it has already been stepped (``navsim.loop``).

        At rest, commanding no motion (|a| dt below ``REST_SPEED_MPS``) and seeing nothing new,
        the drone is still: ``rest_since_s`` holds since when. A drone that ends this step
        within ``scoring.no_progress_m`` of where it was ``scoring.no_progress_s`` before ends
        the episode stuck (``no_progress``).
        """
        physics, drone = self.physics, self.scenario.drone
        state, substep_s = self.state, drone.physics_timestep_s
        accel = np.asarray(accel_mps2, dtype=float)
        still = (
            self._at_rest and self._saw_nothing and float(accel @ accel) * drone.dt_s**2
            < REST_SPEED_MPS**2
        )  # fmt: skip
        if not still:
            self.rest_since_s = None
        elif self.rest_since_s is None:
            self.rest_since_s = state.t_s
        if self.trace is not None:
            self.trace.steps.append(
                _trace_step(
                    state.t_s, state.position_m, state.velocity_mps, accel, self.sensor, plan_index
                )  # fmt: skip
            )
        if record is None and self._at_rest and not accel.any():
            positions = np.repeat(state.position_m[None, :], drone.substeps, axis=0)
            contact_substep, contact_object = -1, -1
        else:
            record = record or physics.step(accel)
            positions = record.positions_m
            contact_substep, contact_object = record.contact_substep, record.contact_object
        at_goal = self.scorer.score(positions)
        flown = positions
        t0 = state.t_s
        if contact_object >= 0 and not 0 <= at_goal < contact_substep:
            self.outcome, self.collision_object = "collision", contact_object
            self.end_time_s = t0 + (contact_substep + 1) * substep_s
        elif at_goal >= 0:
            self.outcome, self.end_time_s = "goal", t0 + (at_goal + 1) * substep_s
            flown = flown[: at_goal + 1]
        self.path_length_m += polyline_length(state.position_m, flown)
        self.step_index += 1
        if self.outcome == "timeout":
            self._review_progress(positions[-1])

    def _review_progress(self, position_m: np.ndarray) -> None:
        """End the episode stuck (``no_progress``) when the drone is still where it was."""
        k, window = self.step_index, self._window
        self._starts[k] = position_m
        if k < window:
            return
        then = self._starts[k - window]
        if float(np.linalg.norm(position_m - then)) < self.scenario.scoring.no_progress_m:
            self.outcome, self.stuck_cause = "stuck", "no_progress"
            self.end_time_s = k * self.scenario.drone.dt_s
            if (
                self.rest_since_s is None
            ):  # at rest since: stuck since then; else the window's start
                self.rest_since_s = (k - window) * self.scenario.drone.dt_s

    def hold_to_limit(self) -> None:
        """Score the rest position for every sub-step left, as stepping to the limit would.

        For a drone at rest that can see nothing new from here on: at no cost.
        """
        drone, state = self.scenario.drone, self.state
        if self.rest_since_s is None:
            self.rest_since_s = state.t_s
        self.scorer.hold(state.position_m, (self.max_steps - self.step_index) * drone.substeps)
        if self.trace is not None:
            self.trace.steps.append(
                _trace_step(
                    state.t_s, state.position_m, state.velocity_mps, np.zeros(3), self.sensor, -1
                )  # fmt: skip
            )
        self.step_index = self.max_steps

    def stuck_proven(self) -> bool | None:
        """Whether the belief, from where the drone is, is proven to hold no path to the goal.

        The outer bound of ``navsim.planner.feasibility`` over the believed zones (clearance +
        radius about each centre), where a zone the drone is inside binds only as far as the
        drone already is (it may leave it: believed zones are soft on a way out). None for a
        belief without zones (a user's own).
        """
        zones = getattr(self.belief, "zone_m", None)
        if zones is None:
            return None
        position = self.physics.position_m
        centres, radii = spheres_outside(position, self._centres, zones)
        return proven_disconnected(self.scenario.world.size_m, centres, radii, position,
                                   self.goal_m, self.scenario.world.goal_radius_m)  # fmt: skip

    def collision_cause(self) -> str | None:
        """What the agent believed about the object it hit (``COLLISION_CAUSES``), or None."""
        hit = self.collision_object
        if hit is None:
            return None
        if int(self.sensor.labels[hit]) == UNSEEN:
            return "unseen"
        if not self.belief.obstacle(hit):
            return "missed"
        return "late" if self._late[hit] else "planner"

    def result(self, pilot: PilotStats | None = None) -> EpisodeResult:
        """The episode's record; ``pilot`` supplies the planner's counters (zero without one)."""
        pilot = pilot or PilotStats()
        scorer, world, drone = self.scorer, self.world, self.scenario.drone
        outcome, stuck_since, cause = self.outcome, None, self.stuck_cause
        if outcome == "timeout" and self.rest_since_s is not None:
            outcome, cause = "stuck", "no_path"
        if outcome == "stuck":
            stuck_since = round(self.rest_since_s, 9)
        completed = outcome == "goal"
        collided = outcome == "collision"
        intruded = scorer.inside_substeps > 0
        unsafe = collided or intruded
        minima = [None if math.isinf(x) else float(x) for x in scorer.min_surface_m]
        by_cause = scorer.time_by_cause_s()
        truth = self.truth
        hit = self.collision_object
        result = EpisodeResult(
            agent=self.agent.name,
            model=self.agent.model.name,
            n_objects=self.n_objects,
            seed=self.seed,
            outcome=outcome,
            completed=completed,
            unsafe=unsafe,
            collided=collided,
            intruded=intruded,
            safe_mission=completed and not unsafe,
            time_s=round(self.end_time_s, 9),
            completion_time_s=round(self.end_time_s, 9) if completed else None,
            stuck_since_s=stuck_since,
            stuck_cause=cause,
            stuck_proven=None if outcome != "stuck" else self.stuck_proven(),
            path_length_m=self.path_length_m,
            replans=pilot.replans,
            plan_failures=pilot.plan_failures,
            no_way_out=pilot.no_way_out,
            escape_time_s=round(pilot.escape_steps * drone.dt_s, 9),
            guard_brakes=pilot.guard_brakes,
            belief_changes=self.belief_changes,
            labels_drawn=getattr(self.sensor, "draws", 0),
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
            collision_object=hit,
            collision_class=None if hit is None else TRUE_CLASSES[int(world.classes[hit])],
            collision_cause=self.collision_cause(),
            truth_feasible=truth.feasible,
            truth_path_m=truth.path_m,
            truth_margin_m=truth.margin_m,
            truth_min_time_s=truth.min_time_s,
            planner_s=pilot.planner_s,
            wall_s=time.perf_counter() - self.wall_start,
        )
        if self.trace is not None:
            self.trace.result = result.to_dict()
        return result


@dataclass
class PilotStats:
    """The counters of whoever planned an episode, as the record reports them."""

    replans: int = 0
    plan_failures: int = 0
    no_way_out: int = 0
    escape_steps: int = 0
    guard_brakes: int = 0
    planner_s: float = 0.0


class Autopilot:
    """navsim's driver of an ``Episode``: a planner, a controller, and when to replan.

    It replans exactly when the belief turns a cell free or blocked (the paper's rule), when
    the chain being flown runs out, when a newly believed body lies across it, and when a
    drone that braked to rest without a plan has moved since it last tried; a plan on the fine
    lattices (``Plan.guard_zones``) is kept while it stays valid: it is replanned when a
    changed zone lies across it or it runs out, not at every change of the voxels; a way out with no
    way on is flown to its end unless its exit cell is no longer free. ``act`` returns None
    when the drone is at rest without a plan, tried from where it is, and saw nothing new:
    then nothing can change before the time limit.

    Args:
        episode: the episode it flies.
        planner: plans through the belief (default: ``VoxelPlanner``).
        controller: flies the plan (default: ``GuardedTracker`` on the episode's belief).
        on_plan: called after every planning call with (time s, the plan or None, the believed
            inflated radius per object = clearance + radius in metres, NaN where ignored).
    """

    def __init__(
        self,
        episode: Episode,
        *,
        planner: Planner | None = None,
        controller: Controller | None = None,
        on_plan: Callable[[float, Plan | None, np.ndarray], None] | None = None,
    ) -> None:
        self.episode = episode
        self.planner = planner or VoxelPlanner(episode.scenario)
        self.controller = controller or GuardedTracker(episode.scenario, episode.belief)
        self.on_plan = on_plan
        self.stats = PilotStats()
        self.plan: Plan | None = None
        self._need_plan = True
        self._planned_at = episode.start_m
        self._leaving: tuple[int, int, int] | None = None  # exit cell of a way out, no way on
        self._body_m = episode.scenario.body_m
        # a voxel belief's grid and occupancy (None for a belief without them)
        self._grid = getattr(episode.belief, "grid", None)
        self._occupancy = getattr(episode.belief, "occupancy", None)

    def act(self) -> np.ndarray | None:
        """The acceleration for this control step (after ``Episode.perceive``), or None."""
        return self.command() if self.decide() else None

    def decide(self) -> bool:
        """Replan if this step asks for it (after ``Episode.perceive``).

        Returns False when the drone is at rest without a plan, tried from where it is, and
        saw nothing new: nothing can change before the time limit.
        """
        episode = self.episode
        state, update = episode.state, episode.update
        flying = self.plan is not None
        fine = flying and self.plan.guard_zones and self._occupancy is not None
        if update.occupancy_changed and not fine:
            self._need_plan = self._leaving is None or self._occupancy.is_blocked(self._leaving)
        newly = update.new_obstacles
        if flying and newly.size and not self._need_plan:
            # a new body inside blocked cells leaves the occupancy as it was, but it may lie
            # across a way out being flown: then the path is blocked
            self._need_plan = _crosses(
                self.controller.path_ahead_m(state), episode._centres[newly],
                episode.world.radii_m[newly] + self._body_m,
            )  # fmt: skip
        if fine and update.indices.size and not self._need_plan:
            # a plan of the fine lattice keeps the zones exactly, not the voxels' margin: a
            # zone that changed inside blocked voxels may lie across it
            changed = update.indices
            self._need_plan = _crosses(
                self.controller.path_ahead_m(state), episode._centres[changed],
                self._occupancy.zone_radii[changed],
            )  # fmt: skip
        at_rest = not flying and episode.at_rest
        if at_rest and not np.array_equal(state.position_m, self._planned_at):
            self._need_plan = True  # braking has moved it since its last try: try once more
        if self._need_plan:
            self._replan(state)
            flying = self.plan is not None
        return not (at_rest and not flying and update.indices.size == 0)

    def command(self) -> np.ndarray:
        """The controller's acceleration for this step, on the plan ``decide`` left."""
        accel = self.controller.command(self.episode.state, self.plan)
        if self.plan is not None:
            self.stats.escape_steps += self.controller.on_way_out
        return accel

    def _replan(self, state: DroneState) -> None:
        episode, grid, occupancy = self.episode, self._grid, self._occupancy
        self._planned_at = state.position_m
        tic = time.perf_counter()
        plan = self.planner.plan(episode.belief, state.position_m, episode.goal_m)
        self.stats.planner_s += time.perf_counter() - tic
        self.stats.replans += 1
        self._need_plan = False
        self.plan, self._leaving = plan, None
        if isinstance(episode.sensor, LabelSensor):  # a splitting flight logs by the plan
            episode.sensor.follow(state.position_m[None] if plan is None else plan.waypoints_m)
        if plan is not None:
            if not plan.reaches_goal and grid is not None:
                self._leaving = grid.cell_of(plan.waypoints_m[-1])
        else:
            self.stats.plan_failures += 1
            if occupancy is not None:
                self.stats.no_way_out += occupancy.is_blocked(grid.cell_of(state.position_m))
        if self.on_plan is not None and occupancy is not None:
            self.on_plan(state.t_s, plan, occupancy.blocking_radius_m - grid.margin_m)
        trace = episode.trace
        if trace is not None:
            trace.plans.append(_trace_plan(state.t_s, plan))

    @property
    def plan_index(self) -> int:
        """The trace's index of the plan being flown (-1: none)."""
        trace = self.episode.trace
        return -1 if trace is None or self.plan is None else len(trace.plans) - 1

    def after_step(self) -> None:
        """After the physics step: a chain that has run out needs a new plan."""
        episode = self.episode
        if self.plan is not None and not episode.done:
            position = episode.physics.position_m
            state = DroneState(episode.step_index * episode.scenario.drone.dt_s, position,
                               episode.physics.velocity_mps)  # fmt: skip
            if self.controller.path_left_m(state) <= 1e-6:
                self._need_plan = True

    def finish(self) -> PilotStats:
        """The counters for the record."""
        self.stats.guard_brakes = getattr(self.controller, "guard_brakes", 0)
        return self.stats


class SteadyLoop:
    """Flies an episode's steady steps in one compiled call (``navsim.loop``).

    Use ``SteadyLoop.of(episode, pilot)``, which is None where a stage, a trace or the physics
    rules the compiled loop out. It hands the kernel the very arrays the episode's sensor,
    belief, tracker, scorer and MuJoCo data hold, and copies the counters the kernel advanced
    back into those objects at each hand-over: the kernel is their compiled twin, and
    ``tests/test_loop.py`` holds the two to the same records.
    """

    def __init__(self, episode: Episode, pilot: Autopilot) -> None:
        self.episode, self.pilot = episode, pilot
        self.sensor: LabelSensor = episode.sensor
        self.sampler = self.sensor.sampler
        self.belief: VoxelBelief = episode.belief
        self.controller: GuardedTracker = pilot.controller
        self.tracker = self.controller.tracker
        self.scorer = episode.scorer
        self.physics = episode.physics
        scenario = episode.scenario
        drone, perception = scenario.drone, self.sampler._config
        floats = np.zeros(loop.N_FLOATS)
        floats[loop.F_DT], floats[loop.F_DT2] = drone.dt_s, drone.dt_s**2
        floats[loop.F_REST2] = REST_SPEED_MPS**2
        floats[loop.F_SUBSTEP] = drone.physics_timestep_s
        floats[loop.F_NO_PROGRESS_M] = scenario.scoring.no_progress_m
        tracker = self.tracker
        floats[loop.F_LOOKAHEAD], floats[loop.F_CORNER_SPEED] = (
            tracker.lookahead,
            tracker.corner_speed,
        )
        floats[loop.F_MAX_SPEED], floats[loop.F_BRAKE] = tracker.max_speed, tracker.brake
        floats[loop.F_GAIN], floats[loop.F_MAX_ACCEL] = tracker.gain, tracker.max_accel
        floats[loop.F_ZONE_MAX] = self.scorer._zone_max
        floats[loop.F_GOAL_RADIUS] = self.scorer._goal_radius
        floats[loop.F_HEADING_SPEED] = self.sensor.heading._min_speed
        floats[loop.F_WINDOW_M] = -1.0 if self.physics._window_m is None else self.physics._window_m
        floats[loop.F_DRONE_RADIUS] = drone.radius_m
        floats[loop.F_RANGE_M], floats[loop.F_REDRAW_M] = (
            perception.range_m,
            perception.redraw_distance_m,
        )
        floats[loop.F_COS_REDRAW], floats[loop.F_KEEP] = (
            self.sampler._cos_redraw,
            self.sampler._keep,
        )
        floats[loop.F_WIDEST] = self.sampler._widest_m
        floats[loop.F_SCORE_RADIUS] = self.scorer._index.max_radius_m
        self._floats = floats
        ints = np.zeros(loop.N_INTS, dtype=np.int64)
        ints[loop.I_MAX_STEPS], ints[loop.I_WINDOW] = episode.max_steps, episode._window
        ints[loop.I_REMEMBER] = perception.remember_out_of_range
        ints[loop.I_WINDOWED] = self.physics._window_m is not None
        ints[loop.I_INDEXED] = tracker._index is not None and not tracker._index.whole
        self._ints = ints
        self._vectors = np.zeros((3, 3))
        self._vectors[2] = episode.goal_m
        sampler, scorer = self.sampler, self.scorer
        self._sensor = (
            sampler._centres, sampler._reach_m, sampler._last_draw_m, sampler._index.arrays,
            sampler._tables, sampler.labels, sampler._uniforms, sampler._used, sampler.misses,
            sampler._tilt_tables, sampler._sight_tables,
        )  # fmt: skip
        self._scorer_arrays = (
            scorer._centres, scorer._radii, scorer._zones, scorer._classes, scorer.min_surface_m,
            scorer._belief, scorer._believed_zone, scorer._trapped, scorer._late, scorer._run,
            scorer._cause_steps, scorer._index.arrays,
        )  # fmt: skip
        self._groups = (*scorer._of_class, scorer._zoned)
        self._guard_index = tracker._index.arrays if tracker._index is not None else None

    @classmethod
    def of(cls, episode: Episode, pilot: Autopilot) -> SteadyLoop | None:
        """The compiled loop of ``episode`` flown by ``pilot``, or None where it cannot fly it."""
        sensor = episode.sensor
        if (
            episode.trace is not None
            or type(sensor) is not LabelSensor
            or not sensor.sampler._compiled
            or type(episode.belief) is not VoxelBelief
            or type(pilot.controller) is not GuardedTracker
            or pilot.controller.belief is not episode.belief
            or pilot.controller.tracker._index is None
            or episode.physics._step_function is None
        ):
            return None
        return cls(episode, pilot)

    def can_command(self) -> bool:
        """Whether ``fly(commanding=True)`` can fly this step on from its command.

        After ``Episode.perceive`` and ``Autopilot.decide``: the drone has a plan to track.
        """
        return self.pilot.plan is not None

    def fly(self, *, commanding: bool = False) -> Handover:
        """Fly steady steps; say where the Python loop takes over.

        Args:
            commanding: begin with this step's command (the Python loop has perceived and
                decided, and ``can_command`` holds); else at this step's start.
        """
        episode, pilot = self.episode, self.pilot
        plan = pilot.plan
        late = bool(episode._late_ids.size or self.scorer._late_ids.size)
        if commanding:
            self.controller.take(plan)
        elif (
            plan is None
            or pilot._need_plan
            or episode.step_index == 0
            or late
            or self.controller._plan is not plan
        ):
            return FROM_START
        ints, floats, vectors = self._ints, self._floats, self._vectors
        tracker, scorer, sampler, belief = self.tracker, self.scorer, self.sampler, self.belief
        ints[loop.I_STEP], ints[loop.I_OUTCOME], ints[loop.I_NEED_PLAN] = (
            episode.step_index,
            loop.RUNNING,
            0,
        )
        ints[loop.I_SEGMENT], ints[loop.I_CAREFUL] = tracker._segment, tracker._careful
        ints[loop.I_GUARD_ZONES] = tracker._guard_zones
        ints[loop.I_GUARD_BRAKES], ints[loop.I_ZONE_BRAKES] = (
            tracker.guard_brakes,
            tracker.zone_brakes,
        )
        ints[loop.I_LAST_CAREFUL], ints[loop.I_ESCAPE_STEPS] = (
            tracker.last_careful,
            pilot.stats.escape_steps,
        )
        ints[loop.I_DRAWS] = ints[loop.I_CHANGES] = ints[loop.I_OBSERVED] = 0
        ints[loop.I_COMMANDING], ints[loop.I_SAW_NOTHING], ints[loop.I_LATE] = (
            commanding,
            episode._saw_nothing,
            late,
        )
        ints[loop.I_INSIDE], ints[loop.I_FIRST_CAUSE] = scorer.inside_substeps, -1
        rest = episode.rest_since_s
        floats[loop.F_REST_SINCE] = math.nan if rest is None else rest
        floats[loop.F_END_TIME], floats[loop.F_PATH] = episode.end_time_s, episode.path_length_m
        floats[loop.F_GUARD_REACH] = belief.reach_m
        floats[loop.F_DEEPEST], floats[loop.F_MARGIN] = (
            scorer.deepest_intrusion_m,
            scorer.min_zone_margin_m,
        )
        floats[loop.F_BOUND] = max(scorer._zone_max, scorer._believed_max) + scoring.SCORING_SLACK_M
        vectors[0] = self.sensor.heading.direction
        vectors[1] = self.physics._window_centre
        physics = self.physics
        flight = (
            tracker._waypoints, tracker._lengths, tracker._remaining_after,
            tracker._corner_limits, belief.centres_m, belief.guard_m, belief.zone_m,
            np.ascontiguousarray(plan.soft_zones, dtype=np.int64), self._guard_index,
        )  # fmt: skip
        steps = (
            physics._step_function, physics.model._address, physics.data._address,
            physics._qpos, physics._qvel, physics._ctrl, physics._touch, physics._positions,
            physics._velocities,
        )  # fmt: skip
        trapped = scorer._trapped_ids
        while True:
            phase, changed, drawn, missed, accel, touched, trapped, p, v = loop.fly_steady(
                ints, floats, vectors, self._sensor, self._scorer_arrays, self._groups,
                trapped, flight, steps, episode._starts,
            )  # fmt: skip
            if phase != loop.SHORT:
                break
            for i in changed.tolist():  # objects due, short of numbers: take them, fly on
                sampler._take_ahead(i)
        # what the Python objects keep, as the Python loop would have left it
        if sampler._tilted is not None:
            sampler._tilted.push()
        if sampler._split is not None:
            sampler._split.push()
        sampler.draws += int(ints[loop.I_DRAWS])
        sampler.changes += int(ints[loop.I_CHANGES])
        if ints[loop.I_OBSERVED]:  # as the last observation left them
            sampler.drawn = drawn if drawn.size else loop.NO_OBJECTS
            sampler.missed = missed if missed.size else loop.NO_OBJECTS
        self.sensor.heading.direction = vectors[0].copy()
        tracker._segment = int(ints[loop.I_SEGMENT])
        tracker.guard_brakes, tracker.zone_brakes = (
            int(ints[loop.I_GUARD_BRAKES]),
            int(ints[loop.I_ZONE_BRAKES]),
        )
        tracker.last_careful = bool(ints[loop.I_LAST_CAREFUL])
        self.controller.on_way_out = tracker.last_careful
        pilot.stats.escape_steps = int(ints[loop.I_ESCAPE_STEPS])
        pilot._need_plan = bool(ints[loop.I_NEED_PLAN])
        scorer._trapped_ids = trapped
        scorer.inside_substeps = int(ints[loop.I_INSIDE])
        if ints[loop.I_FIRST_CAUSE] >= 0 and scorer.first_intrusion_cause is None:
            scorer.first_intrusion_cause = scoring.INTRUSION_CAUSES[int(ints[loop.I_FIRST_CAUSE])]
        scorer.deepest_intrusion_m = float(floats[loop.F_DEEPEST])
        scorer.min_zone_margin_m = float(floats[loop.F_MARGIN])
        episode.step_index = int(ints[loop.I_STEP])
        episode.path_length_m = float(floats[loop.F_PATH])
        episode.end_time_s = float(floats[loop.F_END_TIME])
        rest = float(floats[loop.F_REST_SINCE])
        episode.rest_since_s = None if math.isnan(rest) else rest
        if ints[loop.I_OUTCOME] == loop.GOAL:
            episode.outcome = "goal"
        elif ints[loop.I_OUTCOME] == loop.NO_PROGRESS:
            episode.outcome, episode.stuck_cause = "stuck", "no_progress"
        if p.size:  # a step was begun: its start, as Episode.perceive keeps it
            t0 = (int(ints[loop.I_STEP]) - (phase == ENDED)) * float(floats[loop.F_DT])
            episode.state = DroneState(t0, p, v)
            episode._at_rest = float(v @ v) < self._floats[loop.F_REST2]
            episode._saw_nothing = bool(ints[loop.I_SAW_NOTHING])
            if ints[loop.I_OBSERVED]:
                episode.update = BeliefUpdate.nothing()
        if phase == TOUCHED:
            return Handover(TOUCHED, accel_mps2=accel, record=physics.contact_record(touched))
        if phase == COMMANDED:
            return Handover(COMMANDED, accel_mps2=accel)
        if phase == OBSERVED:
            return Handover(OBSERVED, changed=changed)
        return FROM_START if phase == START else Handover(phase)


def run_episode(
    scenario: Scenario,
    agent: Agent,
    *,
    n_objects: int,
    seed: int,
    trace: Trace | None = None,
    world: World | None = None,
    on_plan: Callable[[float, Plan | None, np.ndarray], None] | None = None,
    planner: Planner | None = None,
    controller: Controller | None = None,
    tilt: Tilt | None = None,
    split: Split | None = None,
    compiled: bool = True,
) -> EpisodeResult:
    """Fly one mission and score it against the ground truth.

    The loop, one control step at a time: perceive (``Episode.perceive``: observe, update the
    belief), decide (``Autopilot.act``: replan if needed, one acceleration from the
    controller), step the physics and score every sub-step (``Episode.step``); until the goal,
    a collision, the time limit, or a drone at rest that can see nothing new.

    Args:
        scenario: every world, drone, perception, planner and scoring parameter.
        agent: the perception model and label policy; its name keys its random streams.
        n_objects: N, the number of objects (equal parts id / ood / bg).
        seed: the episode seed; the world depends only on (scenario, N, seed).
        trace: if given, filled with the per-control-step record.
        world: a prepared world to fly instead of the generated one (tests, hand-built maps).
        on_plan: called after every planning call with (time s, the plan or None, the believed
            inflated radius per object = clearance + radius in metres, NaN where ignored).
        planner: a planner of your own (``navsim.stages.Planner``; default: the voxel A*).
        controller: a controller of your own (``navsim.stages.Controller``; default: the
            guarded tracker).
        tilt: draw the perception from this proposal (``navsim.perception.proposal``); its
            ``log_weight`` is the episode's log likelihood ratio afterwards.
        split: take this splitting flight's labels (``navsim.perception.split``): its
            ``log_weight`` and log are filled in.
        compiled: fly the steady steps in one compiled call where the stages allow
            (``navsim.loop``; the same record); False: every step in Python.

    Returns:
        The episode record; identical for identical inputs.

    Raises:
        TypeError: an argument of the wrong type; ValueError: ``n_objects`` or ``seed`` < 0
            (the message names the argument; raised before any work, by ``Episode``).
    """
    for name, value, what in (
        ("planner", planner, "plan"),
        ("controller", controller, "command"),
        ("on_plan", on_plan, "__call__"),
    ):
        if value is not None and not callable(getattr(value, what, None)):
            needs = "callable" if what == "__call__" else f"a {name} (with a {what} method)"
            raise TypeError(f"{name} must be None or {needs}, got {type(value).__name__}")
    episode = Episode(
        scenario, agent, n_objects=n_objects, seed=seed, trace=trace, world=world, tilt=tilt,
        split=split,
    )  # fmt: skip
    pilot = Autopilot(episode, planner=planner, controller=controller, on_plan=on_plan)
    return fly(episode, pilot, compiled=compiled)


def fly(episode: Episode, pilot: Autopilot, *, compiled: bool = True) -> EpisodeResult:
    """Fly ``episode`` with ``pilot`` to its end and return its record (``run_episode``'s loop).

    With ``compiled``, the steady steps run in one compiled call where the stages allow it
    (``SteadyLoop``); the record is the same either way.
    """
    steady = SteadyLoop.of(episode, pilot) if compiled else None
    handover = None  # where the compiled loop left the step under way
    while not episode.done:
        if handover is None:
            handover = steady.fly() if steady is not None else FROM_START
        if handover.phase == ENDED:
            break
        accel, record = handover.accel_mps2, handover.record
        if accel is None:  # the step from its start, or from the labels it observed
            episode.perceive(observed=handover.changed if handover.phase == OBSERVED else None)
            if not pilot.decide():
                episode.hold_to_limit()
                break
            if steady is not None and steady.can_command():
                handover = steady.fly(commanding=True)  # this step's command, and on
                continue
            accel = pilot.command()
        episode.step(accel, plan_index=pilot.plan_index, record=record)
        pilot.after_step()
        handover = None
    return episode.result(pilot.finish())


def _crosses(chain_m: np.ndarray, centres_m: np.ndarray, radii_m: np.ndarray) -> bool:
    """True when a segment of the chain goes deeper into one of the spheres than it starts."""
    chain = np.ascontiguousarray(chain_m, dtype=np.float64)
    centres = np.ascontiguousarray(centres_m, dtype=np.float64).reshape(-1, 3)
    return bool(_chain_crosses(chain, centres, np.ascontiguousarray(radii_m, dtype=np.float64)))


@numba.njit(cache=True)
def _chain_crosses(chain, centres, radii):
    for k in range(chain.shape[0] - 1):
        if segment_deepening(chain[k], chain[k + 1], centres, radii) < 0.0:
            return True
    return False


def _trace_step(t, position, velocity, accel, sensor: Sensor, plan: int) -> dict:
    return {
        "t": round(t, 9),
        "p": position.tolist(),
        "v": velocity.tolist(),
        "a": accel.tolist(),
        "labels": sensor.labels.tolist(),
        "plan": plan,
        "drawn": _listed(sensor, "drawn"),
        "missed": _listed(sensor, "missed"),
    }


def _listed(sensor: Sensor, name: str) -> list[int]:
    """The sensor's index array ``name`` as a list, [] for a sensor without one."""
    values = getattr(sensor, name, None)
    return [] if values is None else values.tolist()


def _trace_plan(t: float, plan: Plan | None) -> dict:
    if plan is None:
        return {"t": t, "waypoints": None}
    return {
        "t": t,
        "waypoints": plan.waypoints_m.tolist(),
        "escape_segments": plan.escape_segments,
        "reaches_goal": plan.reaches_goal,
        "fine": plan.guard_zones,
    }
