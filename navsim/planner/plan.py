"""From a belief occupancy to a flyable waypoint chain: A* on the voxels, then shortening."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numba
import numpy as np

from navsim.geometry import segment_clearance_among, segment_deepening_among
from navsim.planner.grid import FINE_MAX_CELLS, Occupancy, VoxelGrid
from navsim.planner.search import (
    PlanResult,
    Reached,
    astar,
    escape,
    plan_through,
    plan_through_or_reached,
)
from navsim.planner.shorten import blocked_lead, shorten_path
from navsim.spatial import near_point, near_segment

_NONE = np.empty(0, dtype=np.int64)
_NONE.setflags(write=False)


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
        guard_zones: True for a plan on the fine lattice, which may pass within centimetres
            of a believed zone: the tracker's zone guard then watches every segment of it.
        soft_zones: the objects whose believed zones the way out passes inside (its leading
            ``escape_segments``): the tracker's zone guard lets the drone cross those, and only
            those, as the plan does (believed zones are soft on a way out, bodies never).
    """

    waypoints_m: np.ndarray
    grid: PlanResult | None = None
    escape_segments: int = 0
    reaches_goal: bool = True
    guard_zones: bool = False
    soft_zones: np.ndarray = field(default_factory=lambda: _NONE)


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
    fine_cells_m: tuple[float, ...] = (),
) -> Plan | None:
    """Plan from ``position_m`` to ``goal_m`` under the current occupancy, or None if no path.

    The voxel A* on the occupancy's own lattice is tried first. Where it finds nothing (or the
    drone's cell is blocked), the same belief is searched on each lattice of ``fine_cells_m``
    in turn (``Occupancy.refined``), whose inflation keeps the believed zones exactly rather
    than a half cell diagonal beyond them (``_fine_plan``); only where they find nothing
    either does a drone in a blocked cell take a way out (below), and one in a free cell get
    no plan. With a fine lattice of cell h, any path that keeps d > sqrt(R^2 + m^2) - R + m
    outside every believed zone of radius R (m = h sqrt(3) / 2) implies a fine path: every
    point of it is within m of a fine centre, which is then free, and the centres of nearby
    points are 26-adjacent. At h = 0.5 m that is d = 0.47 m for the smallest id zone (3.5 m)
    and less for larger zones. A lattice of more than ``FINE_MAX_CELLS`` cells is not tried.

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
    result = None
    if not inside:
        result = astar(blocked, own, goal_cells, cell_m=grid.cell_m, max_expansions=max_expansions)
    for cell_m in fine_cells_m if result is None else ():
        if math.prod(VoxelGrid(grid.size_m, cell_m).shape) > FINE_MAX_CELLS:
            break
        fine = _fine_plan(occupancy, position, goal, goal_radius_m, centres_m, cell_m,
                          max_expansions, tracking_allowance_m)  # fmt: skip
        if fine is not None:
            return fine
    if inside:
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
    escape_segments, soft = 0, _NONE
    if inside:
        escape_segments = blocked_lead(waypoints, centres_m, blocking, index=occupancy.index,
                                       reach_m=reach, box_m=occupancy.box_m)  # fmt: skip
        soft = crossed_zones(waypoints[: escape_segments + 1], occupancy)
    return Plan(
        waypoints_m=waypoints, grid=result, escape_segments=escape_segments,
        reaches_goal=reaches_goal, soft_zones=soft,
    )  # fmt: skip


def crossed_zones(chain_m: np.ndarray, occupancy: Occupancy) -> np.ndarray:
    """Ascending indices of the believed zones (``Occupancy.zone_radii``) a chain passes inside.

    Those of a way out's leading segments are the zones it was planned to cross: the zones the
    drone is in and, walled in by others, those it must cross to reach the nearest free cell.
    """
    reach = occupancy.max_blocking_radius_m - occupancy.grid.margin_m
    chain = np.ascontiguousarray(chain_m, dtype=np.float64)
    return _crossed(chain, occupancy.zone_radii, occupancy.index.arrays, reach)


@numba.njit(cache=True)
def _crossed(chain, zones, index, reach):
    """The spheres of ``zones`` some segment of ``chain`` passes inside, ascending."""
    starts, order, dims, cell, centres = index
    hit = np.zeros(zones.shape[0], dtype=np.bool_)
    one = np.empty(1, dtype=np.int64)
    for k in range(chain.shape[0] - 1):
        near = near_segment(starts, order, dims, cell, centres, chain[k], chain[k + 1], reach)
        for i in near:
            one[0] = i
            if not hit[i] and segment_clearance_among(chain[k], chain[k + 1], centres, zones,
                                                      one) < 0.0:  # fmt: skip
                hit[i] = True
    return np.flatnonzero(hit)


FINE_GREED = 4.0
"""Heuristic weight of the fine lattice's search (weighted A*): its path is at most four times
the cheapest fine path before shortening, found with a fraction of the expansions. Any path is
found where one exists, so completeness is unchanged."""


def _fine_plan(
    occupancy: Occupancy,
    position: np.ndarray,
    goal: np.ndarray,
    goal_radius_m: float,
    centres_m: np.ndarray,
    cell_m: float,
    max_expansions: int | None,
    allowance_m: float,
) -> Plan | None:
    """A plan on the fine lattice of ``cell_m`` cells, or None where it holds no path.

    The drone joins the lattice at one of the 27 fine cells around it, free, by a segment that
    goes deeper into no believed zone and no body; the steps between free fine centres keep
    every zone radius R exactly (``Occupancy.refined``). A zone the drone is inside (a label
    changed around it, or tracking took it a hair in) is soft, as on a way out, but no deeper:
    for this search its radius is the drone's distance from its centre, and the plan names it
    among its ``soft_zones``. Shortcuts keep the zones plus ``allowance_m``, room for the
    tracker, and consecutive waypoints stay the fallback, so the chain keeps the zones (and so
    the bodies) wherever its start does. The tracker's zone guard watches all of it
    (``guard_zones``).
    """
    grid = VoxelGrid(occupancy.grid.size_m, cell_m)
    zones = occupancy.zone_radii
    zones_max = occupancy.max_blocking_radius_m - occupancy.grid.margin_m
    near = occupancy.index.near_point(position, zones_max)
    distance = np.linalg.norm(occupancy.index.centres_m[near] - position, axis=1)
    with np.errstate(invalid="ignore"):
        inside = distance < zones[near]
    holding = near[inside]
    if holding.size:
        zones = zones.copy()
        zones[holding] = distance[inside] - _SHRINK_M
    # the fine cells' own rule (``Occupancy.refined``), tested at the 27 cells around the drone
    # before the fine grid is brought up to date: a drone that cannot join the lattice costs none
    nodes = np.sqrt(zones * zones + grid.margin_m**2)
    reach = 4.0 * grid.margin_m + max(occupancy.max_body_radius_m, zones_max)
    sources, costs = _first_cells_near(
        position, np.array(grid.cell_of(position), dtype=np.int64), float(cell_m),
        _NO_GRID, _NO_GRID, np.array(grid.shape, dtype=np.int64), True, nodes,
        occupancy.body_radii, zones, True, occupancy.index.arrays, reach,
    )  # fmt: skip
    if not len(sources):
        return None
    aim = (*(float(x) for x in goal), float(goal_radius_m))
    dead_end = occupancy.dead_ends.get(cell_m)
    if dead_end is not None and dead_end.still_closed(nodes, sources, aim):
        return None
    fine = occupancy.refined(cell_m)
    goal_cells = goal_region(fine.grid, goal, goal_radius_m)
    with fine.replaced(holding, nodes[holding]):
        result, reached = plan_through_or_reached(
            fine.counts, sources, costs, goal_cells, cell_m=cell_m,
            max_expansions=max_expansions, greed=FINE_GREED,
        )  # fmt: skip
    if result is None:
        if reached is not None:
            occupancy.dead_ends[cell_m] = DeadEnd(reached, nodes, aim)
        return None
    points = np.vstack([position, fine.grid.centres_of(result.path)])
    # on to the goal point where that keeps the zones; else the chain ends at its goal cell's
    # centre, inside the goal ball (arriving there completes the mission)
    if _keeps(points[-1], goal, occupancy, zones, zones_max):
        points = np.vstack([points, goal])
    roomy = zones + allowance_m
    waypoints = shorten_path(points, centres_m, roomy, index=occupancy.index,
                             reach_m=zones_max + allowance_m, box_m=occupancy.box_m)  # fmt: skip
    return Plan(waypoints_m=waypoints, grid=result, guard_zones=True, soft_zones=holding)


@dataclass(frozen=True)
class DeadEnd:
    """A fine search that ran out of cells: no fine path leaves the region it reached.

    Blocking on a lattice only grows with the radii (a cell is blocked where its centre lies
    within some sphere's node radius), so while no node radius has shrunk, no sphere has gone
    and every source lies in the region reached, a new search from those sources reaches a
    part of that region and no goal cell: it finds nothing either, and need not be run
    (``still_closed``). The region is read from the search's workspace (``Reached``), so the
    shortcut lapses at the next search on that lattice's size anywhere in the process.

    Attributes:
        reached: the cells the search expanded.
        nodes: (N,) the node radius of every sphere it searched under (NaN: none), metres.
        aim: the goal point and goal radius it searched for.
    """

    reached: Reached
    nodes: np.ndarray
    aim: tuple[float, ...]

    def still_closed(self, nodes: np.ndarray, sources: np.ndarray, aim: tuple[float, ...]) -> bool:
        """True when a search under ``nodes`` from ``sources`` to ``aim`` must find no path."""
        if aim != self.aim or nodes.shape != self.nodes.shape:
            return False
        with np.errstate(invalid="ignore"):
            kept = np.isnan(self.nodes) | (nodes >= self.nodes)
        return bool(kept.all()) and self.reached.holds(sources)


_SHRINK_M = 1e-6
"""How far inside the drone a zone holding it is drawn for a fine search (so it starts free)."""


def _keeps(a: np.ndarray, b: np.ndarray, occupancy: Occupancy, zones: np.ndarray,
           reach: float) -> bool:  # fmt: skip
    """True when the segment a-b keeps every believed zone radius (clearance >= 0)."""
    near = occupancy.index.near_segment(a, b, reach)
    return bool(segment_clearance_among(a, b, occupancy.index.centres_m, zones, near) >= 0.0)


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
        avoid[0], avoid[1], np.array(grid.shape, dtype=np.int64), False, _NO_ZONES,
        occupancy.body_radii,
        _NO_ZONES if zones_m is None else zones_m, zones_m is not None, occupancy.index.arrays,
        reach,
    )  # fmt: skip


_NO_ZONES = np.full(1, np.nan)
_NO_GRID = np.zeros((1, 1, 1), dtype=np.bool_)


@numba.njit(cache=True)
def _first_cells_near(position, own, cell, avoid, also_avoid, shape, use_nodes, nodes, bodies,
                      zones, use_zones, index, reach):  # fmt: skip
    """The cells of ``_first_cells`` (the 27 in x, y, z order) and their distances.

    With ``use_nodes`` a cell is avoided where its centre lies within a sphere's ``nodes``
    radius (the rule of ``_add_ball``, over the nearby spheres), instead of where ``avoid`` or
    ``also_avoid`` is nonzero.
    """
    starts, order, dims, index_cell, centres = index
    near = near_point(starts, order, dims, index_cell, centres, position, reach)
    nx, ny, nz = shape[0], shape[1], shape[2]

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
                target[0] = (x + 0.5) * cell
                target[1] = (y + 0.5) * cell
                target[2] = (z + 0.5) * cell
                if use_nodes:
                    if _inside_any(x, y, z, cell, centres, nodes, near):
                        continue
                elif avoid[x, y, z] or also_avoid[x, y, z]:
                    continue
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


@numba.njit(cache=True)
def _inside_any(x, y, z, cell, centres, radii, among):
    """True where the centre of cell (x, y, z) lies within a sphere of ``among`` (as _add_ball)."""
    for n in range(among.shape[0]):
        i = among[n]
        r = radii[i]
        if not r == r:
            continue
        dx = (x + 0.5) * cell - centres[i, 0]
        dy = (y + 0.5) * cell - centres[i, 1]
        dz = (z + 0.5) * cell - centres[i, 2]
        if dx * dx + dy * dy + dz * dz <= r * r:
            return True
    return False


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
