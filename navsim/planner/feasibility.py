"""Whether spheres leave a path from a point to the goal ball: shown, refuted, or undecided.

The free space F is the volume box minus a set of closed spheres (for the ground truth: every
true zone, centre radius = zone + object radius, grown by a margin). ``decide`` answers with
proof either way, independently of the planner's occupancy rules:

- **feasible**, with a witness: an explicit polyline from the start to a point of the goal ball
  whose every segment is checked exactly (closest point of the segment to every centre) against
  every sphere, and whose points lie in the box;
- **infeasible**, with an outer bound: a grid on which a cell is dropped only when one sphere
  covers all of it (its farthest corner strictly inside), so the kept cells cover F; a path in
  F visits only kept, 26-adjacent cells, so a start whose component of kept cells meets no cell
  touching the goal ball has none;
- **undecided** when neither holds at the finest cell tried.

The witness comes from a lattice search: a node is a cell centre at least sqrt(R^2 + m^2) from
every centre (R its radius, m half a cell diagonal), so the straight step between two nodes (at
most a cell diagonal long) keeps R from every centre; the start joins the lattice by a segment
tested exactly, and the nodes are shortened by exact line of sight. Each level halves the cell,
and searches only the cells that the previous level's outer bound left reachable from the start:
no path can leave them, so the refinement is spent where the answer is still open.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from navsim.planner.check.space import TOLERANCE_M, FreeSpace
from navsim.planner.grid import FINE_MAX_CELLS, _add_ball_quiet
from navsim.planner.search import plan_through
from navsim.planner.shorten import shorten_path

DEFAULT_CELLS_M = (2.0, 1.0, 0.5)
"""Cells tried in turn, each half the last (default): the planner's three lattices. A 0.25 m
level decides about one world in a hundred more at the paper's densities, at about two seconds
for each world it still leaves undecided (its witness search exhausts some six million cells)."""


@dataclass(frozen=True)
class Feasibility:
    """The answer of ``decide``.

    Attributes:
        feasible: True (a witness), False (an outer bound with no connection), None (undecided
            at the finest cell tried).
        witness_m: (K, 3) the witness polyline from the start into the goal ball; None unless
            feasible.
        cell_m: the cell at which the answer was found (the finest tried when undecided).
    """

    feasible: bool | None
    witness_m: np.ndarray | None
    cell_m: float

    @property
    def length_m(self) -> float | None:
        """The witness's length in metres (None without one)."""
        if self.witness_m is None:
            return None
        return float(np.linalg.norm(np.diff(self.witness_m, axis=0), axis=1).sum())


def decide(
    size_m: tuple[float, float, float],
    centres_m: np.ndarray,
    radii_m: np.ndarray,
    start_m: np.ndarray,
    goal_m: np.ndarray,
    goal_radius_m: float,
    *,
    cells_m: tuple[float, ...] = DEFAULT_CELLS_M,
) -> Feasibility:
    """Decide whether F (the box minus the spheres) joins ``start_m`` to the goal ball.

    Args:
        size_m: the box [0, size] per axis, metres.
        centres_m: (N, 3) sphere centres.
        radii_m: (N,) sphere radii (NaN: no sphere); a point on a surface is free.
        start_m: where the path starts.
        goal_m: the goal point; the path ends anywhere within ``goal_radius_m`` of it.
        goal_radius_m: radius of the goal ball.
        cells_m: cell edges tried in turn, coarse to fine, each an integer fraction of the last.

    Returns:
        The verdict with its witness; see the module docstring for what each answer proves.
    """
    feasible, witness, cell = _levels(*_problem(size_m, centres_m, radii_m, start_m, goal_m),
                                      goal_radius_m, cells_m, witness=True)  # fmt: skip
    return Feasibility(feasible, witness, cell)


