"""Scoring against the ground truth: exact sphere distances at every physics sub-step."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numba
import numpy as np

from navsim.config import DroneConfig
from navsim.dynamics import _stop_distance, braking_clears, min_time_to_cover
from navsim.geometry import segment_deepening
from navsim.spatial import near_point
from navsim.world import World

OUTCOMES = ("goal", "collision", "stuck", "timeout")
"""Why an episode ended; exactly one per episode. ``stuck``: at rest without a path from some
time on, so nothing could change before the limit; ``timeout``: still under way at the limit."""

COLLISION_CAUSES = ("unseen", "missed", "late", "planner")
"""What the agent believed about the object it hit, at the moment of contact:

- ``unseen``: it had never observed the object;
- ``missed``: it believed the object traversable (a label without a clearance);
- ``late``: it believed the object an obstacle, but only since a moment when braking straight
  could no longer stop the drone short of it (the label turned too late to stop);
- ``planner``: it believed the object an obstacle early enough to stop: the planner's or the
  controller's fault, which the hard body constraint and the tracker's guard rule out.
"""

INTRUSION_CAUSES = ("unseen", "misclassified", "late", "trapped", "tracking")
"""Why the drone was inside an object's true zone, judged per object at every sub-step:

- ``unseen``: the object had never been observed;
- ``misclassified``: its held label keeps less than the true zone (traversable included);
- ``late``: the label keeps at least the true zone, but it formed when braking straight could
  no longer keep the drone out of that believed zone (a label that turned too late), and the
  drone has not been able to stop short of the zone since;
- ``trapped``: the label keeps at least the true zone, but the drone was already inside that
  believed zone when the belief formed (at the start or after a label change) and has not left
  it since; or a belief formed around the drone and it has not yet been outside every believed
  zone since (it is crossing other zones on its way out);
- ``tracking``: belief and policy were right and the drone entered anyway (a controller fault).

