"""Double-integrator limits and the path-tracking controller.

The controller commands one acceleration per control step. It steers toward a carrot point a
fixed distance ahead along the path, at a speed that lets it brake to the goal and slow for
corners, and removes a fraction of the velocity error per step. The command is clipped to
|a| <= max_accel; because the commanded velocity never exceeds max_speed and the step moves the
velocity only part of the way toward it, |v| <= max_speed holds after every step, and, since v is
linear in time within a step, at every physics sub-step in between.

The body guard. Given the believed obstacles (spheres of radius object radius + drone radius +
``CONTACT_MARGIN_M``), the tracker keeps this invariant at the start of every control step:
braking straight at full deceleration from the current state goes deeper into no believed
body. A tracking command is used only when, after its step, braking would still keep it (the
step's chord and the braking ray are checked exactly); otherwise the drone brakes, which keeps
it by construction. Only a belief change (an obstacle newly believed inside the braking ray)
can break the invariant; the drone then pushes straight away from the nearest body where it
can, else brakes. So the tracker, braking with no path included, never carries the drone into
an obstacle it has believed in for long enough to stop.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from navsim.config import DroneConfig, PlannerConfig
from navsim.geometry import segment_deepening
from navsim.spatial import SphereIndex, near_point

BRAKE_FRACTION = 0.8
"""Share of max_accel the speed profile plans to brake with; the rest is left for steering."""

CAREFUL_LOOKAHEAD_M = 0.5
"""Carrot distance on a way out of a blocked region: short, so corners are barely cut."""

CONTACT_MARGIN_M = 0.05
"""Room the body guard keeps between the drone's surface and a believed body. It covers what
the check leaves out: the curve of a step against its chord (at most |a| dt^2 / 8 = 12.5 mm)
and semi-implicit Euler's lead on the exact displacement (a h dt / 2 = 5 mm)."""

_SPEED_GUARD = 1.0 - 1e-12
"""Keeps commanded speeds a hair below the limit so rounding cannot push |v| over it."""


def clip_norm(vector: np.ndarray, limit: float) -> np.ndarray:
    """Scale ``vector`` down to Euclidean norm ``limit`` if it is longer."""
    norm = math.sqrt(float(vector @ vector))
    if norm > limit:
        return vector * (limit / norm)
    return vector


def min_time_to_cover(distance_m: float, max_accel_mps2: float, max_speed_mps: float) -> float:
    """Minimum time for a double integrator starting at rest to cover ``distance_m``.

    Bang-coast: full acceleration to the speed limit, then cruise (no stop at the end).
    """
    if distance_m <= 0:
        return 0.0
    ramp_m = max_speed_mps**2 / (2 * max_accel_mps2)
    if distance_m <= ramp_m:
        return math.sqrt(2 * distance_m / max_accel_mps2)
    return max_speed_mps / max_accel_mps2 + (distance_m - ramp_m) / max_speed_mps