def proven_disconnected(
    size_m: tuple[float, float, float],
    centres_m: np.ndarray,
    radii_m: np.ndarray,
    start_m: np.ndarray,
    goal_m: np.ndarray,
    goal_radius_m: float,
    *,
    cells_m: tuple[float, ...] = DEFAULT_CELLS_M,
) -> bool:
    """True when the outer bound proves that F holds no path (``decide`` without witnesses).

    Arguments as for ``decide``; False means not proven (a path may or may not exist).
    """
    problem = _problem(size_m, centres_m, radii_m, start_m, goal_m)
    return _levels(*problem, goal_radius_m, cells_m, witness=False)[0] is False


def _problem(size_m, centres_m, radii_m, start_m, goal_m) -> tuple:
    """(free space, start, goal) as the levels take them."""
    free = FreeSpace.from_belief(size_m, centres_m, radii_m)
    return free, np.asarray(start_m, dtype=np.float64), np.asarray(goal_m, dtype=np.float64)


@dataclass(frozen=True)
class _Window:
    """The cells of one level still in question: a box of them, and a mask within it.

    Attributes:
        cell: the level's cell edge, metres.
        origin: (3,) index of the box's first cell in the level's whole grid.
        shape: cells of the box per axis.
        allowed: bool mask over the box (None: all of it).
    """

    cell: float
    origin: np.ndarray
    shape: tuple[int, int, int]
    allowed: np.ndarray | None

    @property
    def offset_m(self) -> np.ndarray:
        """Where the box's first cell starts, metres."""
        return self.origin * self.cell


def _levels(free, start, goal, goal_radius, cells_m, *, witness):
    """(verdict, witness or None, cell) of ``decide``; witnesses searched only if asked."""
    if not free.contains(start):
        return False, None, float(cells_m[0])
    window = _Window(float(cells_m[0]), np.zeros(3, dtype=np.int64),
                     _grid_shape(free.size_m, cells_m[0]), None)  # fmt: skip
    for level, cell in enumerate(cells_m):
        if witness:
            found = _witness(free, start, goal, goal_radius, window)
            if found is not None:
                return True, found, float(cell)
        reachable = _outer_component(free, start, goal, goal_radius, window)
        if reachable is None:
            return False, None, float(cell)
        if level + 1 < len(cells_m):
            window = _finer(window, reachable, float(cells_m[level + 1]), free.size_m)
            if math.prod(window.shape) > FINE_MAX_CELLS:
                break  # the next level costs more than a proof is worth: undecided
    return None, None, float(cells_m[-1])


def _grid_shape(size_m, cell) -> tuple[int, int, int]:
    return tuple(max(1, math.ceil(s / cell - 1e-9)) for s in size_m)


