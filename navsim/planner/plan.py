"""From a belief occupancy to a flyable waypoint chain: A* on the voxels, then shortening."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from navsim.planner.grid import Occupancy, VoxelGrid
from navsim.planner.search import PlanResult, astar, escape, plan_through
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
    goal_radius_m: float = 0.0,
    escape_weight: float = 2.0,
    max_expansions: int | None = None,
) -> Plan | None:
    """Plan from ``position_m`` to ``goal_m`` under the current occupancy, or None if no path.

    The goal cells are the goal's own cell and every cell whose centre lies within
    ``goal_radius_m`` of the goal point (arriving there completes the mission), so a goal
    whose own cell is blocked by the margin alone can still be reached. The chain starts at
    the drone's own position and ends at the goal point, with cell centres in between,
    shortened by line of sight against the same inflated spheres that block the voxels.

    When the drone's cell is blocked the plan first leaves the blocked region: from the drone's
    actual position, through blocked cells whose centres keep half the margin from every
    believed zone (``Occupancy.core_blocked``; each
    such step costing ``escape_weight`` times its length), by the exit that makes the whole
    path cheapest (``plan_through``). A drone outside every zone but walled in by them gets no
    plan (it hovers); a drone inside a zone, after a label change, takes the plain cheapest
    way out of the grid (``way_out``) and plans on from there.
    """
    grid = occupancy.grid
    blocked = occupancy.blocked
    position = np.asarray(position_m, dtype=float)
    own = grid.cell_of(position)
    goal_cell = grid.cell_of(goal_m)
    goal_cells = goal_region(grid, np.asarray(goal_m, dtype=float), goal_radius_m)
    if blocked[own]:
        sources, costs, depth = _first_cells(occupancy, position, centres_m)
        result = None
        if len(sources):
            result = plan_through(
                blocked, sources, costs, goal_cells, cell_m=grid.cell_m,
                avoid=occupancy.core_blocked, escape_weight=escape_weight,
                max_expansions=max_expansions,
            )  # fmt: skip
        if result is None and depth < 0:
            lead = way_out(occupancy, position, centres_m, max_expansions=max_expansions)
            rest = None
            if lead is not None:
                rest = astar(
                    blocked, tuple(lead.path[-1]), goal_cells, cell_m=grid.cell_m,
                    max_expansions=max_expansions,
                )  # fmt: skip
            result = None if rest is None else lead.followed_by(rest)
    else:
        result = astar(blocked, own, goal_cells, cell_m=grid.cell_m, max_expansions=max_expansions)
    if result is None:
        return None
    points = grid.centres_of(result.path)
    if tuple(result.path[0]) == own:
        points[0] = position
    else:
        points = np.vstack([position, points])
    # the chain ends at the goal point: from any goal cell centre it lies inside the goal
    # radius, so the mission is complete before the last segment leaves that cell
    if tuple(result.path[-1]) == goal_cell and len(points) > 1:
        points[-1] = goal_m
    else:
        points = np.vstack([points, goal_m])
    waypoints = shorten_path(points, centres_m, occupancy.blocking_radius_m)
    escape_segments = 0
    if blocked[own]:
        starts_blocked = [blocked[grid.cell_of(w)] for w in waypoints[:-1]]
        escape_segments = next(
            (i for i, inside in enumerate(starts_blocked) if not inside), len(starts_blocked)
        )
    return Plan(waypoints_m=waypoints, grid=result, escape_segments=escape_segments)


def _first_cells(
    occupancy: Occupancy, position_m: np.ndarray, centres_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float]:
    """Cells a drone in a blocked cell may head for first, with their distances.

    A cell centre may be up to half a cell diagonal from the drone, so the first cell is any of
    the 27 around it that is not inside a believed zone and whose straight segment from the
    drone does not go deeper into a zone (clearance + radius, no margin) than the drone
    already is. Also returns that depth (the drone's clearance if negative, else 0).
    """
    grid = occupancy.grid
    core = occupancy.core_blocked
    cores = occupancy.blocking_radius_m - grid.margin_m
    centres = np.ascontiguousarray(centres_m, dtype=float).reshape(-1, 3)
    own = np.array(grid.cell_of(position_m))
    neighbours = own + _AROUND
    neighbours = neighbours[np.all((neighbours >= 0) & (neighbours < grid.shape), axis=1)]
    depth = min(0.0, segment_clearance(position_m, position_m, centres, cores))
    sources, costs = [], []
    for cell, centre in zip(neighbours, grid.centres_of(neighbours)):
        if core[tuple(cell)]:
            continue
        if segment_clearance(position_m, centre, centres, cores) >= depth:
            sources.append(cell)
            costs.append(float(np.linalg.norm(centre - position_m)))
    return np.array(sources, dtype=np.int64).reshape(-1, 3), np.array(costs), depth


def goal_region(grid: VoxelGrid, goal_m: np.ndarray, radius_m: float) -> np.ndarray:
    """(K, 3) the goal's own cell, then every cell whose centre is within ``radius_m`` of it."""
    return _goal_region(grid, tuple(float(x) for x in goal_m), float(radius_m))


@functools.lru_cache(maxsize=64)
def _goal_region(grid: VoxelGrid, goal: tuple[float, ...], radius_m: float) -> np.ndarray:
    goal_m = np.array(goal)
    own = np.array(grid.cell_of(goal_m))
    reach = int(np.ceil(radius_m / grid.cell_m)) + 1
    span = np.arange(-reach, reach + 1)
    offsets = np.stack(np.meshgrid(span, span, span, indexing="ij"), axis=-1).reshape(-1, 3)
    cells = own + offsets
    cells = cells[np.all((cells >= 0) & (cells < grid.shape), axis=1)]
    near = np.linalg.norm(grid.centres_of(cells) - goal_m, axis=1) <= radius_m
    others = cells[near & np.any(cells != own, axis=1)]
    region = np.vstack([own[None, :], others])
    region.setflags(write=False)
    return region


def way_out(
    occupancy: Occupancy,
    position_m: np.ndarray,
    centres_m: np.ndarray,
    *,
    max_expansions: int | None = None,
) -> PlanResult | None:
    """The cheapest way from a drone in a blocked cell to the nearest free cell.

    Starts from the drone's actual position (``_first_cells``) and passes only through
    blocked cells whose centres lie outside every believed zone. Where no such way exists: a
    drone inside a zone (after a label change) takes the plain cheapest way out of the grid;
    a drone outside every zone but walled in by them has no way out (None: it hovers).
    """
    grid = occupancy.grid
    blocked = occupancy.blocked
    sources, costs, depth = _first_cells(occupancy, position_m, centres_m)
    if len(sources):
        lead = escape(
            blocked, sources, costs, cell_m=grid.cell_m, avoid=occupancy.core_blocked,
            max_expansions=max_expansions,
        )  # fmt: skip
        if lead is not None:
            return lead
    if depth == 0.0:
        return None  # outside every zone and walled in by them: no way out worth flying
    own = np.array(grid.cell_of(position_m))
    return escape(
        blocked, own[None, :], np.zeros(1), cell_m=grid.cell_m, max_expansions=max_expansions
    )


_AROUND = np.array([(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)])
