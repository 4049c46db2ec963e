"""A* on a 26-connected voxel grid, compiled with numba.

Step costs are Euclidean (1, sqrt 2 or sqrt 3 cells). The heuristic is the 3-D octile distance,
the exact cost of the grid path on an empty grid: admissible and consistent, and tighter than
the straight-line distance, so every cell is expanded at most once and the first time the goal
is popped its cost is optimal. Ties on f are broken toward larger g (deeper nodes), then toward
the lower cell index, so results are deterministic.

When the start cell is blocked, the search first leaves the blocked region by the cheapest way
out (Dijkstra through blocked cells to the nearest free cell) and plans from there. The search
knows nothing of the simulator: a grid in (bool, or the occupancy's unsigned counts: nonzero is
blocked), a ``PlanResult`` or ``None`` out, bounded by a number of expansions, never by time.
Every plan is searched from scratch: a replan in a kilometre world expands about as many cells
as its path has, so there is little for an incremental search to save
(docs/how-to/kilometre-worlds.md).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numba
import numpy as np

from navsim.planner.grid import lazy_zeros

SQRT2 = math.sqrt(2.0)
SQRT3 = math.sqrt(3.0)


@dataclass(frozen=True)
class PlanResult:
    """A grid path.

    Attributes:
        path: (K, 3) int cell indices from the start cell to the goal cell inclusive.
        cost: path length in metres (cells times ``cell_m``), escape leg included.
        expansions: cells expanded (escape and A* phases together).
        escape_cells: how many leading cells of ``path`` are blocked (the way out), 0 if none.
    """

    path: np.ndarray
    cost: float
    expansions: int
    escape_cells: int = 0

    def followed_by(self, rest: PlanResult) -> PlanResult:
        """This leg, then ``rest`` starting from this leg's last cell."""
        return PlanResult(
            path=np.vstack([self.path[:-1], rest.path]),
            cost=self.cost + rest.cost,
            expansions=self.expansions + rest.expansions,
            escape_cells=self.escape_cells,
        )


def _neighbour_table() -> tuple[np.ndarray, np.ndarray]:
    offsets = np.array(
        [
            (dx, dy, dz)
            for dx in (-1, 0, 1)
            for dy in (-1, 0, 1)
            for dz in (-1, 0, 1)
            if (dx, dy, dz) != (0, 0, 0)
        ],
        dtype=np.int64,
    )
    return offsets, np.sqrt((offsets**2).sum(axis=1)).astype(np.float64)


_OFFSETS, _STEP_COSTS = _neighbour_table()


@numba.njit(cache=True, inline="always")
def _octile(x: int, y: int, z: int, gx: int, gy: int, gz: int) -> float:
    a, b, c = abs(x - gx), abs(y - gy), abs(z - gz)
    if a < b:
        a, b = b, a
    if b < c:
        b, c = c, b
    if a < b:
        a, b = b, a
    return SQRT3 * c + SQRT2 * (b - c) + (a - b)


@numba.njit(cache=True, inline="always")
def _before(f1, g1, n1, f2, g2, n2) -> bool:
    """Heap order: lower f, then larger g (deeper), then lower cell index."""
    if f1 != f2:
        return f1 < f2
    if g1 != g2:
        return g1 > g2
    return n1 < n2


@numba.njit(cache=True)
def _sift_up(hf, hg, hn, where, k, f, g, node):
    """Place (f, g, node) at heap slot k or above; keys live in the heap for locality."""
    while k > 0:
        up = (k - 1) >> 1
        if not _before(f, g, node, hf[up], hg[up], hn[up]):
            break
        hf[k], hg[k], hn[k] = hf[up], hg[up], hn[up]
        where[hn[k]] = k
        k = up
    hf[k], hg[k], hn[k] = f, g, node
    where[node] = k


