"""Double-integrator limits and the path-tracking controller.

The controller commands one acceleration per control step. It steers toward a carrot point a
fixed distance ahead along the path, at a speed that lets it brake to the goal and slow for
corners, and removes a fraction of the velocity error per step. The command is clipped to
|a| <= max_accel; because the commanded velocity never exceeds max_speed and the step moves the
velocity only part of the way toward it, |v| <= max_speed holds after every step, and, since v is
linear in time within a step, at every physics sub-step in between.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from navsim.config import DroneConfig, PlannerConfig

BRAKE_FRACTION = 0.8
"""Share of max_accel the speed profile plans to brake with; the rest is left for steering."""

CAREFUL_LOOKAHEAD_M = 0.5
"""Carrot distance on a way out of a blocked region: short, so corners are barely cut."""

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
    """

    def __init__(self, drone: DroneConfig, planner: PlannerConfig) -> None:
        self.dt_s = drone.dt_s
        self.max_accel = drone.max_accel_mps2
        self.max_speed = drone.max_speed_mps * _SPEED_GUARD
        self.brake = BRAKE_FRACTION * drone.max_accel_mps2
        self.lookahead = planner.lookahead_m
        self.corner_speed = min(planner.corner_speed_mps, self.max_speed)
        self.gain = min(1.0, planner.speed_gain)
        self._waypoints = np.zeros((0, 3))
        self._segment = 0
        self._careful = 0

    def set_path(self, waypoints_m: np.ndarray, *, careful_segments: int = 0) -> None:
        """Start tracking a new chain (at least two waypoints, ending at the goal).

        The first ``careful_segments`` segments (a way out of a blocked region, which may pass
        close to a believed zone) are flown at no more than the corner speed with a short
        lookahead, so the drone follows them closely.
        """
        self._careful = int(careful_segments)
        self._waypoints = np.asarray(waypoints_m, dtype=float)
        self._lengths = np.linalg.norm(np.diff(self._waypoints, axis=0), axis=1)
        self._remaining_after = np.concatenate([np.cumsum(self._lengths[::-1])[::-1][1:], [0.0]])
        self._corner_limits = self._corner_speeds()
        self._segment = 0

    def brake_command(self, velocity_mps: np.ndarray) -> np.ndarray:
        """The acceleration that brings the drone toward hover as fast as allowed."""
        return clip_norm(-self.gain * velocity_mps / self.dt_s, self.max_accel)

    def command(self, position_m: np.ndarray, velocity_mps: np.ndarray) -> np.ndarray:
        """The acceleration (m/s^2) to hold over the next control step."""
        careful = self._segment < self._careful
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
        return accel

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
        w = self._waypoints
        limits = np.full(len(w), self.max_speed)
        for j in range(1, len(w) - 1):
            u, v = w[j] - w[j - 1], w[j + 1] - w[j]
            nu, nv = np.linalg.norm(u), np.linalg.norm(v)
            if nu == 0 or nv == 0:
                continue
            cosine = max(0.0, float(u @ v) / (nu * nv))
            limits[j] = self.corner_speed + (self.max_speed - self.corner_speed) * cosine**4
        return limits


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