class PathTracker:
    """Tracks a waypoint chain within the drone's acceleration and speed limits.

    Args:
        drone: limits and control step.
        planner: lookahead, corner speed and speed-loop gain.
        index: optional spatial index of the centres the guards are given (``navsim.spatial``).
            With it, and with ``max_radius_m`` on each call, the guards test only the spheres
            within reach of the step: every command they weigh has |a| <= max_accel, so its step
            and its braking ray stay within |v| dt + max_accel dt^2 / 2 + the stopping distance
            from |v| + max_accel dt of the drone, and a sphere whose centre is farther than that
            plus its radius can neither be entered nor be the nearest. The commands are the
            ones testing every sphere gives.
    """

    def __init__(
        self, drone: DroneConfig, planner: PlannerConfig, index: SphereIndex | None = None
    ) -> None:
        self.dt_s = drone.dt_s
        self.max_accel = drone.max_accel_mps2
        self.max_speed = drone.max_speed_mps * _SPEED_GUARD
        self.brake = BRAKE_FRACTION * drone.max_accel_mps2
        self.lookahead = planner.lookahead_m
        self.corner_speed = min(planner.corner_speed_mps, self.max_speed)
        self.gain = min(1.0, planner.speed_gain)
        self._index = index
        self._waypoints = np.zeros((0, 3))
        self._segment = 0
        self._careful = 0
        self._guard_zones = False
        self.guard_brakes = 0
        self.zone_brakes = 0
        self.last_careful = False

    def set_path(
        self, waypoints_m: np.ndarray, *, careful_segments: int = 0, guard_zones: bool = False
    ) -> None:
        """Start tracking a new chain (at least two waypoints, ending at the goal).

        The first ``careful_segments`` segments (a way out of a blocked region, which may pass
        close to a believed zone) are flown at no more than the corner speed with a short
        lookahead, so the drone follows them closely. With ``guard_zones`` (a chain that keeps
        the believed zones with little room to spare), the zone guard of the careful segments
        watches every segment, flown at the usual speed.
        """
        self._guard_zones = bool(guard_zones)
        self._careful = int(careful_segments)
        self._waypoints = np.asarray(waypoints_m, dtype=float)
        self._lengths = np.linalg.norm(np.diff(self._waypoints, axis=0), axis=1)
        self._remaining_after = np.concatenate([np.cumsum(self._lengths[::-1])[::-1][1:], [0.0]])
        self._corner_limits = self._corner_speeds()
        self._segment = 0

    def brake_command(
        self,
        velocity_mps: np.ndarray,
        position_m: np.ndarray | None = None,
        bodies: tuple[np.ndarray, np.ndarray] | None = None,
        zones_m: np.ndarray | None = None,
        max_radius_m: float | None = None,
    ) -> np.ndarray:
        """The acceleration that brings the drone toward hover as fast as allowed.

        With ``position_m`` and ``bodies`` (see ``command``), a drone whose braking ray runs
        into a believed body (an obstacle just believed in, too close to stop) pushes straight
        away from the nearest such body instead, where that keeps |v| within its limit. With
        ``zones_m`` too (believed zone radius per object about the same centres, NaN where
        none), a drone whose braking ray would enter a believed zone brakes partly away from
        it instead, where that enters less deeply and keeps the bodies: it hovers at the edge
        of the zone rather than inside. ``max_radius_m`` (at least every finite radius of
        ``bodies`` and ``zones_m``) lets a tracker with an index test only what is near.
        """
        brake = clip_norm(-self.gain * velocity_mps / self.dt_s, self.max_accel)
        if bodies is None or position_m is None:
            return brake
        mode = _TRACK if zones_m is None else _BRAKE_IN_ZONES
        return self._guard(position_m, velocity_mps, brake, brake, bodies, zones_m, max_radius_m,
                           mode)[0]  # fmt: skip

    def command(
        self,
        position_m: np.ndarray,
        velocity_mps: np.ndarray,
        bodies: tuple[np.ndarray, np.ndarray] | None = None,
        zones_m: np.ndarray | None = None,
        max_radius_m: float | None = None,
    ) -> np.ndarray:
        """The acceleration (m/s^2) to hold over the next control step.

        Args:
            position_m: the drone's position.
            velocity_mps: the drone's velocity.
            bodies: optional (centres (N, 3), radii (N,)) of the believed bodies, radius NaN
                where an object is not believed to be an obstacle: the tracking command is
                then guarded (see the module docstring); ``guard_brakes`` counts the steps on
                which the guard replaced it.
            zones_m: optional believed zone radius per object about the same centres (NaN
                where none). On a way out (the careful segments), which may pass within a few
                centimetres of a zone, a command whose step and braking would enter a zone the
                drone is outside of gives way to a brake, bent away from that zone where that
                enters less (never a body); the count is ``zone_brakes``.
            max_radius_m: an upper bound on every finite radius of ``bodies`` and ``zones_m``;
                with the tracker's index, only the spheres within reach are tested.
        """
        careful = self._segment < self._careful
        self.last_careful = careful
        accel, self._segment = _track(
            np.asarray(position_m, dtype=np.float64),
            np.asarray(velocity_mps, dtype=np.float64),
            self._waypoints,
            self._lengths,
            self._remaining_after,
            self._corner_limits,
            self._segment,
            min(self.lookahead, CAREFUL_LOOKAHEAD_M) if careful else self.lookahead,
            self.corner_speed if careful else self.max_speed,
            self.brake,
            self.gain,
            self.dt_s,
            self.max_accel,
        )
        if bodies is None:
            return accel
        v = np.asarray(velocity_mps, dtype=np.float64)
        brake = clip_norm(-self.gain * v / self.dt_s, self.max_accel)
        guarded_zones = careful or self._guard_zones
        mode = _TRACK_CAREFULLY if guarded_zones and zones_m is not None else _TRACK
        guarded, replaced, changed = self._guard(position_m, v, accel, brake, bodies, zones_m,
                                                 max_radius_m, mode)  # fmt: skip
        self.guard_brakes += replaced
        self.zone_brakes += changed
        return guarded

    def _guard(self, position_m, velocity_mps, accel, brake, bodies, zones_m, max_radius_m,
               mode):  # fmt: skip
        """``_guard_near`` with this tracker's limits and index: (command, replaced, changed)."""
        centres, radii = bodies
        indexed = self._index is not None and max_radius_m is not None and not self._index.whole
        return _guard_near(
            np.asarray(position_m, dtype=np.float64),
            np.asarray(velocity_mps, dtype=np.float64),
            accel,
            brake,
            np.ascontiguousarray(centres, dtype=np.float64),
            radii,
            radii if zones_m is None else zones_m,
            mode,
            self._index.arrays if indexed else _NO_INDEX,
            float(max_radius_m) if indexed else -1.0,
            self.dt_s,
            self.max_accel,
            self.gain,
            self.max_speed,
        )

    def remaining_chain(self, position_m: np.ndarray) -> np.ndarray:
        """(K, 3) the drone's position, then the waypoints still ahead of its segment."""
        return np.vstack([position_m, self._waypoints[self._segment + 1 :]])

    def remaining_m(self, position_m: np.ndarray) -> float:
        """Path length left from the drone's projection to the end of the chain."""
        segment, _, remaining = _project(
            np.asarray(position_m, dtype=np.float64),
            self._waypoints,
            self._lengths,
            self._remaining_after,
            self._segment,
        )
        self._segment = segment
        return remaining

    def _corner_speeds(self) -> np.ndarray:
        """Allowed speed at each waypoint: full on a straight, corner_speed at 90 deg or more."""
        return _corner_speeds(
            np.ascontiguousarray(self._waypoints, dtype=np.float64), self.max_speed,
            self.corner_speed,
        )  # fmt: skip


