"""From a belief occupancy to a flyable waypoint chain: A* on the voxels, then shortening."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navsim.planner.astar import PlanResult, astar
from navsim.planner.grid import Occupancy
from navsim.planner.shorten import shorten_path


@dataclass(frozen=True)
class Plan:
    """A path to fly.

    Attributes:
        waypoints_m: (K, 3) the drone's position, then shortened cell centres, then the goal.
        grid: the A* result it came from (cells, cost, expansions).
    """

    waypoints_m: np.ndarray
    grid: PlanResult


def plan_path(
    occupancy: Occupancy,
    position_m: np.ndarray,
    goal_m: np.ndarray,
    centres_m: np.ndarray,
    *,
    max_expansions: int | None = None,
) -> Plan | None:
    """Plan from ``position_m`` to ``goal_m`` under the current occupancy, or None if no path.

    The voxel path's first cell centre is replaced by the drone's own position and its last by
    the goal point; the chain is then shortened by line of sight against the same inflated
    spheres that block the voxels.
    """
    grid = occupancy.grid
    result = astar(
        occupancy.blocked,
        grid.cell_of(position_m),
        grid.cell_of(goal_m),
        cell_m=grid.cell_m,
        max_expansions=max_expansions,
    )
    if result is None:
        return None
    points = grid.centres_of(result.path)
    points[0] = position_m
    if len(points) == 1:
        points = np.vstack([points, goal_m])
    else:
        points[-1] = goal_m
    waypoints = shorten_path(points, centres_m, occupancy.blocking_radius_m)
    return Plan(waypoints_m=waypoints, grid=result)
