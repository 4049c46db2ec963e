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

import numpy as np

from navsim.config import DroneConfig, PlannerConfig

BRAKE_FRACTION = 0.8
"""Share of max_accel the speed profile plans to brake with; the rest is left for steering."""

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

    def set_path(self, waypoints_m: np.ndarray) -> None:
        """Start tracking a new chain (at least two waypoints, ending at the goal)."""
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
        point, remaining = self._progress(position_m)
        carrot = self._ahead(point, self.lookahead)
        heading = carrot - position_m
        distance = math.sqrt(float(heading @ heading))
        if distance < 1e-9:
            return self.brake_command(velocity_mps)
        speed = min(self.max_speed, math.sqrt(2 * self.brake * remaining), self._corner_cap(point))
        wanted = heading * (speed / distance)
        return clip_norm(self.gain * (wanted - velocity_mps) / self.dt_s, self.max_accel)

    def remaining_m(self, position_m: np.ndarray) -> float:
        """Path length left from the drone's projection to the end of the chain."""
        return self._progress(position_m)[1]

    def _progress(self, position_m: np.ndarray) -> tuple[np.ndarray, float]:
        """Project onto the chain, never moving back more than the current segment."""
        best, best_point, best_t = math.inf, None, 0.0
        last = len(self._lengths) - 1
        for s in range(self._segment, min(self._segment + 4, last + 1)):
            a, b = self._waypoints[s], self._waypoints[s + 1]
            ab = b - a
            length2 = float(ab @ ab)
            t = 0.0 if length2 == 0 else min(1.0, max(0.0, float((position_m - a) @ ab) / length2))
            q = a + t * ab
            gap = float(np.linalg.norm(position_m - q))
            if gap <= best:
                best, best_point, best_t, chosen = gap, q, t, s
        self._segment = chosen
        remaining = (1.0 - best_t) * self._lengths[chosen] + self._remaining_after[chosen]
        return best_point, remaining

    def _ahead(self, point: np.ndarray, distance: float) -> np.ndarray:
        s = self._segment
        left = distance
        here = point
        while True:
            nxt = self._waypoints[s + 1]
            span = float(np.linalg.norm(nxt - here))
            if span >= left or s + 1 == len(self._waypoints) - 1:
                return here + (nxt - here) * (min(1.0, left / span) if span > 0 else 0.0)
            left -= span
            here = nxt
            s += 1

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

    def _corner_cap(self, point: np.ndarray) -> float:
        """Fastest speed now from which every corner ahead can still be taken at its limit."""
        horizon = self.max_speed**2 / (2 * self.brake)
        cap = math.inf
        distance = float(np.linalg.norm(self._waypoints[self._segment + 1] - point))
        for j in range(self._segment + 1, len(self._waypoints) - 1):
            if distance > horizon:
                break
            cap = min(cap, math.sqrt(self._corner_limits[j] ** 2 + 2 * self.brake * distance))
            distance += self._lengths[j]
        return cap