@numba.njit(cache=True)
def _corner_speeds(waypoints, max_speed, corner_speed):
    """``PathTracker._corner_speeds``: max_speed, lowered at each corner by its angle.

    At waypoint j between steps u and v: corner + (max - corner) cos^4, cos = max(0, u.v /
    |u||v|) (cos^4 by C's pow, as Python's float power computes it); a zero step leaves it.
    """
    n = waypoints.shape[0]
    limits = np.full(n, max_speed)
    for j in range(1, n - 1):
        u0 = waypoints[j, 0] - waypoints[j - 1, 0]
        u1 = waypoints[j, 1] - waypoints[j - 1, 1]
        u2 = waypoints[j, 2] - waypoints[j - 1, 2]
        v0 = waypoints[j + 1, 0] - waypoints[j, 0]
        v1 = waypoints[j + 1, 1] - waypoints[j, 1]
        v2 = waypoints[j + 1, 2] - waypoints[j, 2]
        nu = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        nv = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        if nu == 0 or nv == 0:
            continue
        cosine = max(0.0, (u0 * v0 + u1 * v1 + u2 * v2) / (nu * nv))
        limits[j] = corner_speed + (max_speed - corner_speed) * math.pow(cosine, 4.0)
    return limits


def stopping_distance(speed_mps: float, drone: DroneConfig, gain: float = 1.0) -> float:
    """How far braking straight from ``speed_mps`` carries the drone before it hovers (metres).

    Exact for the discrete brake law of ``PathTracker.brake_command`` under the exact double
    integrator: full deceleration while it lasts, then the last partial step. It exceeds
    v^2 / 2a by at most a dt^2 / 8.
    """
    return float(_stop_distance(float(speed_mps), drone.max_accel_mps2, gain, drone.dt_s))


