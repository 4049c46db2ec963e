"""From a belief occupancy to a flyable waypoint chain: A* on the voxels, then shortening."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numba
import numpy as np

from navsim.geometry import segment_clearance, segment_deepening
from navsim.planner.grid import Occupancy, VoxelGrid
from navsim.planner.search import PlanResult, astar, escape, plan_through
from navsim.planner.shorten import shorten_path


@dataclass(frozen=True)
class Plan:
    """A path to fly.

    Attributes:
        waypoints_m: (K, 3) the drone's position, then shortened cell centres, then the goal
            (or, for a plan that only leaves the blocked region, its exit cell's centre).
        grid: the A* result it came from (cells, cost, expansions); None for a plan made
            some other way (a user's planner).
        escape_segments: how many leading segments pass inside a blocking sphere (clearance +
            radius + margin): the way out, to be flown closely. A line-of-sight shortcut out
            of a blocked cell keeps every blocking radius and is not among them.
        reaches_goal: False for a way out of the blocked region with no way on to the goal:
            the drone leaves the believed zone it is in, then hovers.
    """

    waypoints_m: np.ndarray
    grid: PlanResult | None = None
    escape_segments: int = 0
    reaches_goal: bool = True


def plan_path(
    occupancy: Occupancy,
    position_m: np.ndarray,
    goal_m: np.ndarray,
    centres_m: np.ndarray,
    *,
    goal_radius_m: float = 0.0,
    escape_weight: float = 2.0,
    max_expansions: int | None = None,
    tracking_allowance_m: float = 0.0,
) -> Plan | None:
    """Plan from ``position_m`` to ``goal_m`` under the current occupancy, or None if no path.

    The goal cells are the goal's own cell and every cell whose centre lies within
    ``goal_radius_m`` of the goal point (arriving there completes the mission), so a goal
    whose own cell is blocked by the margin alone can still be reached. The chain starts at
    the drone's own position, passes through cell centres and ends at the goal point,
    shortened by line of sight against the same inflated spheres that block the voxels.

    When the drone's cell is blocked the plan first leaves the blocked region from the
    drone's actual position, by the exit that makes the whole path cheapest (``plan_through``;
    each step through a blocked cell costs ``escape_weight`` times its length). It first tries
    ways out through cells whose centres keep half the margin from every believed zone
    (``Occupancy.core_blocked``) and whose first segment goes deeper into no zone grown by
    ``tracking_allowance_m`` (so a drone close outside a zone heads away from it, leaving its
    tracker room). A drone
    inside believed zones (a label changed around it) may then cross those zones, and only
    those, on its way out: they are soft. Where no such way leads on to the goal it still
    leaves them for the nearest free cell (``reaches_goal`` False) and hovers there. A drone
    walled into its zones by others crosses those too, to the nearest free cell, but only if
    a way on to the goal starts there. A drone outside every zone but walled in by them gets
    no plan (it hovers).

    Body constraint. Let B_i be the body radius of believed obstacle i
    (``Occupancy.body_radius_m``: its radius + the drone's radius + a tracking allowance) and
    let every believed clearance + radius be at least B_i (the episode makes it so). Then
    every segment of the chain flown before the mission completes keeps at least B_i from
    centre i, and a chain that starts closer than B_i to a centre never comes closer than its
    start, whatever the believed zones do. Why: a step between two adjacent free cells stays
    in their closed cells, each point of which keeps clearance + radius; the first segment
    runs inside the drone's own free cell (to its centre); a shortcut keeps the blocking
    radius; the last segment, from a goal cell's centre to the goal point, lies inside the goal
    ball and is never flown. On a way out the first segment is checked exactly
    (``segment_deepening`` >= 0 against the bodies) and the steps between cell centres never
    enter a cell of ``Occupancy.body_blocked``, whose centres are far enough from every body
    for a step between two of them to clear it. When no way out keeps the constraint, there
    is no plan.
    """
    grid = occupancy.grid
    blocked = occupancy.blocked
    position = np.asarray(position_m, dtype=float)
    goal = np.asarray(goal_m, dtype=float)
    own = grid.cell_of(position)
    goal_cells = goal_region(grid, goal, goal_radius_m)
    reaches_goal = True
    if not blocked[own]:
        result = astar(blocked, own, goal_cells, cell_m=grid.cell_m, max_expansions=max_expansions)
    else:
        result, reaches_goal = _way_out(
            occupancy, position, centres_m, goal_cells, escape_weight, max_expansions,
            tracking_allowance_m,
        )  # fmt: skip
    if result is None:
        return None
    points = np.vstack([position, grid.centres_of(result.path)])
    if reaches_goal:
        points = np.vstack([points, goal])
    waypoints = shorten_path(points, centres_m, occupancy.blocking_radius_m)
    escape_segments = 0
    if blocked[own]:
        blocking = occupancy.blocking_radius_m
        centres = np.ascontiguousarray(centres_m, dtype=float).reshape(-1, 3)
        while escape_segments < len(waypoints) - 1 and (
            segment_clearance(
                waypoints[escape_segments], waypoints[escape_segments + 1], centres, blocking
            )
            < 0.0
        ):
            escape_segments += 1
    return Plan(
        waypoints_m=waypoints, grid=result, escape_segments=escape_segments,
        reaches_goal=reaches_goal,
    )  # fmt: skip


def _way_out(
    occupancy: Occupancy,
    position: np.ndarray,
    centres_m: np.ndarray,
    goal_cells: np.ndarray,
    escape_weight: float,
    max_expansions: int | None,
    allowance_m: float,
) -> tuple[PlanResult | None, bool]:
    """The grid path of a drone in a blocked cell (see ``plan_path``); True if it reaches the goal.

    Every tier keeps the bodies: sources by an exact first segment, steps outside
    ``Occupancy.body_blocked``.
    """
    grid = occupancy.grid
    blocked = occupancy.blocked
    centres = np.ascontiguousarray(centres_m, dtype=float).reshape(-1, 3)
    zones = occupancy.blocking_radius_m - grid.margin_m
    with np.errstate(invalid="ignore"):
        holding = np.flatnonzero(np.linalg.norm(centres - position, axis=1) < zones)
    body = occupancy.body_blocked
    strict = (occupancy.core_blocked | body, zones + allowance_m)
    tiers = [strict]
    if holding.size:
        others = zones + allowance_m
        others[holding] = np.nan
        tiers.append((occupancy.core_blocked_except(holding) | body, others))
    starts = []
    for avoid, keep in tiers:
        sources, costs = _first_cells(occupancy, position, centres, avoid, keep)
        starts.append((sources, costs, avoid))
        if len(sources):
            result = plan_through(
                blocked, sources, costs, goal_cells, cell_m=grid.cell_m, avoid=avoid,
                escape_weight=escape_weight, max_expansions=max_expansions,
            )  # fmt: skip
            if result is not None:
                return result, True
    if not holding.size:
        return None, False  # outside every zone and walled in by them: nothing worth flying
    # no way on: leave the zones it is in and hover outside, if that enters no other zone
    sources, costs, avoid = starts[-1]
    if len(sources):
        lead = escape(
            blocked, sources, costs, cell_m=grid.cell_m, avoid=avoid,
            max_expansions=max_expansions,
        )  # fmt: skip
        if lead is not None:
            return lead, False
    # walled in by other zones too: cross them to the nearest free cell, if it leads on
    sources, costs = _first_cells(occupancy, position, centres, body, None)
    if not len(sources):
        return None, False
    lead = escape(
        blocked, sources, costs, cell_m=grid.cell_m, avoid=body, max_expansions=max_expansions
    )
    if lead is None:
        return None, False
    rest = astar(
        blocked, tuple(lead.path[-1]), goal_cells, cell_m=grid.cell_m,
        max_expansions=max_expansions,
    )  # fmt: skip
    return (None, False) if rest is None else (lead.followed_by(rest), True)


def _first_cells(
    occupancy: Occupancy,
    position_m: np.ndarray,
    centres_m: np.ndarray,
    avoid: np.ndarray,
    zones_m: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Cells a drone in a blocked cell may head for first, with their distances in metres.

    A cell centre may be up to half a cell diagonal from the drone, so the first cell is any of
    the 27 around it (its own included) outside ``avoid`` whose straight segment from the drone
    goes deeper into no believed body (``segment_deepening`` against the body radii) and, when
    ``zones_m`` (clearance + radius per object) is given, into no believed zone either.
    """
    grid = occupancy.grid
    own = np.array(grid.cell_of(position_m))
    neighbours = own + _AROUND
    neighbours = neighbours[np.all((neighbours >= 0) & (neighbours < grid.shape), axis=1)]
    neighbours = neighbours[~avoid[tuple(neighbours.T)]]
    centres = grid.centres_of(neighbours)
    keep = _reachable(
        np.asarray(position_m, dtype=np.float64), centres, centres_m, occupancy.body_radius_m,
        np.full(len(centres_m), np.nan) if zones_m is None else zones_m,
    )  # fmt: skip
    return neighbours[keep], np.linalg.norm(centres[keep] - position_m, axis=1)


@numba.njit(cache=True)
def _reachable(position, targets, centres, bodies, zones):
    """Per target, True when the segment from ``position`` goes deeper into no body or zone."""
    keep = np.zeros(targets.shape[0], dtype=np.bool_)
    for k in range(targets.shape[0]):
        keep[k] = (
            segment_deepening(position, targets[k], centres, bodies) >= 0.0
            and segment_deepening(position, targets[k], centres, zones) >= 0.0
        )
    return keep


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


_AROUND = np.array([(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)])