def _finer(window: _Window, reachable: np.ndarray, cell: float, size_m) -> _Window:
    """The next level's window: the box of the reachable cells, each split ``ratio`` ways."""
    ratio = int(round(window.cell / cell))
    held = np.argwhere(reachable)
    lo, hi = held.min(axis=0), held.max(axis=0) + 1
    whole = np.array(_grid_shape(size_m, cell))
    origin = (window.origin + lo) * ratio
    shape = tuple(int(v) for v in np.minimum((hi - lo) * ratio, whole - origin))
    up = reachable[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
    up = up.repeat(ratio, 0).repeat(ratio, 1).repeat(ratio, 2)
    return _Window(
        cell, origin, shape, np.ascontiguousarray(up[: shape[0], : shape[1], : shape[2]])
    )


def witness_ok(free: FreeSpace, witness_m: np.ndarray, goal_m: np.ndarray, goal_radius_m: float,
               start_m: np.ndarray) -> bool:  # fmt: skip
    """The exact check of a witness: starts at the start, ends in the goal ball, stays in F."""
    points = np.asarray(witness_m, dtype=float)
    if not np.array_equal(points[0], np.asarray(start_m, dtype=float)):
        return False
    if np.linalg.norm(points[-1] - np.asarray(goal_m, dtype=float)) > goal_radius_m:
        return False
    if not all(free.in_box(p) for p in points):
        return False
    return all(free.segment_gap(a, b)[0] >= -TOLERANCE_M for a, b in zip(points[:-1], points[1:]))


def smallest_gap_m(witness_m: np.ndarray, centres_m: np.ndarray, radii_m: np.ndarray) -> float:
    """The smallest distance from the polyline to a sphere's surface (inf with no sphere)."""
    free = FreeSpace.from_belief((np.inf,) * 3, centres_m, radii_m)
    points = np.asarray(witness_m, dtype=float)
    if len(points) == 1:
        return free.point_gap(points[0])[0]
    return min(free.segment_gap(a, b)[0] for a, b in zip(points[:-1], points[1:]))


def spheres_outside(
    position_m: np.ndarray, centres_m: np.ndarray, radii_m: np.ndarray, margin_m: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """The spheres (grown by ``margin_m``) as seen from a point that may lie inside some of them.

    A sphere holding the point is shrunk to pass just outside it, so a path may start there
    and leave outward, but go no deeper; spheres without a radius (NaN) are dropped. Returns
    (centres, radii).
    """
    radii = np.asarray(radii_m, dtype=float) + margin_m
    keep = np.flatnonzero(~np.isnan(radii))
    centres = np.asarray(centres_m, dtype=float)[keep].reshape(-1, 3)
    distance = np.linalg.norm(centres - np.asarray(position_m, dtype=float), axis=1)
    return centres, np.minimum(radii[keep], distance - 2 * TOLERANCE_M)


def _local_cell(point, window: _Window) -> np.ndarray:
    """The window cell holding a point (clipped into the window)."""
    local = np.floor((point - window.offset_m) / window.cell).astype(np.int64)
    return np.clip(local, 0, np.array(window.shape) - 1)


def _witness(free, start, goal, goal_radius, window: _Window) -> np.ndarray | None:
    """A witness from the lattice of the window's cells, or None."""
    cell, offset, shape = window.cell, window.offset_m, window.shape
    half = 0.5 * math.sqrt(3.0) * cell
    blocked = _near_cells(shape, cell, free.centres_m - offset,
                          np.sqrt(free.radii_m**2 + half * half))  # fmt: skip
    if window.allowed is not None:
        blocked |= ~window.allowed
    span = np.arange(-1, 2)
    around = _local_cell(start, window) + np.stack(
        np.meshgrid(span, span, span, indexing="ij"), -1
    ).reshape(-1, 3)
    around = around[np.all((around >= 0) & (around < shape), axis=1)]
    around = around[~blocked[tuple(around.T)]]
    centres = (around + 0.5) * cell + offset
    joins = np.array([free.segment_gap(start, c)[0] >= 0.0 for c in centres], dtype=bool)
    sources, costs = around[joins], np.linalg.norm(centres[joins] - start, axis=1)
    goals = _goal_cells(window, goal, goal_radius, touching=False)
    goals = goals[~blocked[tuple(goals.T)]] if len(goals) else goals
    if not len(sources) or not len(goals):
        return None
    result = plan_through(blocked, sources, costs, goals, cell_m=cell, avoid=blocked)
    if result is None:
        return None
    nodes = np.vstack([start, (result.path + 0.5) * cell + offset])
    # on to the goal point itself where that keeps the spheres (the last node lies in the goal
    # ball); the lattice's promise is checked: a witness is kept only if it passes the exact test
    for points in (np.vstack([nodes, goal]), nodes):
        witness = shorten_path(points, free.centres_m, free.radii_m)
        if witness_ok(free, witness, goal, goal_radius, start):
            return witness
    return None


def _goal_cells(window: _Window, goal, goal_radius, *, touching: bool) -> np.ndarray:
    """(K, 3) window cells whose centres lie in the goal ball, or (``touching``) that meet it."""
    cell, offset = window.cell, window.offset_m
    lo = np.maximum(np.floor((goal - goal_radius - offset) / cell).astype(np.int64), 0)
    hi = np.minimum(np.floor((goal + goal_radius - offset) / cell).astype(np.int64),
                    np.array(window.shape) - 1)  # fmt: skip
    if np.any(hi < lo):
        return np.zeros((0, 3), dtype=np.int64)
    axes = [np.arange(a, b + 1) for a, b in zip(lo, hi)]
    cells = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    if touching:
        nearest = np.clip(goal, cells * cell + offset, (cells + 1) * cell + offset)
        return cells[np.linalg.norm(nearest - goal, axis=1) <= goal_radius + TOLERANCE_M]
    return cells[np.linalg.norm((cells + 0.5) * cell + offset - goal, axis=1) <= goal_radius]


def _outer_component(free, start, goal, goal_radius, window: _Window) -> np.ndarray | None:
    """The window's kept cells reachable from the start; None when none touches the goal ball.

    A cell is dropped when one sphere covers it (``_covered_cells``) or it lies outside the
    window's mask (unreachable at a coarser level).
    """
    kept = ~_covered_cells(window.shape, window.cell, free.centres_m - window.offset_m,
                           free.radii_m)  # fmt: skip
    if window.allowed is not None:
        kept &= window.allowed
    own = _local_cell(start, window)
    if not kept[tuple(own)]:
        return None
    reachable = _flood(kept, np.ravel_multi_index(tuple(own), window.shape))
    touching = _goal_cells(window, goal, goal_radius, touching=True)
    if not len(touching) or not reachable[tuple(touching.T)].any():
        return None
    return reachable


@numba.njit(cache=True)
def _flood(kept, start):
    """The cells of ``kept`` 26-connected to the flat cell ``start`` (breadth first)."""
    nx, ny, nz = kept.shape
    flat = kept.ravel()
    reached = np.zeros(flat.shape[0], dtype=np.bool_)
    queue = np.empty(flat.shape[0], dtype=np.int64)
    reached[start] = True
    queue[0] = start
    head, tail = 0, 1
    while head < tail:
        node = queue[head]
        head += 1
        x, y, z = node // (ny * nz), (node // nz) % ny, node % nz
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dz in (-1, 0, 1):
                    cx, cy, cz = x + dx, y + dy, z + dz
                    if 0 <= cx < nx and 0 <= cy < ny and 0 <= cz < nz:
                        nb = (cx * ny + cy) * nz + cz
                        if flat[nb] and not reached[nb]:
                            reached[nb] = True
                            queue[tail] = nb
                            tail += 1
    return reached.reshape(kept.shape)


def _near_cells(shape, cell, centres, radii) -> np.ndarray:
    """Cells whose centres lie within (<=) the radius of some sphere (the occupancy's rule)."""
    counts = np.zeros(shape, dtype=np.uint32)
    for (x, y, z), r in zip(centres, radii):
        _add_ball_quiet(counts, x, y, z, r, 1, cell)
    return counts > 0


@numba.njit(cache=True)
def _covered_cells(shape, cell, centres, radii):
    """Cells lying wholly inside one sphere: their farthest corner strictly inside it."""
    out = np.zeros((shape[0], shape[1], shape[2]), dtype=np.bool_)
    for s in range(centres.shape[0]):
        r = radii[s]
        lo = np.empty(3, dtype=np.int64)
        hi = np.empty(3, dtype=np.int64)
        for a in range(3):
            lo[a] = max(0, int(math.floor((centres[s, a] - r) / cell)))
            hi[a] = min(shape[a] - 1, int(math.floor((centres[s, a] + r) / cell)))
        limit = (r - TOLERANCE_M) ** 2
        for i in range(lo[0], hi[0] + 1):
            dx = max(abs(i * cell - centres[s, 0]), abs((i + 1) * cell - centres[s, 0]))
            for j in range(lo[1], hi[1] + 1):
                dy = max(abs(j * cell - centres[s, 1]), abs((j + 1) * cell - centres[s, 1]))
                for k in range(lo[2], hi[2] + 1):
                    dz = max(abs(k * cell - centres[s, 2]), abs((k + 1) * cell - centres[s, 2]))
                    if dx * dx + dy * dy + dz * dz < limit:
                        out[i, j, k] = True
    return out