def braking_clears(
    position_m: np.ndarray,
    velocity_mps: np.ndarray,
    centres_m: np.ndarray,
    radii_m: np.ndarray,
    drone: DroneConfig,
    gain: float = 1.0,
) -> np.ndarray:
    """Per sphere, True when braking straight from (position, velocity) goes no deeper into it.

    The braking ray runs ``stopping_distance`` along the velocity. Spheres are (K, 3) centres
    and (K,) radii, e.g. object radius + drone radius for contact.
    """
    radii = np.ascontiguousarray(radii_m, dtype=np.float64)
    if not len(radii):
        return np.zeros(0, dtype=bool)
    centres = np.ascontiguousarray(centres_m, dtype=np.float64).reshape(-1, 3)
    p = np.asarray(position_m, dtype=np.float64)
    v = np.asarray(velocity_mps, dtype=np.float64)
    speed = math.sqrt(v.dot(v))  # np.linalg.norm of a vector: the root of its dot product
    end = p if speed == 0 else p + v * (stopping_distance(speed, drone, gain) / speed)
    return _clears_each(p, end, centres, radii)


@numba.njit(cache=True)
def _clears_each(p, end, centres, radii):
    """Per sphere, ``segment_deepening`` of p-end against it alone is >= 0 (NaN: no sphere)."""
    out = np.empty(radii.shape[0], dtype=np.bool_)
    for k in range(radii.shape[0]):
        out[k] = segment_deepening(p, end, centres[k : k + 1], radii[k : k + 1]) >= 0.0
    return out


GUARD_SLACK_M = 8.0
"""How far beyond the reach of a step the guards look (a speed choice: commands do not depend on
it; see ``_guard_near``)."""

_TRACK, _TRACK_CAREFULLY, _BRAKE_IN_ZONES = 0, 1, 2
"""What ``_guard_near`` guards: a command against the bodies (a tracking command or a brake),
a tracking command on a way out (against the zones too), or a brake bent away from the zones."""

_NO_INDEX = (np.zeros(2, np.int64), np.zeros(0, np.int64), np.ones(3, np.int64), 1.0,
             np.zeros((0, 3)))  # fmt: skip


