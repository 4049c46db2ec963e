"""From a belief occupancy to a flyable waypoint chain: A* on the voxels, then shortening."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numba
import numpy as np

from navsim.geometry import segment_deepening_among
from navsim.planner.grid import Occupancy, VoxelGrid
from navsim.planner.search import PlanResult, astar, escape, plan_through
from navsim.planner.shorten import blocked_lead, shorten_path
from navsim.spatial import near_point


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
    blocked = occupancy.counts
    position = np.asarray(position_m, dtype=float)
    goal = np.asarray(goal_m, dtype=float)
    own = grid.cell_of(position)
    goal_cells = goal_region(grid, goal, goal_radius_m)
    reaches_goal = True
    inside = occupancy.is_blocked(own)
    if not inside:
        result = astar(blocked, own, goal_cells, cell_m=grid.cell_m, max_expansions=max_expansions)
    else:
        result, reaches_goal = _way_out(
            occupancy, position, goal_cells, escape_weight, max_expansions, tracking_allowance_m,
        )  # fmt: skip
    if result is None:
        return None
    points = np.vstack([position, grid.centres_of(result.path)])
    if reaches_goal:
        points = np.vstack([points, goal])
    blocking = occupancy.blocking_radii
    reach = occupancy.max_blocking_radius_m
    waypoints = shorten_path(
        points, centres_m, blocking, index=occupancy.index, reach_m=reach, box_m=occupancy.box_m
    )
    escape_segments = 0
    if inside:
        escape_segments = blocked_lead(waypoints, centres_m, blocking, index=occupancy.index,
                                       reach_m=reach, box_m=occupancy.box_m)  # fmt: skip
    return Plan(
        waypoints_m=waypoints, grid=result, escape_segments=escape_segments,
        reaches_goal=reaches_goal,
    )  # fmt: skip


def _way_out(
    occupancy: Occupancy,
    position: np.ndarray,
    goal_cells: np.ndarray,
    escape_weight: float,
    max_expansions: int | None,
    allowance_m: float,
) -> tuple[PlanResult | None, bool]:
    """The grid path of a drone in a blocked cell (see ``plan_path``); True if it reaches the goal.

    Every tier keeps the bodies: sources by an exact first segment, steps outside
    ``Occupancy.body_blocked``. The avoided cells are the core and body counts themselves
    (a cell is avoided where either is nonzero), so no grid is built per plan.
    """
    grid = occupancy.grid
    blocked = occupancy.counts
    cores, body = occupancy.ways_out()
    zones = occupancy.blocking_radii - grid.margin_m
    near = occupancy.index.near_point(position, occupancy.max_blocking_radius_m)
    with np.errstate(invalid="ignore"):
        inside = np.linalg.norm(occupancy.index.centres_m[near] - position, axis=1) < zones[near]
    holding = near[inside]
    keep_reach = occupancy.max_blocking_radius_m - grid.margin_m + allowance_m
    keep = zones + allowance_m

    def way_on(avoid, sources, costs):
        if not len(sources):
            return None
        return plan_through(
            blocked, sources, costs, goal_cells, cell_m=grid.cell_m, avoid=avoid,
            escape_weight=escape_weight, max_expansions=max_expansions,
        )  # fmt: skip

    result = way_on((cores, body), *_first_cells(occupancy, position, (cores, body), keep,
                                                 keep_reach))  # fmt: skip
    if result is not None:
        return result, True
    if not holding.size:
        return None, False  # outside every zone and walled in by them: nothing worth flying
    # inside believed zones: it may cross those, and only those, on its way out
    others = keep.copy()
    others[holding] = np.nan
    with occupancy.cores_removed(holding) as without:
        avoid = (without, body)
        sources, costs = _first_cells(occupancy, position, avoid, others, keep_reach)
        result = way_on(avoid, sources, costs)
        if result is not None:
            return result, True
        if len(sources):
            # no way on: leave the zones it is in and hover outside, if that enters no other zone
            lead = escape(
                blocked, sources, costs, cell_m=grid.cell_m, avoid=avoid,
                max_expansions=max_expansions,
            )  # fmt: skip
            if lead is not None:
                return lead, False
    # walled in by other zones too: cross them to the nearest free cell, if it leads on
    sources, costs = _first_cells(occupancy, position, (body, body), None, 0.0)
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
    avoid: tuple[np.ndarray, np.ndarray],
    zones_m: np.ndarray | None,
    zones_max_m: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Cells a drone in a blocked cell may head for first, with their distances in metres.

    A cell centre may be up to half a cell diagonal from the drone, so the first cell is any of
    the 27 around it (its own included) zero in both ``avoid`` grids whose straight segment from
    the drone goes deeper into no believed body (``segment_deepening`` against the body radii)
    and, when ``zones_m`` (clearance + radius per object) is given, into no believed zone
    either (``zones_max_m``: at least every finite one of them). The segments are at most
    three half cell diagonals long, so only the objects whose centres lie within that plus the
    largest radius of the drone are tested: no other can be entered.
    """
    grid = occupancy.grid
    position = np.asarray(position_m, dtype=np.float64)
    reach = 3.0 * grid.margin_m + max(occupancy.max_body_radius_m, zones_max_m)
    return _first_cells_near(
        position, np.array(grid.cell_of(position), dtype=np.int64), float(grid.cell_m),
        avoid[0], avoid[1], occupancy.body_radii, _NO_ZONES if zones_m is None else zones_m,
        zones_m is not None, occupancy.index.arrays, reach,
    )  # fmt: skip


_NO_ZONES = np.full(1, np.nan)


@numba.njit(cache=True)
def _first_cells_near(position, own, cell, avoid, also_avoid, bodies, zones, use_zones, index,
                      reach):  # fmt: skip
    """The cells of ``_first_cells`` (the 27 in x, y, z order) and their distances."""
    starts, order, dims, index_cell, centres = index
    near = near_point(starts, order, dims, index_cell, centres, position, reach)
    nx, ny, nz = avoid.shape
    cells = np.empty((27, 3), dtype=np.int64)
    costs = np.empty(27)
    target = np.empty(3)
    found = 0
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                x, y, z = own[0] + dx, own[1] + dy, own[2] + dz
                if not (0 <= x < nx and 0 <= y < ny and 0 <= z < nz):
                    continue
                if avoid[x, y, z] or also_avoid[x, y, z]:
                    continue
                target[0] = (x + 0.5) * cell
                target[1] = (y + 0.5) * cell
                target[2] = (z + 0.5) * cell
                if segment_deepening_among(position, target, centres, bodies, near) < 0.0:
                    continue
                if use_zones and (
                    segment_deepening_among(position, target, centres, zones, near) < 0.0
                ):
                    continue
                cells[found, 0], cells[found, 1], cells[found, 2] = x, y, z
                e0 = target[0] - position[0]
                e1 = target[1] - position[1]
                e2 = target[2] - position[2]
                costs[found] = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
                found += 1
    return cells[:found].copy(), costs[:found].copy()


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