@numba.njit(cache=True)
def _pop(hf, hg, hn, where, size):
    """Remove the root of a heap of ``size`` entries; returns (node, g, new size)."""
    node, g_node = hn[0], hg[0]
    where[node] = -1
    size -= 1
    if size > 0:
        f, g, last = hf[size], hg[size], hn[size]
        k = 0
        while True:
            child = 2 * k + 1
            if child >= size:
                break
            right = child + 1
            if right < size and _before(
                hf[right], hg[right], hn[right], hf[child], hg[child], hn[child]
            ):
                child = right
            if not _before(hf[child], hg[child], hn[child], f, g, last):
                break
            hf[k], hg[k], hn[k] = hf[child], hg[child], hn[child]
            where[hn[k]] = k
            k = child
        hf[k], hg[k], hn[k] = f, g, last
        where[last] = k
    return node, g_node, size


@numba.njit(cache=True)
def _offer(ws_g, parent, seen, where, hf, hg, hn, call, size, node, cost, key, came_from):
    """Offer a source ``node`` the cost ``cost`` (heap key ``key``); returns the heap size."""
    if seen[node] != call:
        seen[node] = call
        ws_g[node] = cost
        parent[node] = came_from
        _sift_up(hf, hg, hn, where, size, key, cost, node)
        return size + 1
    if cost < ws_g[node] and where[node] >= 0:
        ws_g[node] = cost
        parent[node] = came_from
        _sift_up(hf, hg, hn, where, where[node], key, cost, node)
    return size


@numba.njit(cache=True, inline="always")
def _to_box(v: int, lo: int, hi: int) -> int:
    if v < lo:
        return lo
    if v > hi:
        return hi
    return v


@numba.njit(cache=True)
def _search(blocked, avoid, also_avoid, weight, greed, starts, start_g, goals, offsets,
            step_costs, max_expansions, ws_g, parent, seen, closed, where, hf, hg, hn,
            call):  # fmt: skip
    """A* over flat cell indices from ``starts`` to the nearest of ``goals`` through free cells.

    ``start_g`` are the starts' initial costs in cells (all zero for a plain search). A start
    may be blocked: from a blocked cell the search may step into any cell that is zero in both
    ``avoid`` and ``also_avoid``, at ``weight`` times the step's length, and from a free cell
    only into free cells, so a path leaves the blocked region once and never re-enters it (a
    way out, then the rest).
    With free starts this is plain A* through free cells. ``greed`` >= 1 weighs the heuristic
    in the heap key (weighted A*: a path at most ``greed`` times the cheapest, found with far
    fewer expansions where obstacles stand in the way; 1 is plain A*).
    The heuristic is the octile distance to the bounding box of the goal cells: a distance to
    a fixed set, so admissible and consistent, and exact for a single goal. The workspace
    arrays are reused across calls: an entry is valid only where ``seen`` (or ``closed``)
    equals ``call``, so a call costs nothing to reset. The heap is indexed (each cell at most
    once, decrease-key on improvement). Returns (goal reached or -1, cost in cells, expansions).
    """
    nx, ny, nz = blocked.shape
    flat = blocked.ravel()
    keep_out = avoid.ravel()
    keep_out_too = also_avoid.ravel()
    deltas = (offsets[:, 0] * ny + offsets[:, 1]) * nz + offsets[:, 2]
    x0, y0, z0 = nx, ny, nz
    x1 = y1 = z1 = -1
    for goal in goals:
        gx, gy, gz = goal // (ny * nz), (goal // nz) % ny, goal % nz
        x0, x1 = min(x0, gx), max(x1, gx)
        y0, y1 = min(y0, gy), max(y1, gy)
        z0, z1 = min(z0, gz), max(z1, gz)
    size = 0
    for i in range(starts.shape[0]):
        start = starts[i]
        sx, sy, sz = start // (ny * nz), (start // nz) % ny, start % nz
        h0 = _octile(sx, sy, sz, _to_box(sx, x0, x1), _to_box(sy, y0, y1), _to_box(sz, z0, z1))
        size = _offer(ws_g, parent, seen, where, hf, hg, hn, call, size, start, start_g[i],
                      start_g[i] + greed * h0, -1)  # fmt: skip
    expansions = 0
    while size > 0:
        node, g_node, size = _pop(hf, hg, hn, where, size)
        closed[node] = call
        x, y, z = node // (ny * nz), (node // nz) % ny, node % nz
        if x0 <= x <= x1 and y0 <= y <= y1 and z0 <= z <= z1:
            for goal in goals:
                if node == goal:
                    return node, g_node, expansions
        if expansions >= max_expansions:
            break
        expansions += 1
        interior = 0 < x < nx - 1 and 0 < y < ny - 1 and 0 < z < nz - 1
        leaving = flat[node]
        for k in range(offsets.shape[0]):
            cx, cy, cz = x + offsets[k, 0], y + offsets[k, 1], z + offsets[k, 2]
            if not interior and (cx < 0 or cy < 0 or cz < 0 or cx >= nx or cy >= ny or cz >= nz):
                continue
            nb = node + deltas[k]
            if closed[nb] == call:
                continue
            if leaving:
                if keep_out[nb] or keep_out_too[nb]:
                    continue
                cost = g_node + weight * step_costs[k]
            else:
                if flat[nb]:
                    continue
                cost = g_node + step_costs[k]
            fresh = seen[nb] != call
            if fresh or cost < ws_g[nb]:
                h = _octile(cx, cy, cz, _to_box(cx, x0, x1), _to_box(cy, y0, y1),
                            _to_box(cz, z0, z1))  # fmt: skip
                ws_g[nb] = cost
                parent[nb] = node
                if fresh:
                    seen[nb] = call
                    _sift_up(hf, hg, hn, where, size, cost + greed * h, cost, nb)
                    size += 1
                else:
                    _sift_up(hf, hg, hn, where, where[nb], cost + greed * h, cost, nb)
    return -1, np.inf, expansions