@numba.njit(cache=True)
def _guard_near(p, v, accel, brake, centres, radii, zones, mode, index, max_radius, dt,
                max_accel, gain, max_speed):  # fmt: skip
    """The guards of ``PathTracker`` in one call.

    Returns (the command, 1 if the body guard replaced it else 0, 1 if the zone guard changed
    it else 0).

    With ``max_radius`` >= 0 only the spheres of ``index`` within the reach of any command
    (see ``PathTracker``) plus ``max_radius`` plus ``GUARD_SLACK_M`` are given to the guards,
    in ascending order. The body guard asks only whether a command enters a sphere, and which
    body is nearest where one is entered, which those answer. The zone guard also ranks
    commands that enter no zone by how far they keep from every zone; a sphere left out keeps
    more than ``GUARD_SLACK_M`` from any of them, so where no candidate keeps that much the
    ranking is the same, and otherwise it is made again with every sphere.
    """
    all_centres, all_radii, all_zones = centres, radii, zones
    cap = np.inf
    if max_radius >= 0.0:
        starts, order, dims, cell, indexed = index
        speed = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        step = speed * dt + 0.5 * max_accel * dt * dt
        braking = _stop_distance(speed + max_accel * dt, max_accel, gain, dt)
        reach = step + braking + max_radius + GUARD_SLACK_M
        near = near_point(starts, order, dims, cell, indexed, p, reach)
        centres, radii, zones = centres[near], radii[near], zones[near]
        cap = GUARD_SLACK_M
    if mode == _BRAKE_IN_ZONES:
        if _step_keeps_out(p, v, brake, centres, radii, dt, max_accel, gain):
            guarded, changed = _zone_guard_exact(
                p, v, brake, brake, centres, radii, zones, all_centres, all_radii, all_zones, dt,
                max_accel, gain, max_speed, cap,
            )  # fmt: skip
            return guarded, 0, changed
    guarded, replaced = _guarded(p, v, accel, brake, centres, radii, dt, max_accel, gain,
                                 max_speed)  # fmt: skip
    changed = 0
    if mode == _TRACK_CAREFULLY and not replaced:
        guarded, changed = _zone_guard_exact(
            p, v, guarded, brake, centres, radii, zones, all_centres, all_radii, all_zones, dt,
            max_accel, gain, max_speed, cap,
        )  # fmt: skip
    return guarded, replaced, changed


@numba.njit(cache=True)
def _zone_guard_exact(p, v, preferred, brake, centres, radii, zones, all_centres, all_radii,
                      all_zones, dt, max_accel, gain, max_speed, cap):  # fmt: skip
    """``_zone_guard`` over the nearby spheres, made again over all where they do not decide it.

    See ``_guard_near``. Returns (the command, 1 if it changed ``preferred`` else 0).
    """
    guarded, changed, exact = _zone_guard(
        p, v, preferred, brake, centres, radii, zones, dt, max_accel, gain, max_speed, cap
    )
    if not exact:
        guarded, changed, _ = _zone_guard(
            p, v, preferred, brake, all_centres, all_radii, all_zones, dt, max_accel, gain,
            max_speed,
        )  # fmt: skip
    return guarded, changed


@numba.njit(cache=True)
def _stop_distance(speed, max_accel, gain, dt):
    total = 0.0
    u = speed
    for _ in range(10_000):
        if u <= 1e-12:
            break
        a = min(max_accel, gain * u / dt)
        total += u * dt - 0.5 * a * dt * dt
        u -= a * dt
    return total


@numba.njit(cache=True)
def _brake_keeps_out(p, v, centres, radii, dt, max_accel, gain):
    """True when braking straight from (p, v) goes deeper into no sphere."""
    speed = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if speed <= 1e-12:
        return True
    reach = _stop_distance(speed, max_accel, gain, dt) / speed
    return segment_deepening(p, p + v * reach, centres, radii) >= 0.0


@numba.njit(cache=True)
def _step_keeps_out(p, v, accel, centres, radii, dt, max_accel, gain):
    """True when the step under ``accel`` and braking after it go deeper into no sphere."""
    return _step_depth(p, v, accel, centres, radii, dt, max_accel, gain) >= 0.0


