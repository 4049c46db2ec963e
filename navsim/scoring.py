"""Scoring against the ground truth: exact sphere distances at every physics sub-step."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numba
import numpy as np

from navsim.dynamics import min_time_to_cover
from navsim.world import World

OUTCOMES = ("goal", "collision", "timeout")
"""Why an episode ended; exactly one per episode."""


@numba.njit(cache=True)
def _score_substeps(positions, centres, radii, zones, classes, out_min, goal, goal_radius):
    """Distances of k sub-step positions to N spheres.

    Updates ``out_min[c]`` (min surface distance to class c) in place. Returns (number of
    sub-steps inside any true zone, deepest intrusion in metres or 0, index of the first
    sub-step within ``goal_radius`` of ``goal`` or -1).
    """
    inside_steps = 0
    deepest = 0.0
    first_goal = -1
    for k in range(positions.shape[0]):
        px, py, pz = positions[k, 0], positions[k, 1], positions[k, 2]
        inside = False
        for i in range(centres.shape[0]):
            dx, dy, dz = px - centres[i, 0], py - centres[i, 1], pz - centres[i, 2]
            surface = math.sqrt(dx * dx + dy * dy + dz * dz) - radii[i]
            c = classes[i]
            if surface < out_min[c]:
                out_min[c] = surface
            z = zones[i]
            if z == z and surface < z:
                inside = True
                if z - surface > deepest:
                    deepest = z - surface
        if inside:
            inside_steps += 1
        gx, gy, gz = px - goal[0], py - goal[1], pz - goal[2]
        if first_goal < 0 and gx * gx + gy * gy + gz * gz <= goal_radius * goal_radius:
            first_goal = k
    return inside_steps, deepest, first_goal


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

    Zones are measured from an object's surface to the drone's centre; the drone is inside a
    zone when that distance is below the zone's standoff (id 3 m, ood 12 m by default).
    """

    def __init__(self, world: World, goal_m: np.ndarray, goal_radius_m: float, substep_s: float):
        self._centres = np.ascontiguousarray(world.centres_m, dtype=np.float64).reshape(-1, 3)
        self._radii = np.ascontiguousarray(world.radii_m, dtype=np.float64)
        self._zones = np.ascontiguousarray(world.zones_m, dtype=np.float64)
        self._classes = np.ascontiguousarray(world.classes, dtype=np.int64)
        self._goal = np.asarray(goal_m, dtype=np.float64)
        self._goal_radius = float(goal_radius_m)
        self._substep_s = substep_s
        self.min_surface_m = np.full(3, np.inf)
        self.inside_substeps = 0
        self.deepest_intrusion_m = 0.0

    def score(self, positions_m: np.ndarray) -> int:
        """Score the sub-step positions in order; return the first sub-step at the goal or -1.

        Sub-steps after the goal is reached are not scored (the episode ends there).
        """
        positions = np.ascontiguousarray(positions_m, dtype=np.float64)
        scratch = self.min_surface_m.copy()
        inside, deepest, at_goal = _score_substeps(
            positions, self._centres, self._radii, self._zones, self._classes,
            scratch, self._goal, self._goal_radius,
        )  # fmt: skip
        if at_goal >= 0 and at_goal + 1 < len(positions):
            return self.score(positions[: at_goal + 1])
        self.min_surface_m = scratch
        self.inside_substeps += inside
        self.deepest_intrusion_m = max(self.deepest_intrusion_m, deepest)
        return at_goal

    def hold(self, position_m: np.ndarray, n_substeps: int) -> None:
        """Score ``n_substeps`` sub-steps spent at rest at ``position_m`` (already scored once)."""
        scratch = self.min_surface_m.copy()
        inside, _, _ = _score_substeps(
            np.asarray(position_m, dtype=np.float64).reshape(1, 3), self._centres, self._radii,
            self._zones, self._classes, scratch, self._goal, self._goal_radius,
        )  # fmt: skip
        self.inside_substeps += inside * n_substeps

    @property
    def time_in_zones_s(self) -> float:
        """Simulated time spent inside any true zone."""
        return self.inside_substeps * self._substep_s


@dataclass
class EpisodeResult:
    """The record of one episode, as stored and printed.

    Distances are metres from the drone's centre to an object's surface (negative: inside the
    sphere); None where the world has no object of that class. Times are seconds.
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
    path_length_m: float
    replans: int
    plan_failures: int
    belief_changes: int
    labels_drawn: int
    min_dist_id_m: float | None
    min_dist_ood_m: float | None
    min_dist_bg_m: float | None
    max_intrusion_m: float
    time_in_zones_s: float
    collision_object: int | None
    collision_class: str | None
    planner_s: float
    wall_s: float

    def to_dict(self) -> dict:
        """JSON-ready dict (floats, ints, bools, strings and None only)."""
        return asdict(self)
