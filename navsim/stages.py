"""The stages of the closed loop as seams: small interfaces, and navsim's own component for each.

    Sensor      what is observed this step (range, field of view, occlusion, detection)
    Belief      labels -> what the planner and the controller believe: occupancy, bodies, zones
    Planner     plan(belief, position, goal) -> Plan | None
    Controller  command(state, plan) -> acceleration
    Scorer      the ground truth's account of every sub-step (``navsim.scoring``)

``navsim.episode.Episode`` owns the world, the physics, the sensor, the belief and the scorer;
``navsim.episode.Autopilot`` owns a planner and a controller and decides when to replan. A
user's planner or controller only has to meet the Protocol below (``run_episode(...,
planner=..., controller=...)``); the defaults are the components every record so far comes
from, and give identical records.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numba
import numpy as np

from navsim.agents import Agent
from navsim.config import Scenario
from navsim.dynamics import CONTACT_MARGIN_M, PathTracker
from navsim.perception.model import episode_matrix
from navsim.perception.proposal import Tilt
from navsim.perception.sampler import UNSEEN, LabelSampler
from navsim.perception.sight import Heading
from navsim.perception.split import Split
from navsim.planner.grid import Occupancy, VoxelGrid, sphere_radii
from navsim.planner.plan import Plan, plan_path
from navsim.scoring import OBSTACLE, TRAVERSABLE
from navsim.scoring import UNSEEN as BELIEF_UNSEEN
from navsim.seeding import episode_rng
from navsim.world import World


@dataclass(frozen=True)
class DroneState:
    """Where the drone is at the start of a control step (s, m, m/s)."""

    t_s: float
    position_m: np.ndarray
    velocity_mps: np.ndarray


@dataclass(frozen=True)
class BeliefUpdate:
    """What a perception step changed.

    Attributes:
        indices: the objects whose label changed.
        codes: per changed object, what is believed of it now (``navsim.scoring`` UNSEEN,
            TRAVERSABLE or OBSTACLE).
        zones_m: per changed object, the believed standoff from its surface to the drone's
            centre; NaN where traversable or unseen.
        occupancy_changed: a cell turned free or blocked (the paper's replanning trigger).
        new_obstacles: objects believed an obstacle now that were not before.
    """

    indices: np.ndarray
    codes: np.ndarray
    zones_m: np.ndarray
    occupancy_changed: bool
    new_obstacles: np.ndarray

    @classmethod
    def nothing(cls) -> BeliefUpdate:
        """The update of a step at which no label changed (one shared, read-only instance)."""
        return _NOTHING


def _read_only(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


_NOTHING = BeliefUpdate(
    _read_only(np.empty(0, dtype=np.int64)),
    _read_only(np.empty(0, dtype=np.int64)),
    _read_only(np.empty(0)),
    False,
    _read_only(np.empty(0, dtype=np.int64)),
)


@runtime_checkable
class Sensor(Protocol):
    """What the drone observes: one label per object (-1: never observed).

    A sensor may also count its draws (``draws``: the record's ``labels_drawn``) and name the
    objects drawn and missed at the last observation (``drawn``, ``missed``: the trace's); one
    without them records 0 and nothing.
    """

    labels: np.ndarray
    """(N,) the label index held for each object; -1 where it has never been observed."""

    def observe(self, state: DroneState) -> np.ndarray:
        """Observe from ``state``; return the indices of the objects whose label changed."""
        ...


@runtime_checkable
class Belief(Protocol):
    """What the agent believes, built from the labels."""

    def update(self, changed: np.ndarray, labels: np.ndarray) -> BeliefUpdate:
        """Take the new labels of objects ``changed``; say what changed."""
        ...

    def obstacle(self, index: int) -> bool:
        """True when object ``index`` is believed to be an obstacle (not traversable)."""
        ...


@runtime_checkable
class Planner(Protocol):
    """Plans through the belief: a waypoint chain from the drone to the goal, or None."""

    def plan(self, belief: Belief, position_m: np.ndarray, goal_m: np.ndarray) -> Plan | None:
        """A plan from ``position_m`` (the chain's first point) toward ``goal_m``, or None."""
        ...


@runtime_checkable
class Controller(Protocol):
    """Flies a plan (or hovers without one) within the drone's limits."""

    on_way_out: bool
    """Whether the last command flew a way out of a blocked region."""

    def command(self, state: DroneState, plan: Plan | None) -> np.ndarray:
        """The acceleration (m/s^2) to hold over the next control step; None plan: hover."""
        ...

    def path_left_m(self, state: DroneState) -> float:
        """Length of the plan still ahead of the drone (0 when it has run out)."""
        ...

    def path_ahead_m(self, state: DroneState) -> np.ndarray:
        """(K, 3) the drone's position, then the plan's waypoints still ahead."""
        ...


class LabelSensor:
    """navsim's sensor: the confusion-matrix sampler and the heading its view turns with.

    Viewpoint persistence, range, field of view, occlusion and detection are the sampler's
    (``navsim.perception``).

    Args:
        scenario: the scenario (its, or the agent's own, ``[perception]`` section).
        agent: the agent; its name keys the random streams.
        world: the ground truth.
        n_objects: N, for the streams.
        seed: the episode seed.
        tilt: draw from this proposal and fill in its weight (``navsim.perception.proposal``).
        split: take this splitting flight's labels (``navsim.perception.split``).
    """

    def __init__(
        self,
        scenario: Scenario,
        agent: Agent,
        world: World,
        *,
        n_objects: int,
        seed: int,
        tilt: Tilt | None = None,
        split: Split | None = None,
    ) -> None:
        config = scenario.perception if agent.perception is None else agent.perception
        matrix = episode_matrix(agent.model, episode_rng(seed, n_objects, agent.name))
        self.sampler = LabelSampler(
            world, matrix, config, seed=seed, agent=agent.name, model=agent.model, tilt=tilt,
            split=split,
        )  # fmt: skip
        start = np.asarray(scenario.world.start_m, dtype=float)
        goal = np.asarray(scenario.world.goal_m, dtype=float)
        self.heading = Heading(goal - start, config.heading_min_speed_mps)
        self.sampler.follow(np.stack([start, goal]))  # before the first plan: the straight line

    def follow(self, waypoints_m: np.ndarray) -> None:
        """The path the drone now flies (``LabelSampler.follow``)."""
        self.sampler.follow(waypoints_m)

    @property
    def labels(self) -> np.ndarray:
        """(N,) label per object, -1 unseen."""
        return self.sampler.labels

    @property
    def draws(self) -> int:
        """Labels drawn so far (detected objects with a draw due)."""
        return self.sampler.draws

    @property
    def drawn(self) -> np.ndarray:
        """The objects whose label was drawn at the last observation."""
        return self.sampler.drawn

    @property
    def missed(self) -> np.ndarray:
        """The objects with a draw due at the last observation that were not detected."""
        return self.sampler.missed

    def observe(self, state: DroneState) -> np.ndarray:
        """Turn the heading with the velocity, then perceive from the position."""
        return self.sampler.perceive(state.position_m, self.heading.update(state.velocity_mps))


class VoxelBelief:
    """navsim's belief: the labels' policy turned into voxel occupancy, bodies and zones.

    A label with a clearance makes its object an obstacle: it blocks voxels (clearance +
    radius + margin, ``navsim.planner.grid``), has a body the planner and the controller keep
    out of, and a believed zone. Clearances are measured like the true zones (to the drone's
    centre, or its surface under ``scoring.zone_to = "surface"``).

    Attributes:
        occupancy: the voxel occupancy the planner plans on.
        centres_m: (N, 3) object centres.
        guard_m: (N,) the body the controller's guard keeps a stopping distance from (radius +
            drone radius + ``CONTACT_MARGIN_M``); NaN where not an obstacle.
        zone_m: (N,) believed zone radius about each centre (clearance + radius); NaN where none.
    """

    def __init__(self, scenario: Scenario, agent: Agent, world: World) -> None:
        drone = scenario.drone
        self.grid = VoxelGrid(scenario.world.size_m, scenario.planner.cell_m)
        self.occupancy = Occupancy(self.grid, world.centres_m, world.index)
        self.centres_m = np.ascontiguousarray(world.centres_m, dtype=np.float64).reshape(-1, 3)
        self.radii_m = world.radii_m
        self.body_m = scenario.body_m
        # believed standoff per label, from the surface to the drone's centre (NaN: traversable)
        self.label_zone_m = agent.model.clearance_array + scenario.scoring.centre_offset_m(
            drone.radius_m
        )
        self._contact_m = world.radii_m + drone.radius_m
        self.guard_m = np.full(world.n_objects, np.nan)
        self.zone_m = np.full(world.n_objects, np.nan)
        self.reach_m = 0.0  # at least every believed body and zone radius: what guards look for

    def update(self, changed: np.ndarray, labels: np.ndarray) -> BeliefUpdate:
        """Give objects ``changed`` their new labels (``labels`` holds every object's)."""
        if not changed.size:
            return BeliefUpdate.nothing()
        changed = np.ascontiguousarray(changed, dtype=np.int64)
        held = np.asarray(labels, dtype=np.int64)
        zone, blocking, body, newly, codes, reach = _take_labels(
            changed, held, self.label_zone_m, self.radii_m, self._contact_m, self.guard_m,
            self.zone_m, self.body_m, self.grid.margin_m,
        )  # fmt: skip
        flipped = self.occupancy.set(changed, blocking, body)
        self.reach_m = max(self.reach_m, reach)
        return BeliefUpdate(changed, codes, zone, bool(flipped), newly)

    def obstacle(self, index: int) -> bool:
        """True when object ``index`` is believed to be an obstacle."""
        return not np.isnan(self.guard_m[index])


class VoxelPlanner:
    """navsim's planner: ``plan_path`` on a ``VoxelBelief``'s occupancy.

    The voxel A* with its ways out and shortening, under the hard body constraint.
    """

    def __init__(self, scenario: Scenario) -> None:
        planner = scenario.planner
        self.goal_radius_m = scenario.world.goal_radius_m
        self.escape_weight = planner.escape_weight
        self.max_expansions = planner.max_expansions or None
        self.allowance_m = planner.body_allowance_m
        self.fine_cells_m = planner.fine_cells_m

    def plan(self, belief: VoxelBelief, position_m: np.ndarray, goal_m: np.ndarray) -> Plan | None:
        """``plan_path`` from ``position_m`` to ``goal_m``; None where no way exists."""
        return plan_path(
            belief.occupancy, position_m, goal_m, belief.centres_m,
            goal_radius_m=self.goal_radius_m, escape_weight=self.escape_weight,
            max_expansions=self.max_expansions, tracking_allowance_m=self.allowance_m,
            fine_cells_m=self.fine_cells_m,
        )  # fmt: skip


class GuardedTracker:
    """navsim's controller: the carrot tracker (``PathTracker``) and its guards.

    The body and zone guards read a ``VoxelBelief``; without a plan it brakes toward hover.

    Attributes:
        guard_brakes: control steps on which the body guard braked instead of tracking.
    """

    def __init__(self, scenario: Scenario, belief: VoxelBelief) -> None:
        # the guards test only the believed spheres near the drone, through the world's index
        self.tracker = PathTracker(scenario.drone, scenario.planner, belief.occupancy.index)
        self.belief = belief
        self._plan: Plan | None = None
        self.on_way_out = False

    @property
    def guard_brakes(self) -> int:
        """Steps on which the body guard braked instead of tracking."""
        return self.tracker.guard_brakes

    def command(self, state: DroneState, plan: Plan | None) -> np.ndarray:
        """Track ``plan`` (a new one restarts the tracker), or brake toward hover without one."""
        belief = self.belief
        bodies = (belief.centres_m, belief.guard_m)
        if plan is None:
            self.on_way_out = False
            return self.tracker.brake_command(
                state.velocity_mps, state.position_m, bodies, belief.zone_m, belief.reach_m
            )
        self.take(plan)
        zones = belief.zone_m
        if plan.soft_zones.size:
            zones = zones.copy()
            zones[plan.soft_zones] = np.nan  # the way out may cross them: its guard lets it
        accel = self.tracker.command(
            state.position_m, state.velocity_mps, bodies, zones, belief.reach_m
        )
        self.on_way_out = self.tracker.last_careful
        return accel

    def take(self, plan: Plan) -> None:
        """Fly ``plan`` from now on; a plan other than the one flown restarts the tracker."""
        if plan is not self._plan:
            self._plan = plan
            self.tracker.set_path(plan.waypoints_m, careful_segments=plan.escape_segments,
                                  guard_zones=plan.guard_zones)  # fmt: skip

    def path_left_m(self, state: DroneState) -> float:
        """Path length left from the drone's projection to the end of the chain."""
        return self.tracker.remaining_m(state.position_m)

    def path_ahead_m(self, state: DroneState) -> np.ndarray:
        """The drone's position, then the waypoints ahead of its segment."""
        return self.tracker.remaining_chain(state.position_m)


@dataclass(frozen=True)
class Stages:
    """A planner and/or a controller of your own for every episode of a sweep.

    Each factory is called once per episode, in the worker that flies it (a class is a
    factory): ``planner(scenario)`` -> a ``Planner``, ``controller(scenario)`` -> a
    ``Controller``; None keeps navsim's own. Factories travel to worker processes by pickle
    (cloudpickle), so a class defined in a script works too.

    Attributes:
        name: names the combination; it keys the results store with the scenario, so a
            folder never mixes rows of different stages (``key``).
        planner: factory of the planner, or None.
        controller: factory of the controller, or None.
    """

    name: str
    planner: Callable[[Scenario], Planner] | None = None
    controller: Callable[[Scenario], Controller] | None = None

    def key(self, scenario_hash: str) -> str:
        """The store key of the scenario flown with these stages (SHA-256 of both)."""
        text = f"{scenario_hash}|stages:{self.name}"
        return hashlib.sha256(text.encode()).hexdigest()

    def build(self, scenario: Scenario) -> tuple[Planner | None, Controller | None]:
        """One episode's planner and controller (None: navsim's own)."""
        planner = None if self.planner is None else self.planner(scenario)
        controller = None if self.controller is None else self.controller(scenario)
        return planner, controller


@numba.njit(cache=True)
def _take_labels(changed, labels, label_zone, radii, contact, guard, zone_m, body_m, margin):
    """``VoxelBelief.update`` but the occupancy, on the belief's arrays.

    Per changed object: its believed standoff (NaN unless its label keeps a clearance), its
    blocking and body radii for ``Occupancy.set`` (``sphere_radii``), its guard body and zone
    radius (written into ``guard`` and ``zone_m``). Returns (standoffs, blocking radii, body
    radii, objects newly believed obstacles, belief codes, the largest zone or guard radius of
    an obstacle among them or 0).
    """
    n = changed.shape[0]
    zone = np.empty(n)
    blocking = np.empty(n)
    body = np.empty(n)
    codes = np.empty(n, dtype=np.int64)
    newly = np.empty(n, dtype=np.int64)
    n_new = 0
    reach = 0.0
    for k in range(n):
        i = changed[k]
        held = labels[i]
        if held < UNSEEN or held >= label_zone.shape[0]:
            raise IndexError("a label outside the model's label set")
        z = label_zone[held] if held != UNSEEN else np.nan
        zone[k] = z
        r = radii[i]
        blocking[k], body[k] = sphere_radii(z, r, body_m, margin)
        if z == z:
            codes[k] = OBSTACLE
            if guard[i] != guard[i]:
                newly[n_new] = i
                n_new += 1
            guard[i] = contact[i] + CONTACT_MARGIN_M
            zone_m[i] = z + r
            reach = max(reach, zone_m[i], guard[i])
        else:
            codes[k] = TRAVERSABLE if held != UNSEEN else BELIEF_UNSEEN
            guard[i] = np.nan
            zone_m[i] = np.nan
    return zone, blocking, body, newly[:n_new], codes, reach