@numba.njit(cache=True)
def _guarded(p, v, accel, brake, centres, radii, dt, max_accel, gain, max_speed):
    """The body guard: (acceleration to hold, 1 if it replaced ``accel`` else 0)."""
    if _step_keeps_out(p, v, accel, centres, radii, dt, max_accel, gain):
        return accel, 0
    if _brake_keeps_out(p, v, centres, radii, dt, max_accel, gain):
        return brake, 1
    # the invariant is broken (an obstacle believed too late): push away from the nearest body
    nearest, best = -1, np.inf
    for i in range(centres.shape[0]):
        r = radii[i]
        if not r == r:
            continue
        gap = np.sqrt(np.sum((centres[i] - p) ** 2)) - r
        if gap < best:
            nearest, best = i, gap
    if nearest < 0:
        return brake, 1
    away = p - centres[nearest]
    norm = np.sqrt(np.sum(away * away))
    if norm <= 0.0:
        return brake, 1
    push = away * (max_accel / norm)
    v1 = v + push * dt
    if np.sqrt(np.sum(v1 * v1)) > max_speed:
        return brake, 1
    return push, 1


@numba.njit(cache=True)
def _step_depth(p, v, accel, centres, radii, dt, max_accel, gain):
    """How much deeper the step under ``accel`` and braking after it go into a sphere.

    As ``segment_deepening``: >= 0 when they go no deeper into any.
    """
    p1 = p + v * dt + 0.5 * accel * dt * dt
    v1 = v + accel * dt
    depth = segment_deepening(p, p1, centres, radii)
    speed = np.sqrt(np.sum(v1 * v1))
    if speed > 1e-12:
        reach = _stop_distance(speed, max_accel, gain, dt) / speed
        depth = min(depth, segment_deepening(p1, p1 + v1 * reach, centres, radii))
    return depth


@numba.njit(cache=True)
def _zone_guard(
    p, v, preferred, brake, centres, bodies, zones, dt, max_accel, gain, max_speed, cap=np.inf
):  # fmt: skip
    """A command that enters believed zones as little as it can, never a body.

    ``preferred`` keeps the bodies. Zones the drone is already inside are left out (a way out
    may cross them). Candidates: ``preferred``, the straight brake, then the brake bent away
    from the zone ``preferred`` enters deepest, more and more; the first one entering least
    deeply wins (of those entering none, the one keeping farthest from every zone), so
    ``preferred`` stands whenever it enters no zone. Returns (the command, 1 if it is not
    ``preferred`` else 0, True unless a candidate kept ``cap`` or more from every zone given:
    with only the zones near the drone given, such a value need not be the one all zones give).
    """
    outside = zones.copy()
    for i in range(centres.shape[0]):
        if zones[i] == zones[i] and np.sqrt(np.sum((p - centres[i]) ** 2)) < zones[i]:
            outside[i] = np.nan
    best, changed = preferred, 0
    best_depth = _step_depth(p, v, preferred, centres, outside, dt, max_accel, gain)
    if best_depth >= 0.0:
        return preferred, 0, True
    worst, worst_depth = -1, 0.0
    for i in range(centres.shape[0]):
        if not outside[i] == outside[i]:
            continue
        depth = _step_depth(p, v, preferred, centres[i : i + 1], outside[i : i + 1], dt,
                            max_accel, gain)  # fmt: skip
        if depth < worst_depth:
            worst, worst_depth = i, depth
    away = p - centres[max(worst, 0)]
    norm = np.sqrt(np.sum(away * away))
    away = away / norm if worst >= 0 and norm > 0.0 else np.zeros(3)
    speed = np.sqrt(np.sum(v * v))
    back = -v / speed if speed > 1e-12 else np.zeros(3)
    exact = True
    for weight in (0.0, 0.5, 1.0, 2.0, 1e9):
        direction = back + weight * away
        length = np.sqrt(np.sum(direction * direction))
        if length <= 0.0:
            continue
        accel = brake if weight == 0.0 else direction * (max_accel / length)
        v1 = v + accel * dt
        if np.sqrt(np.sum(v1 * v1)) > max_speed:
            continue
        if _step_depth(p, v, accel, centres, bodies, dt, max_accel, gain) < 0.0:
            continue
        depth = _step_depth(p, v, accel, centres, outside, dt, max_accel, gain)
        exact = exact and depth < cap
        if depth > best_depth:
            best, best_depth, changed = accel, depth, 1
    return best, changed, exact


