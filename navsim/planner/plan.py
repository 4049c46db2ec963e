"""From a belief occupancy to a flyable waypoint chain: A* on the voxels, then shortening."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navsim.planner.grid import Occupancy
from navsim.planner.search import PlanResult, astar, escape
from navsim.planner.shorten import segment_clearance, shorten_path


@dataclass(frozen=True)
class Plan:
    """A path to fly.

    Attributes:
        waypoints_m: (K, 3) the drone's position, then shortened cell centres, then the goal.
        grid: the A* result it came from (cells, cost, expansions).
        escape_segments: how many leading segments start in a blocked cell (the way out).
    """

    waypoints_m: np.ndarray
    grid: PlanResult
    escape_segments: int = 0


def plan_path(
    occupancy: Occupancy,
    position_m: np.ndarray,
    goal_m: np.ndarray,
    centres_m: np.ndarray,
    *,
    max_expansions: int | None = None,
) -> Plan | None:
    """Plan from ``position_m`` to ``goal_m`` under the current occupancy, or None if no path.

    The chain starts at the drone's own position and ends at the goal point, with cell centres
    in between, shortened by line of sight against the same inflated spheres that block the
    voxels. When the drone's cell is blocked the plan first leaves the blocked region by the
    cheapest way out (``way_out``).
    """
    grid = occupancy.grid
    blocked = occupancy.blocked
    position = np.asarray(position_m, dtype=float)
    own = grid.cell_of(position)
    goal_cell = grid.cell_of(goal_m)
    if blocked[own]:
        lead = way_out(occupancy, position, centres_m, max_expansions=max_expansions)
        if lead is None:
            return None
        rest = astar(
            blocked, tuple(lead.path[-1]), goal_cell, cell_m=grid.cell_m,
            max_expansions=None if max_expansions is None else max_expansions - lead.expansions,
        )  # fmt: skip
        result = None if rest is None else lead.followed_by(rest)
    else:
        result = astar(blocked, own, goal_cell, cell_m=grid.cell_m, max_expansions=max_expansions)
    if result is None:
        return None
    points = grid.centres_of(result.path)
    if tuple(result.path[0]) == own:
        points[0] = position
    else:
        points = np.vstack([position, points])
    if len(points) == 1:
        points = np.vstack([points, goal_m])
    else:
        points[-1] = goal_m
    waypoints = shorten_path(points, centres_m, occupancy.blocking_radius_m)
    escape_segments = 0
    if blocked[own]:
        starts_blocked = [blocked[grid.cell_of(w)] for w in waypoints[:-1]]
        escape_segments = next(
            (i for i, inside in enumerate(starts_blocked) if not inside), len(starts_blocked)
        )
    return Plan(waypoints_m=waypoints, grid=result, escape_segments=escape_segments)


def way_out(
    occupancy: Occupancy,
    position_m: np.ndarray,
    centres_m: np.ndarray,
    *,
    max_expansions: int | None = None,
) -> PlanResult | None:
    """The cheapest way from a drone in a blocked cell to a free cell.

    A cell centre may be up to half a cell diagonal from the drone, so the search starts from
    the drone's actual position: the first cell is any of the 27 around it whose straight
    segment from the drone does not go deeper into a believed zone (clearance + radius, no
    margin) than the drone already is, and the way out passes only through blocked cells whose
    centres lie outside every believed zone. Where no such way exists: a drone inside a zone
    (after a label change) takes the plain cheapest way out of the grid; a drone outside every
    zone but walled in by them has no way out (None: it hovers).
    """
    grid = occupancy.grid
    blocked = occupancy.blocked
    core = occupancy.core_blocked
    cores = occupancy.blocking_radius_m - grid.margin_m
    centres = np.ascontiguousarray(centres_m, dtype=float).reshape(-1, 3)
    own = np.array(grid.cell_of(position_m))
    neighbours = own + _AROUND
    neighbours = neighbours[np.all((neighbours >= 0) & (neighbours < grid.shape), axis=1)]
    floor = min(0.0, segment_clearance(position_m, position_m, centres, cores))
    sources, costs = [], []
    for cell, centre in zip(neighbours, grid.centres_of(neighbours)):
        if core[tuple(cell)]:
            continue
        if segment_clearance(position_m, centre, centres, cores) >= floor:
            sources.append(cell)
            costs.append(float(np.linalg.norm(centre - position_m)))
    if sources:
        lead = escape(
            blocked, np.array(sources), np.array(costs), cell_m=grid.cell_m, avoid=core,
            max_expansions=max_expansions,
        )  # fmt: skip
        if lead is not None:
            return lead
    if floor == 0.0:
        return None  # outside every zone and walled in by them: no way out worth flying
    return escape(
        blocked, own[None, :], np.zeros(1), cell_m=grid.cell_m, max_expansions=max_expansions
    )


_AROUND = np.array([(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)])