A sub-step inside several zones counts for each of their causes; the order above is the
precedence that names the cause of the first intrusion when one sub-step enters several.
"""

UNSEEN, TRAVERSABLE, OBSTACLE = 0, 1, 2
"""Belief codes the scorer keeps per object."""

SCORING_SLACK_M = 8.0
"""How far beyond the largest zone the scorer looks each step (a speed choice: results do not
depend on it). Objects farther away are looked at only while a running minimum is still larger,
which a little slack makes rare."""


@numba.njit(cache=True)
def _score_substeps(
    positions, centres, radii, zones, classes, out_min, goal, goal_radius,
    belief, believed_zone, trapped, late, run, cause_steps, among,
):  # fmt: skip
    """Score k sub-step positions in order against the spheres ``among``, up to the goal.

    The goal sub-step is scored too. Updates in place ``out_min[c]`` (min surface distance to
    class c), ``trapped`` (cleared where the drone is outside the believed zone), ``run[0]``
    (1 while the drone has not been outside every believed zone since one formed around it,
    cleared at the first sub-step outside all; ``among`` holds every object whose believed
    zone can hold the drone) and ``cause_steps`` (sub-steps inside a true zone with each cause
    of ``INTRUSION_CAUSES``). Returns (sub-steps inside any true zone,
    deepest intrusion in metres or 0, index of the first sub-step within ``goal_radius`` of
    ``goal`` or -1, index of the first sub-step inside a zone or -1, its cause or -1, the
    smallest surface distance minus zone over zoned objects or inf).
    """
    inside_steps = 0
    deepest = 0.0
    first_goal = -1
    first_inside = -1
    first_cause = -1
    margin = np.inf
    for k in range(positions.shape[0]):
        px, py, pz = positions[k, 0], positions[k, 1], positions[k, 2]
        mask = 0
        in_belief = False
        for n in range(among.shape[0]):
            i = among[n]
            dx, dy, dz = px - centres[i, 0], py - centres[i, 1], pz - centres[i, 2]
            surface = math.sqrt(dx * dx + dy * dy + dz * dz) - radii[i]
            c = classes[i]
            if surface < out_min[c]:
                out_min[c] = surface
            if belief[i] == OBSTACLE and surface < believed_zone[i]:
                in_belief = True
            elif trapped[i]:
                trapped[i] = False
            z = zones[i]
            if not z == z:
                continue
            if surface - z < margin:
                margin = surface - z
            if surface < z:
                if z - surface > deepest:
                    deepest = z - surface
                if belief[i] == UNSEEN:
                    mask |= 1
                elif belief[i] == TRAVERSABLE or believed_zone[i] < z:
                    mask |= 2
                elif trapped[i] or run[0]:
                    mask |= 8
                elif late[i]:
                    mask |= 4
                else:
                    mask |= 16
        if not in_belief:
            run[0] = 0
        if mask:
            inside_steps += 1
            for cause in range(cause_steps.shape[0]):
                if mask & (1 << cause):
                    cause_steps[cause] += 1
            if first_inside < 0:
                first_inside = k
                first_cause = 0
                while not mask & (1 << first_cause):
                    first_cause += 1
        gx, gy, gz = px - goal[0], py - goal[1], pz - goal[2]
        if gx * gx + gy * gy + gz * gz <= goal_radius * goal_radius:
            first_goal = k
            break
    return inside_steps, deepest, first_goal, first_inside, first_cause, margin


@numba.njit(cache=True)
def _score_near(
    positions, centres, radii, zones, classes, out_min, goal, goal_radius, belief,
    believed_zone, trapped, late, run, cause_steps, index, max_radius, bound, trapped_ids,
    ids_id, ids_ood, ids_bg, zoned, zone_max, running_margin,
):  # fmt: skip
    """``_score_substeps`` over the objects that can matter (see ``GroundTruthScorer``).

    Scores the objects whose centres lie within spread + ``max_radius`` + ``bound`` of the
    first position, and the trapped ones; then, for each running minimum that an object
    farther away could still lower (a class minimum above ``bound``, the zone margin above
    ``bound`` - ``zone_max``), every object it ranges over. Returns what ``_score_substeps``
    returns, the margin over all those objects.
    """
    starts, order, dims, cell, indexed = index
    reach = _spread(positions) + max_radius + bound
    near = near_point(starts, order, dims, cell, indexed, positions[0], reach)
    # a trapped object is scored wherever it is; one also in ``near`` is scored twice, which
    # changes nothing (minima, the cause mask and the trapped flag are idempotent)
    among = np.concatenate((near, trapped_ids)) if trapped_ids.size else near
    inside, deepest, at_goal, first, cause, margin = _score_substeps(
        positions, centres, radii, zones, classes, out_min, goal, goal_radius, belief,
        believed_zone, trapped, late, run, cause_steps, among,
    )  # fmt: skip
    margin_now = min(running_margin, margin)
    groups = (ids_id, ids_ood, ids_bg)
    for c in range(3):
        if out_min[c] > bound and groups[c].size:
            margin = min(margin, _minima(positions, centres, radii, zones, classes, groups[c],
                                         out_min, goal, goal_radius))  # fmt: skip
    if margin_now > bound - zone_max and zoned.size:
        margin = min(margin, _minima(positions, centres, radii, zones, classes, zoned, out_min,
                                     goal, goal_radius))  # fmt: skip
    return inside, deepest, at_goal, first, cause, margin


@numba.njit(cache=True)
def _minima(positions, centres, radii, zones, classes, among, out_min, goal, goal_radius):
    """The per-class minimum surface distances and the smallest zone margin only.

    Over the spheres ``among`` and the same sub-steps ``_score_substeps`` scores (up to the
    first within the goal radius); updates ``out_min`` and returns the margin (inf for none).
    """
    margin = np.inf
    for k in range(positions.shape[0]):
        px, py, pz = positions[k, 0], positions[k, 1], positions[k, 2]
        for n in range(among.shape[0]):
            i = among[n]
            dx, dy, dz = px - centres[i, 0], py - centres[i, 1], pz - centres[i, 2]
            surface = math.sqrt(dx * dx + dy * dy + dz * dz) - radii[i]
            c = classes[i]
            if surface < out_min[c]:
                out_min[c] = surface
            z = zones[i]
            if z == z and surface - z < margin:
                margin = surface - z
        gx, gy, gz = px - goal[0], py - goal[1], pz - goal[2]
        if gx * gx + gy * gy + gz * gz <= goal_radius * goal_radius:
            break
    return margin


@numba.njit(cache=True)
def _spread(positions):
    """The largest distance of a sub-step position from the first (metres)."""
    spread = 0.0
    for k in range(1, positions.shape[0]):
        dx = positions[k, 0] - positions[0, 0]
        dy = positions[k, 1] - positions[0, 1]
        dz = positions[k, 2] - positions[0, 2]
        spread = max(spread, math.sqrt(dx * dx + dy * dy + dz * dz))
    return spread


@numba.njit(cache=True)
def polyline_length(start, points):
    """Length in metres of start -> points[0] -> ... -> points[-1]."""
    total = 0.0
    px, py, pz = start[0], start[1], start[2]
    for k in range(points.shape[0]):
        dx, dy, dz = points[k, 0] - px, points[k, 1] - py, points[k, 2] - pz
        total += math.sqrt(dx * dx + dy * dy + dz * dz)
        px, py, pz = points[k, 0], points[k, 1], points[k, 2]
    return total


def path_length_to_ball(waypoints_m: np.ndarray, centre_m: np.ndarray, radius_m: float) -> float:
    """Arc length in metres along a waypoint chain until it first comes within a ball.

    Walks the chain from its first point and returns the distance travelled to the first
    point at distance <= ``radius_m`` from ``centre_m`` (0 if the chain starts inside), found
    exactly per segment as the smaller root of |a + t (b - a) - centre|^2 = radius^2.

    Returns:
        The arc length, or NaN if the chain never comes within the ball.
    """
    points = np.asarray(waypoints_m, dtype=float).reshape(-1, 3)
    centre = np.asarray(centre_m, dtype=float)
    travelled = 0.0
    for k in range(len(points)):
        offset = points[k] - centre
        if offset @ offset <= radius_m * radius_m:
            return travelled
        if k + 1 == len(points):
            break
        step = points[k + 1] - points[k]
        length2 = float(step @ step)
        if length2 > 0.0:
            half_b = float(offset @ step)
            disc = half_b * half_b - length2 * (float(offset @ offset) - radius_m * radius_m)
            if disc >= 0.0:
                t = (-half_b - math.sqrt(disc)) / length2
                if 0.0 <= t <= 1.0:
                    return travelled + t * math.sqrt(length2)
        travelled += math.sqrt(length2)
    return math.nan


def min_completion_time_s(
    waypoints_m: np.ndarray,
    goal_m: np.ndarray,
    goal_radius_m: float,
    *,
    max_accel_mps2: float,
    max_speed_mps: float,
) -> float:
    """T* of SCT: the fastest completion a double integrator could fly along a chain.

    A mission completes at the first instant the drone's centre is within ``goal_radius_m``
    of the goal, moving or not. Along the chain (the ground-truth shortest path, from the
    start to the goal point) that instant comes after the arc length s of
    ``path_length_to_ball``. When the chain's last segment starts outside the goal ball,
    that segment points straight at the goal, so s = L - goal_radius exactly (L the chain's
    length); a chain that comes within the radius earlier gives a smaller s, never a larger
    one (the rest of the chain is at least the straight line from the ball's surface to its
    centre). From rest, under |a| <= max_accel and |v| <= max_speed, covering s takes at least
    the bang-coast time of ``navsim.dynamics.min_time_to_cover``: full acceleration to the
    speed limit, then cruise, no braking (nothing needs to stop at the goal):

        T* = sqrt(2 s / a)                    if s <= v^2 / (2 a)
        T* = v / a + (s - v^2 / (2 a)) / v    otherwise.

    The turns of the chain are ignored (they can only slow a real flight), so T* is a lower
    bound on the completion time of any flight along that chain.

    Returns:
        T* in seconds; NaN for a chain that never reaches the goal ball.
    """
    reach = path_length_to_ball(waypoints_m, goal_m, goal_radius_m)
    if math.isnan(reach):
        return math.nan
    return min_time_to_cover(reach, max_accel_mps2, max_speed_mps)


class GroundTruthScorer:
    """Accumulates the safety record of one episode, sub-step by sub-step.

    Zones are the world's (``World.zones_m``: from an object's surface to the drone's centre);
    the drone is inside a zone when that distance is below the zone's standoff. The scorer also
    keeps what the agent believes of every object (``believe``), to name the cause of every
    sub-step spent inside a true zone (``INTRUSION_CAUSES``).

    Each call scores only the objects that can matter, found with the world's spatial index,
    and the result is the one scoring all N would give. With p0 the first sub-step position of
    the call, s the largest distance of its other sub-steps from p0 (measured, not assumed),
    r the largest object radius and Z the largest zone, true or believed so far, plus
    ``SCORING_SLACK_M``, every object whose centre lies within s + r + Z of p0 is scored at every
    sub-step, and so is every object marked trapped. Any other object is more than Z from the
    drone's centre at every sub-step (surface to centre): outside every true and believed zone,
    so it adds no intrusion, cause or trap. It could only lower a running minimum (the surface
    distance to its class, or the zone margin) that is still above Z (above Z minus the largest
    true zone for the margin); where one is, the objects it ranges over are all scored as well,
    so the minima stay exact too.
    """

    def __init__(
        self,
        world: World,
        goal_m: np.ndarray,
        goal_radius_m: float,
        substep_s: float,
        drone: DroneConfig | None = None,
        gain: float = 1.0,
    ):
        self._centres = np.ascontiguousarray(world.centres_m, dtype=np.float64).reshape(-1, 3)
        self._radii = np.ascontiguousarray(world.radii_m, dtype=np.float64)
        self._zones = np.ascontiguousarray(world.zones_m, dtype=np.float64)
        self._classes = np.ascontiguousarray(world.classes, dtype=np.int64)
        self._goal = np.asarray(goal_m, dtype=np.float64)
        self._goal_radius = float(goal_radius_m)
        self._substep_s = substep_s
        n = len(self._radii)
        self._index = world.index
        zoned = ~np.isnan(self._zones)
        self._zone_max = float(self._zones[zoned].max()) if zoned.any() else 0.0
        self._believed_max = 0.0
        self._of_class = [np.flatnonzero(self._classes == c) for c in range(3)]
        self._zoned = np.flatnonzero(zoned)
        self._belief = np.zeros(n, dtype=np.int64)
        self._believed_zone = np.full(n, np.nan)
        self._trapped = np.zeros(n, dtype=np.bool_)
        self._trapped_ids = np.empty(0, dtype=np.int64)
        self._run = np.zeros(1, dtype=np.int64)  # not yet out of the zones that trapped it
        self._late = np.zeros(n, dtype=np.bool_)
        self._late_ids = np.empty(0, dtype=np.int64)
        self._drone = drone
        self._gain = gain
        self._cause_steps = np.zeros(len(INTRUSION_CAUSES), dtype=np.int64)
        self.min_surface_m = np.full(3, np.inf)
        self.min_zone_margin_m = np.inf
        self.inside_substeps = 0
        self.deepest_intrusion_m = 0.0
        self.first_intrusion_cause: str | None = None

    def believe(
        self,
        indices: np.ndarray,
        codes: np.ndarray,
        believed_zone_m: np.ndarray,
        position_m: np.ndarray,
        velocity_mps: np.ndarray | None = None,
    ) -> None:
        """Record new beliefs about objects ``indices``, formed with the drone at ``position_m``.

        Args:
            indices: the objects whose belief changed.
            codes: UNSEEN, TRAVERSABLE or OBSTACLE each.
            believed_zone_m: the believed standoff from the surface to the drone's centre, NaN
                where there is none.
            position_m: where the drone is as the beliefs form: an obstacle whose believed
                zone holds it is marked trapped until the drone leaves that zone.
            velocity_mps: how it moves then (with the scorer's ``drone``): an obstacle whose
                believed zone its braking ray enters is marked late (see ``review``).
        """
        indices = np.ascontiguousarray(indices, dtype=np.int64)
        zones = np.ascontiguousarray(believed_zone_m, dtype=np.float64)
        late = velocity_mps is not None and self._drone is not None
        drone = self._drone
        top = _believe(
            indices, np.ascontiguousarray(codes, dtype=np.int64), zones,
            np.asarray(position_m, dtype=np.float64),
            np.asarray(velocity_mps if late else _STILL, dtype=np.float64), self._centres,
            self._radii, self._belief, self._believed_zone, self._trapped, self._late,
            self._run, late, drone.max_accel_mps2 if late else 0.0, self._gain,
            drone.dt_s if late else 0.0,
        )  # fmt: skip
        self._believed_max = max(self._believed_max, top)
        self._trapped_ids = flagged_ids(self._trapped, self._trapped_ids, indices)
        self._late_ids = flagged_ids(self._late, self._late_ids, indices)

    def review(self, position_m: np.ndarray, velocity_mps: np.ndarray) -> None:
        """At a control step's start: end late beliefs the drone has recovered from.

        A late belief ends once the drone, outside its zone, can stop short of it again.
        """
        flagged = self._late_ids
        if not flagged.size or self._drone is None:
            return
        radii = self._radii[flagged] + self._believed_zone[flagged]
        outside = np.linalg.norm(self._centres[flagged] - position_m, axis=1) >= radii
        clear = braking_clears(
            position_m, velocity_mps, self._centres[flagged], radii, self._drone, self._gain
        )
        self._late[flagged[outside & clear]] = False
        self._late_ids = flagged[self._late[flagged]]

    def score(self, positions_m: np.ndarray) -> int:
        """Score the sub-step positions in order; return the first sub-step at the goal or -1.

        Sub-steps after the goal is reached are not scored (the episode ends there).
        """
        positions = np.ascontiguousarray(positions_m, dtype=np.float64).reshape(-1, 3)
        if not len(positions):
            return -1
        inside, deepest, at_goal, first, cause, margin = self._score(
            positions, self._run, self.min_surface_m, self._trapped, self._cause_steps
        )
        if self._trapped_ids.size:
            self._trapped_ids = self._trapped_ids[self._trapped[self._trapped_ids]]
        if first >= 0 and self.first_intrusion_cause is None:
            self.first_intrusion_cause = INTRUSION_CAUSES[cause]
        self.inside_substeps += inside
        self.deepest_intrusion_m = max(self.deepest_intrusion_m, deepest)
        self.min_zone_margin_m = min(self.min_zone_margin_m, margin)
        return at_goal

    def hold(self, position_m: np.ndarray, n_substeps: int) -> None:
        """Score ``n_substeps`` sub-steps spent at rest at ``position_m`` (already scored once).

        At rest nothing changes: each sub-step has the causes of the position's last scoring.
        """
        position = np.asarray(position_m, dtype=np.float64).reshape(1, 3)
        causes = np.zeros_like(self._cause_steps)
        inside = self._score(
            position, self._run.copy(), self.min_surface_m.copy(), self._trapped.copy(), causes
        )[0]
        self.inside_substeps += inside * n_substeps
        self._cause_steps += causes * n_substeps

    def _score(self, positions, run, out_min, trapped, cause_steps):
        """``_score_near`` on this scorer's state (into out_min, trapped and cause_steps)."""
        return _score_near(
            positions, self._centres, self._radii, self._zones, self._classes, out_min,
            self._goal, self._goal_radius, self._belief, self._believed_zone, trapped,
            self._late, run, cause_steps, self._index.arrays, self._index.max_radius_m,
            max(self._zone_max, self._believed_max) + SCORING_SLACK_M, self._trapped_ids,
            self._of_class[0], self._of_class[1], self._of_class[2], self._zoned,
            self._zone_max, self.min_zone_margin_m,
        )  # fmt: skip

    @property
    def time_in_zones_s(self) -> float:
        """Simulated time spent inside any true zone."""
        return self.inside_substeps * self._substep_s

    def time_by_cause_s(self) -> dict[str, float]:
        """Simulated time inside true zones per cause (a sub-step may count for several)."""
        return {
            cause: round(int(n) * self._substep_s, 9)
            for cause, n in zip(INTRUSION_CAUSES, self._cause_steps)
        }


def flagged_ids(flags: np.ndarray, held: np.ndarray, changed: np.ndarray) -> np.ndarray:
    """Ascending indices among ``held`` and ``changed`` whose flag is set."""
    return _flagged_ids(flags, np.ascontiguousarray(held, dtype=np.int64),
                        np.ascontiguousarray(changed, dtype=np.int64))  # fmt: skip


@numba.njit(cache=True)
def _flagged_ids(flags, held, changed):
    new = changed[flags[changed]]
    if new.size:
        held = np.unique(np.concatenate((held, new)))
    return held[flags[held]] if held.size else held.copy()


_STILL = np.zeros(3)


@numba.njit(cache=True)
def _believe(indices, codes, zones, position, velocity, centres, radii, belief, believed_zone,
             trapped, late, run, with_late, max_accel, gain, dt):  # fmt: skip
    """``GroundTruthScorer.believe`` on the scorer's arrays; returns the largest zone given.

    (-inf when every zone given is NaN.) Per object: its belief code and zone; trapped when
    an obstacle's believed zone holds the drone; with ``with_late``, late when the braking
    ray from (position, velocity) goes deeper into an untrapped obstacle's believed zone.
    """
    top = -np.inf
    for k in range(indices.shape[0]):
        i = indices[k]
        belief[i] = codes[k]
        believed_zone[i] = zones[k]
        if zones[k] == zones[k] and zones[k] > top:
            top = zones[k]
    any_trapped = False
    for k in range(indices.shape[0]):
        i = indices[k]
        d0 = centres[i, 0] - position[0]
        d1 = centres[i, 1] - position[1]
        d2 = centres[i, 2] - position[2]
        surface = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) - radii[i]
        trapped[i] = codes[k] == OBSTACLE and surface < zones[k]
        any_trapped = any_trapped or trapped[i]
    if any_trapped:
        run[0] = 1
    for k in range(indices.shape[0]):
        late[indices[k]] = False
    if not with_late:
        return top
    speed = math.sqrt(velocity[0] * velocity[0] + velocity[1] * velocity[1]
                      + velocity[2] * velocity[2])  # fmt: skip
    end = position
    if speed != 0:
        end = position + velocity * (_stop_distance(speed, max_accel, gain, dt) / speed)
    for k in range(indices.shape[0]):
        i = indices[k]
        if codes[k] == OBSTACLE and not trapped[i]:
            reach = radii[i : i + 1] + believed_zone[i : i + 1]
            late[i] = not segment_deepening(position, end, centres[i : i + 1], reach) >= 0.0
    return top