@numba.njit(cache=True)
def _project(position, waypoints, lengths, remaining_after, segment):
    """Closest point on the chain among the current segment and the next three.

    Progress never moves back past the current segment. Returns (segment, t, remaining length).
    """
    best = np.inf
    chosen, best_t = segment, 0.0
    last = lengths.shape[0] - 1
    for s in range(segment, min(segment + 4, last + 1)):
        a0, a1, a2 = waypoints[s, 0], waypoints[s, 1], waypoints[s, 2]
        d0, d1, d2 = waypoints[s + 1, 0] - a0, waypoints[s + 1, 1] - a1, waypoints[s + 1, 2] - a2
        length2 = d0 * d0 + d1 * d1 + d2 * d2
        t = 0.0
        if length2 > 0.0:
            t = (
                (position[0] - a0) * d0 + (position[1] - a1) * d1 + (position[2] - a2) * d2
            ) / length2
            t = min(1.0, max(0.0, t))
        e0 = position[0] - a0 - t * d0
        e1 = position[1] - a1 - t * d1
        e2 = position[2] - a2 - t * d2
        gap = e0 * e0 + e1 * e1 + e2 * e2
        if gap <= best:
            best, chosen, best_t = gap, s, t
    return chosen, best_t, (1.0 - best_t) * lengths[chosen] + remaining_after[chosen]


@numba.njit(cache=True)
def _stopping_speed(distance, final_speed, brake, dt):
    """Fastest speed from which braking at ``brake`` reaches ``final_speed`` within ``distance``.

    Discrete-time form: the command is held for a step of ``dt`` before it can react, which
    costs about half a step of travel, so v^2 / 2b + v dt / 2 = distance + final^2 / 2b.
    """
    budget = distance + final_speed * final_speed / (2.0 * brake)
    half = 0.5 * brake * dt
    return -half + np.sqrt(half * half + 2.0 * brake * budget)


@numba.njit(cache=True)
def _track(
    position, velocity, waypoints, lengths, remaining_after, corner_limits, segment,
    lookahead, max_speed, brake, gain, dt, max_accel,
):  # fmt: skip
    """One tracking command: (acceleration (3,), updated segment index)."""
    segment, t, remaining = _project(position, waypoints, lengths, remaining_after, segment)
    here = waypoints[segment] + t * (waypoints[segment + 1] - waypoints[segment])
    # carrot: lookahead metres further along the chain, or its end
    carrot = here.copy()
    left = lookahead
    s = segment
    while True:
        step = waypoints[s + 1] - carrot
        span = np.sqrt(np.sum(step * step))
        if span >= left or s + 2 == waypoints.shape[0]:
            if span > 0.0:
                carrot = carrot + step * min(1.0, left / span)
            break
        left -= span
        carrot = waypoints[s + 1].copy()
        s += 1
    heading = carrot - position
    distance = np.sqrt(np.sum(heading * heading))
    if distance < 1e-9:
        wanted = np.zeros(3)
    else:
        # the chain is never shorter than the straight line to its end (overshoot included)
        remaining = max(remaining, np.sqrt(np.sum((waypoints[-1] - position) ** 2)))
        speed = min(max_speed, _stopping_speed(remaining, 0.0, brake, dt))
        horizon = max_speed * max_speed / (2.0 * brake) + max_speed * dt
        ahead = np.sqrt(np.sum((waypoints[segment + 1] - here) ** 2))
        for j in range(segment + 1, waypoints.shape[0] - 1):
            if ahead > horizon:
                break
            speed = min(speed, _stopping_speed(ahead, corner_limits[j], brake, dt))
            ahead += lengths[j]
        wanted = heading * (speed / distance)
    accel = gain * (wanted - velocity) / dt
    norm = np.sqrt(np.sum(accel * accel))
    if norm > max_accel:
        accel = accel * (max_accel / norm)
    return accel, segment