@numba.njit(cache=True)
def _escape(blocked, avoid, also_avoid, sources, source_g, offsets, step_costs, max_expansions,
            ws_g, parent, seen, closed, where, hf, hg, hn, call):  # fmt: skip
    """Dijkstra from several sources through blocked cells until a free cell is popped.

    Cells nonzero in ``avoid`` or ``also_avoid`` are never entered. ``source_g`` are the
    sources' initial costs in cells. Returns (first exit or -1, its cost in cells,
    expansions); sources have parent -1.
    """
    nx, ny, nz = blocked.shape
    flat = blocked.ravel()
    keep_out = avoid.ravel()
    keep_out_too = also_avoid.ravel()
    deltas = (offsets[:, 0] * ny + offsets[:, 1]) * nz + offsets[:, 2]
    size = 0
    for k in range(sources.shape[0]):
        size = _offer(ws_g, parent, seen, where, hf, hg, hn, call, size, sources[k],
                      source_g[k], source_g[k], -1)  # fmt: skip
    expansions = 0
    while size > 0:
        node, g_node, size = _pop(hf, hg, hn, where, size)
        closed[node] = call
        if not flat[node]:
            return node, g_node, expansions
        if expansions >= max_expansions:
            break
        expansions += 1
        x, y, z = node // (ny * nz), (node // nz) % ny, node % nz
        interior = 0 < x < nx - 1 and 0 < y < ny - 1 and 0 < z < nz - 1
        for k in range(offsets.shape[0]):
            cx, cy, cz = x + offsets[k, 0], y + offsets[k, 1], z + offsets[k, 2]
            if not interior and (cx < 0 or cy < 0 or cz < 0 or cx >= nx or cy >= ny or cz >= nz):
                continue
            nb = node + deltas[k]
            if closed[nb] == call or keep_out[nb] or keep_out_too[nb]:
                continue
            cost = g_node + step_costs[k]
            fresh = seen[nb] != call
            if fresh or cost < ws_g[nb]:
                ws_g[nb] = cost
                parent[nb] = node
                if fresh:
                    seen[nb] = call
                    _sift_up(hf, hg, hn, where, size, cost, cost, nb)
                    size += 1
                else:
                    _sift_up(hf, hg, hn, where, where[nb], cost, cost, nb)
    return -1, np.inf, expansions