@dataclass
class EpisodeResult:
    """The record of one episode, as stored and printed.

    Distances are metres from the drone's centre to an object's surface (negative: inside the
    sphere); None where the world has no object of that class. Times are seconds.
    ``outcome`` is one of ``OUTCOMES``; ``collision_cause`` one of ``COLLISION_CAUSES`` (None
    without a collision); ``intrusion_cause`` the cause of the first sub-step inside a true
    zone (``INTRUSION_CAUSES``, None without one), and ``time_in_zones_<cause>_s`` the time
    inside per cause. ``min_zone_margin_m`` is the smallest surface distance minus the true
    zone over the episode and every id/ood object (negative: the deepest intrusion).
    ``stuck_since_s`` is when the drone came to rest without a path for good;
    ``escape_time_s`` the flight time spent on ways out of blocked regions; ``guard_brakes``
    the control steps on which the tracker's body guard braked instead of tracking;
    ``no_way_out`` the planning calls from a blocked cell that found no way out keeping the
    body constraint. ``stuck_cause`` says why a drone ended stuck (``no_path``: at rest
    without a plan, seeing nothing new; ``no_progress``: it stayed put while trying), and
    ``stuck_proven`` whether the belief it ended with is proven to hold no path from where
    it is. ``truth_feasible`` says whether the ground truth admits a path keeping
    ``scoring.feasibility_margin_m`` outside every true zone: True with a witness path (its
    length ``truth_path_m``, its smallest distance to a true zone ``truth_margin_m`` and SCT's
    reference time along it ``truth_min_time_s``), False with a proof that none does, None
    when undecided.
    """

    agent: str
    model: str
    n_objects: int
    seed: int
    outcome: str
    completed: bool
    unsafe: bool
    collided: bool
    intruded: bool
    safe_mission: bool
    time_s: float
    completion_time_s: float | None
    stuck_since_s: float | None
    stuck_cause: str | None
    stuck_proven: bool | None
    path_length_m: float
    replans: int
    plan_failures: int
    no_way_out: int
    escape_time_s: float
    guard_brakes: int
    belief_changes: int
    labels_drawn: int
    min_dist_id_m: float | None
    min_dist_ood_m: float | None
    min_dist_bg_m: float | None
    min_zone_margin_m: float | None
    max_intrusion_m: float
    time_in_zones_s: float
    time_in_zones_unseen_s: float
    time_in_zones_misclassified_s: float
    time_in_zones_late_s: float
    time_in_zones_trapped_s: float
    time_in_zones_tracking_s: float
    intrusion_cause: str | None
    collision_object: int | None
    collision_class: str | None
    collision_cause: str | None
    truth_feasible: bool | None
    truth_path_m: float | None
    truth_margin_m: float | None
    truth_min_time_s: float | None
    planner_s: float
    wall_s: float

    def to_dict(self) -> dict:
        """JSON-ready dict (floats, ints, bools, strings and None only)."""
        return asdict(self)