@numba.njit(cache=True)
def _trace(parent, end):
    length = 1
    node = end
    while parent[node] >= 0:
        node = parent[node]
        length += 1
    out = np.empty(length, dtype=np.int64)
    node = end
    for k in range(length - 1, -1, -1):
        out[k] = node
        node = parent[node]
    return out


class _Workspace:
    """Search arrays for one grid size, allocated once per process and reused by every call.

    ``call`` stamps which entries belong to the current search, so a call costs nothing to
    reset. The indexed heap holds each cell at most once. The arrays are as large as the grid
    but committed only where a search writes (``navsim.planner.grid.lazy_zeros``): 44 bytes
    per cell a search reaches (g and the two heap keys 8 each, parent, stamps, heap position
    and heap cell 4 each), nothing for the others.
    """

    bytes_per_cell = 3 * 8 + 5 * 4

    def __init__(self, n_cells: int) -> None:
        if n_cells >= np.iinfo(np.int32).max:
            raise ValueError(f"a grid of {n_cells:,} cells is more than a search can index")
        self.g = lazy_zeros(n_cells, np.float64)
        self.parent = lazy_zeros(n_cells, np.int32)
        self.seen = lazy_zeros(n_cells, np.int32)
        self.closed = lazy_zeros(n_cells, np.int32)
        self.where = lazy_zeros(n_cells, np.int32)
        self.hf = lazy_zeros(n_cells, np.float64)
        self.hg = lazy_zeros(n_cells, np.float64)
        self.hn = lazy_zeros(n_cells, np.int32)
        self.call = 0

    def next_call(self) -> int:
        self.call += 1
        return self.call

    def arrays(self) -> tuple:
        return self.g, self.parent, self.seen, self.closed, self.where, self.hf, self.hg, self.hn


_WORKSPACES: dict[tuple[int, int], _Workspace] = {}


_SIZES_KEPT = 3
"""Grid sizes whose workspaces a slot keeps: the planner's two lattices, and one more."""


def _workspace(n_cells: int, slot: int = 0) -> _Workspace:
    """Slot 0 serves A*, slot 1 the way out, so a combined plan can trace both legs.

    Each slot keeps the workspaces of the last ``_SIZES_KEPT`` grid sizes it served (a planner
    that falls back to its fine lattice alternates between two): a process that moves on to
    other grid sizes gives the oldest arrays back.
    """
    key = (n_cells, slot)
    ws = _WORKSPACES.pop(key, None)
    if ws is None:
        same_slot = [k for k in _WORKSPACES if k[1] == slot]
        for old in same_slot[: max(0, len(same_slot) - _SIZES_KEPT + 1)]:
            del _WORKSPACES[old]
        ws = _Workspace(n_cells)
    _WORKSPACES[key] = ws  # most recently used last
    return ws


def _check_grid(blocked: np.ndarray) -> np.ndarray:
    """A 3-D C-contiguous bool or unsigned-count grid (nonzero: blocked), copied only if needed."""
    blocked = np.asarray(blocked)
    if blocked.dtype not in (np.bool_, np.uint8, np.uint16, np.uint32):
        blocked = blocked.astype(np.bool_)
    blocked = np.ascontiguousarray(blocked)
    if blocked.ndim != 3:
        raise ValueError(f"blocked must be a 3-D array, got shape {blocked.shape}")
    return blocked


def _flat(cell, shape: tuple[int, ...], name: str) -> int:
    if len(cell) != 3 or any(not 0 <= c < s for c, s in zip(cell, shape)):
        raise ValueError(f"{name} cell {tuple(cell)} is outside the grid {shape}")
    return (int(cell[0]) * shape[1] + int(cell[1])) * shape[2] + int(cell[2])


def _flat_many(cells: np.ndarray, shape: tuple[int, ...], name: str) -> np.ndarray:
    """(K, 3) cells -> (K,) flat indices; a cell outside the grid is an error naming it."""
    rows = np.ascontiguousarray(cells, dtype=np.int64).reshape(-1, 3)
    flat = _flat_rows(rows, shape[0], shape[1], shape[2])
    if flat.size and flat.min() < 0:
        bad = rows[int(np.argmin(flat))]
        raise ValueError(f"{name} cell {tuple(int(c) for c in bad)} is outside the grid {shape}")
    return flat


@numba.njit(cache=True)
def _flat_rows(rows, nx, ny, nz):
    """Flat index per (x, y, z) row, -1 for a row outside the grid."""
    out = np.empty(rows.shape[0], dtype=np.int64)
    for k in range(rows.shape[0]):
        x, y, z = rows[k, 0], rows[k, 1], rows[k, 2]
        if 0 <= x < nx and 0 <= y < ny and 0 <= z < nz:
            out[k] = (x * ny + y) * nz + z
        else:
            out[k] = -1
    return out


@numba.njit(cache=True)
def _cells_of(flat, ny, nz):
    out = np.empty((flat.shape[0], 3), dtype=np.int64)
    for i in range(flat.shape[0]):
        f = flat[i]
        out[i, 0] = f // (ny * nz)
        out[i, 1] = (f // nz) % ny
        out[i, 2] = f % nz
    return out


def _free_goals(blocked: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Flat indices of the goal cells that are free (a blocked goal cannot be reached)."""
    goals = _flat_many(goal, blocked.shape, "goal")
    return goals[blocked.flat[goals] == 0]


@functools.lru_cache(maxsize=8)
def _no_avoid(shape: tuple[int, ...]) -> np.ndarray:
    mask = np.zeros(shape, dtype=np.bool_)
    mask.setflags(write=False)
    return mask


def _avoid_masks(
    avoid: np.ndarray | tuple[np.ndarray, ...] | None, shape: tuple[int, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """Two grids whose nonzero cells are avoided: ``avoid``, or both of a pair (their union)."""
    if avoid is None:
        return _no_avoid(shape), _no_avoid(shape)
    masks = [_check_grid(a) for a in (avoid if isinstance(avoid, tuple) else (avoid,))]
    if len(masks) not in (1, 2):
        raise ValueError(f"avoid must be one grid or a pair, got {len(masks)}")
    for mask in masks:
        if mask.shape != shape:
            raise ValueError(f"avoid must have the grid's shape {shape}, got {mask.shape}")
    return masks[0], masks[-1]


def _cells(flat: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """Flat indices -> (K, 3) int cell indices."""
    return _cells_of(flat, shape[1], shape[2])


def escape(
    blocked: np.ndarray,
    sources: np.ndarray,
    source_costs: np.ndarray,
    *,
    cell_m: float = 1.0,
    avoid: np.ndarray | tuple[np.ndarray, np.ndarray] | None = None,
    max_expansions: int | None = None,
) -> PlanResult | None:
    """The cheapest way from any source cell out of the blocked region.

    Args:
        blocked: (nx, ny, nz) occupancy: bool, or unsigned counts (nonzero: blocked).
        sources: (K, 3) candidate first cells.
        source_costs: (K,) cost of reaching each source, in metres.
        cell_m: cell edge length in metres.
        avoid: optional (nx, ny, nz) grid, or a pair of them: cells nonzero in any the way out
            must not enter (e.g. cells whose centres lie inside a believed zone itself);
            default none.
        max_expansions: search budget (default: one per cell).

    Returns:
        Path from a source to the first free cell (inclusive), its cost in metres including the
        source's cost, and ``escape_cells`` = path length - 1; or None when no way out exists.
    """
    blocked = _check_grid(blocked)
    shape = blocked.shape
    flat_sources = _flat_many(sources, shape, "source")
    keep_out, keep_out_too = _avoid_masks(avoid, shape)
    ws = _workspace(blocked.size, 1)
    exit_cell, cost, used = _escape(
        blocked,
        keep_out,
        keep_out_too,
        flat_sources,
        np.asarray(source_costs, dtype=np.float64) / cell_m,
        _OFFSETS,
        _STEP_COSTS,
        blocked.size if max_expansions is None else int(max_expansions),
        *ws.arrays(),
        ws.next_call(),
    )
    if exit_cell < 0:
        return None
    leg = _trace(ws.parent, exit_cell)
    path = _cells(leg, shape)
    return PlanResult(path=path, cost=cost * cell_m, expansions=used, escape_cells=len(leg) - 1)


def astar(
    blocked: np.ndarray,
    start: tuple[int, int, int],
    goal: tuple[int, int, int] | np.ndarray,
    *,
    cell_m: float = 1.0,
    max_expansions: int | None = None,
) -> PlanResult | None:
    """Shortest 26-connected path from ``start`` to ``goal`` through free cells.

    Args:
        blocked: (nx, ny, nz) bool or unsigned counts, nonzero where a cell may not be entered.
        start: start cell; if it is blocked the path first leaves the blocked region by the
            cheapest way out (see ``escape``).
        goal: the goal cell, or a (K, 3) array of goal cells: the path ends at the cheapest
            free one to reach. Blocked goal cells cannot be reached.
        cell_m: cell edge length; scales ``cost`` only.
        max_expansions: search budget in expanded cells (default: one per cell, which never
            truncates a consistent A*).

    Returns:
        The path and its cost, or None when no goal is reachable within the budget.
    """
    blocked = _check_grid(blocked)
    shape = blocked.shape
    s = _flat(start, shape, "start")
    goals = _free_goals(blocked, goal)
    if goals.size == 0:
        return None
    budget = blocked.size if max_expansions is None else int(max_expansions)
    lead = None
    if blocked.flat[s]:
        lead = escape(blocked, np.array([start]), np.zeros(1), cell_m=cell_m, max_expansions=budget)
        if lead is None:
            return None
        budget -= lead.expansions
        s = _flat(lead.path[-1], shape, "exit")
    ws = _workspace(blocked.size)
    end, leg_cost, used = _search(
        blocked, _no_avoid(shape), _no_avoid(shape), 1.0, 1.0, np.array([s]), np.zeros(1), goals,
        _OFFSETS, _STEP_COSTS, budget, *ws.arrays(), ws.next_call(),
    )  # fmt: skip
    if end < 0:
        return None
    rest = PlanResult(path=_cells(_trace(ws.parent, end), shape), cost=leg_cost * cell_m,
                      expansions=used)  # fmt: skip
    return rest if lead is None else lead.followed_by(rest)


@dataclass(frozen=True)
class Reached:
    """Every cell a search reached when it ran out of cells without finding a goal.

    A search that empties its heap has expanded the whole of the free region connected to its
    sources (the cells of their 26-connected components): none of them is a goal. The cells
    are read from the search's own workspace, so the handle holds only until the next search
    on a grid of the same size in this process overwrites it (``valid``): nothing is copied.
    """

    _workspace: _Workspace
    _call: int
    shape: tuple[int, int, int]

    @property
    def valid(self) -> bool:
        """No later search on a grid of this size has overwritten the reached cells."""
        return self._workspace.call == self._call

    def holds(self, cells: np.ndarray) -> bool:
        """True while ``valid`` when every one of the (K, 3) ``cells`` was reached."""
        if not self.valid:
            return False
        flat = _flat_many(cells, self.shape, "reached")
        return bool(np.all(self._workspace.closed[flat] == self._call))


def plan_through(
    blocked: np.ndarray,
    sources: np.ndarray,
    source_costs: np.ndarray,
    goal: np.ndarray,
    *,
    cell_m: float = 1.0,
    avoid: np.ndarray | tuple[np.ndarray, np.ndarray] | None = None,
    escape_weight: float = 1.0,
    max_expansions: int | None = None,
    greed: float = 1.0,
) -> PlanResult | None:
    """The cheapest path that leaves the blocked region from ``sources`` and reaches ``goal``.

    Two legs in one optimum: a way out through blocked cells (never entering ``avoid``, each
    step costing ``escape_weight`` times its length, so long ways out are discouraged) to any
    free cell bordering the region, then A* through free cells. Choosing the exit for the
    whole path, not only for the nearest free cell, keeps a drone from leaving into a pocket
    with no way on when another exit leads to the goal.

    Args:
        blocked: (nx, ny, nz) occupancy: bool, or unsigned counts (nonzero: blocked).
        sources: (K, 3) first cells (blocked or free).
        source_costs: (K,) cost of reaching each source, in metres.
        goal: (3,) goal cell or (G, 3) goal cells.
        cell_m: cell edge length in metres.
        avoid: optional grid, or pair of grids, of cells the way out must not enter (nonzero).
        escape_weight: cost factor (>= 1) of steps inside the blocked region.
        max_expansions: budget of each leg's search (default: one per cell).
        greed: weight (>= 1) of the heuristic: the path found costs at most ``greed`` times
            the cheapest (weighted A*); 1 (default) finds the cheapest.

    Returns:
        The path (``escape_cells`` counts its blocked leading cells) with its true length in
        metres, or None when no free cell reachable this way connects to a goal.
    """
    return plan_through_or_reached(
        blocked, sources, source_costs, goal, cell_m=cell_m, avoid=avoid,
        escape_weight=escape_weight, max_expansions=max_expansions, greed=greed,
    )[0]  # fmt: skip


def plan_through_or_reached(
    blocked: np.ndarray,
    sources: np.ndarray,
    source_costs: np.ndarray,
    goal: np.ndarray,
    *,
    cell_m: float = 1.0,
    avoid: np.ndarray | tuple[np.ndarray, np.ndarray] | None = None,
    escape_weight: float = 1.0,
    max_expansions: int | None = None,
    greed: float = 1.0,
) -> tuple[PlanResult | None, Reached | None]:
    """``plan_through``, and where it finds nothing by running out of cells, what it reached.

    The second item is None unless the search ran and emptied its heap within its budget (a
    search cut short by ``max_expansions``, or one with no free goal cell, proves nothing).
    """
    blocked = _check_grid(blocked)
    shape = blocked.shape
    flat_sources = _flat_many(sources, shape, "source")
    goals = _free_goals(blocked, goal)
    if goals.size == 0:
        return None, None
    keep_out, keep_out_too = _avoid_masks(avoid, shape)
    budget = blocked.size if max_expansions is None else int(max_expansions)
    ws = _workspace(blocked.size)
    call = ws.next_call()
    end, _, used = _search(
        blocked, keep_out, keep_out_too, float(escape_weight), float(greed), flat_sources,
        np.asarray(source_costs, dtype=np.float64) / cell_m, goals, _OFFSETS, _STEP_COSTS,
        budget, *ws.arrays(), call,
    )  # fmt: skip
    if end < 0:
        return None, (Reached(ws, call, shape) if used < budget else None)
    flat_path = _trace(ws.parent, end)
    path = _cells(flat_path, shape)
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
    offset = float(np.asarray(source_costs, dtype=float)[flat_sources == flat_path[0]][0])
    inside = blocked.ravel()[flat_path]
    return PlanResult(
        path=path,
        cost=offset + float(steps) * cell_m,
        expansions=used,
        escape_cells=int(np.argmin(inside)) if not inside.all() else len(inside),
    ), None
