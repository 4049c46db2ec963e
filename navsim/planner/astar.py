"""A* on a 26-connected voxel grid, compiled with numba.

Step costs are Euclidean (1, sqrt 2 or sqrt 3 cells). The heuristic is the 3-D octile distance,
the exact cost of the grid path on an empty grid: admissible and consistent, and tighter than
the straight-line distance, so every cell is expanded at most once and the first time the goal
is popped its cost is optimal. Ties on f are broken toward larger g (deeper nodes), then toward
the lower cell index, so results are deterministic.

When the start cell is blocked, the search first leaves the blocked region by the cheapest way
out (Dijkstra through blocked cells to the nearest free cell) and plans from there. The search
knows nothing of the simulator: a boolean array in, a ``PlanResult`` or ``None`` out, bounded by
a number of expansions, never by time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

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
def _before(f, g, a, b) -> bool:
    if f[a] != f[b]:
        return f[a] < f[b]
    if g[a] != g[b]:
        return g[a] > g[b]
    return a < b


@numba.njit(cache=True)
def _sift_up(heap, where, f, g, k):
    node = heap[k]
    while k > 0:
        parent = (k - 1) >> 1
        other = heap[parent]
        if not _before(f, g, node, other):
            break
        heap[k] = other
        where[other] = k
        k = parent
    heap[k] = node
    where[node] = k


@numba.njit(cache=True)
def _pop(heap, where, f, g, size):
    top = heap[0]
    where[top] = -1
    size -= 1
    if size > 0:
        node = heap[size]
        k = 0
        while True:
            child = 2 * k + 1
            if child >= size:
                break
            if child + 1 < size and _before(f, g, heap[child + 1], heap[child]):
                child += 1
            if not _before(f, g, heap[child], node):
                break
            heap[k] = heap[child]
            where[heap[k]] = k
            k = child
        heap[k] = node
        where[node] = k
    return top, size


@numba.njit(cache=True)
def _search(blocked, start, goal, offsets, step_costs, max_expansions):
    """A* over flat cell indices from ``start`` to ``goal`` through free cells.

    Returns (parent array, goal or -1, cost in cells, expansions).
    """
    nx, ny, nz = blocked.shape
    flat = blocked.ravel()
    n = nx * ny * nz
    g = np.full(n, np.inf)
    f = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int64)
    closed = np.zeros(n, dtype=np.bool_)
    heap = np.empty(n, dtype=np.int64)
    where = np.full(n, -1, dtype=np.int64)
    gx, gy, gz = goal // (ny * nz), (goal // nz) % ny, goal % nz
    sx, sy, sz = start // (ny * nz), (start // nz) % ny, start % nz
    g[start] = 0.0
    f[start] = _octile(sx, sy, sz, gx, gy, gz)
    heap[0] = start
    where[start] = 0
    size = 1
    expansions = 0
    while size > 0:
        node, size = _pop(heap, where, f, g, size)
        closed[node] = True
        if node == goal:
            return parent, node, g[node], expansions
        if expansions >= max_expansions:
            break
        expansions += 1
        x, y, z = node // (ny * nz), (node // nz) % ny, node % nz
        for k in range(offsets.shape[0]):
            cx, cy, cz = x + offsets[k, 0], y + offsets[k, 1], z + offsets[k, 2]
            if cx < 0 or cy < 0 or cz < 0 or cx >= nx or cy >= ny or cz >= nz:
                continue
            nb = (cx * ny + cy) * nz + cz
            if closed[nb] or flat[nb]:
                continue
            cost = g[node] + step_costs[k]
            if cost < g[nb]:
                g[nb] = cost
                parent[nb] = node
                f[nb] = cost + _octile(cx, cy, cz, gx, gy, gz)
                if where[nb] < 0:
                    heap[size] = nb
                    where[nb] = size
                    size += 1
                    _sift_up(heap, where, f, g, size - 1)
                else:
                    _sift_up(heap, where, f, g, where[nb])
    return parent, -1, np.inf, expansions


@numba.njit(cache=True)
def _outside_cores(x, y, z, cell, centres, cores):
    """True when the centre of cell (x, y, z) lies outside every core sphere."""
    px, py, pz = (x + 0.5) * cell, (y + 0.5) * cell, (z + 0.5) * cell
    for i in range(centres.shape[0]):
        r = cores[i]
        if not r == r:
            continue
        dx, dy, dz = px - centres[i, 0], py - centres[i, 1], pz - centres[i, 2]
        if dx * dx + dy * dy + dz * dz < r * r:
            return False
    return True


@numba.njit(cache=True)
def _escape(blocked, sources, source_g, offsets, step_costs, max_expansions, cell, centres, cores):
    """Dijkstra from several sources through blocked cells until a free cell is popped.

    A blocked cell may be entered only when its centre lies outside every core sphere (the
    believed zones without the voxel margin); with no core spheres every blocked cell may be.
    ``source_g`` are the sources' initial costs in cells. Returns (parent, exit or -1, cost,
    expansions); sources have parent -1.
    """
    nx, ny, nz = blocked.shape
    flat = blocked.ravel()
    n = nx * ny * nz
    g = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int64)
    closed = np.zeros(n, dtype=np.bool_)
    heap = np.empty(n, dtype=np.int64)
    where = np.full(n, -1, dtype=np.int64)
    size = 0
    for k in range(sources.shape[0]):
        node = sources[k]
        if source_g[k] < g[node]:
            g[node] = source_g[k]
            if where[node] < 0:
                heap[size] = node
                where[node] = size
                size += 1
            _sift_up(heap, where, g, g, where[node])
    expansions = 0
    while size > 0:
        node, size = _pop(heap, where, g, g, size)
        closed[node] = True
        if not flat[node]:
            return parent, node, g[node], expansions
        if expansions >= max_expansions:
            break
        expansions += 1
        x, y, z = node // (ny * nz), (node // nz) % ny, node % nz
        for k in range(offsets.shape[0]):
            cx, cy, cz = x + offsets[k, 0], y + offsets[k, 1], z + offsets[k, 2]
            if cx < 0 or cy < 0 or cz < 0 or cx >= nx or cy >= ny or cz >= nz:
                continue
            nb = (cx * ny + cy) * nz + cz
            if closed[nb]:
                continue
            if flat[nb] and not _outside_cores(cx, cy, cz, cell, centres, cores):
                continue
            cost = g[node] + step_costs[k]
            if cost < g[nb]:
                g[nb] = cost
                parent[nb] = node
                if where[nb] < 0:
                    heap[size] = nb
                    where[nb] = size
                    size += 1
                    _sift_up(heap, where, g, g, size - 1)
                else:
                    _sift_up(heap, where, g, g, where[nb])
    return parent, -1, np.inf, expansions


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


def _check_grid(blocked: np.ndarray) -> np.ndarray:
    blocked = np.ascontiguousarray(blocked, dtype=np.bool_)
    if blocked.ndim != 3:
        raise ValueError(f"blocked must be a 3-D array, got shape {blocked.shape}")
    return blocked


def _flat(cell, shape: tuple[int, ...], name: str) -> int:
    if len(cell) != 3 or any(not 0 <= c < s for c, s in zip(cell, shape)):
        raise ValueError(f"{name} cell {tuple(cell)} is outside the grid {shape}")
    return int(np.ravel_multi_index(tuple(int(c) for c in cell), shape))


def escape(
    blocked: np.ndarray,
    sources: np.ndarray,
    source_costs: np.ndarray,
    *,
    cell_m: float = 1.0,
    centres_m: np.ndarray | None = None,
    core_radius_m: np.ndarray | None = None,
    max_expansions: int | None = None,
) -> PlanResult | None:
    """The cheapest way from any source cell out of the blocked region.

    Args:
        blocked: (nx, ny, nz) bool occupancy.
        sources: (K, 3) candidate first cells.
        source_costs: (K,) cost of reaching each source, in metres.
        cell_m: cell edge length in metres.
        centres_m, core_radius_m: optional spheres (NaN radius: ignored) whose interiors the way
            out must not pass through: a blocked cell is entered only if its centre lies outside
            all of them.
        max_expansions: search budget (default: one per cell).

    Returns:
        Path from a source to the first free cell (inclusive), its cost in metres including the
        source's cost, and ``escape_cells`` = path length - 1; or None when no way out exists.
    """
    blocked = _check_grid(blocked)
    shape = blocked.shape
    flat_sources = np.array([_flat(c, shape, "source") for c in sources], dtype=np.int64)
    centres = np.zeros((0, 3)) if centres_m is None else np.asarray(centres_m, dtype=np.float64)
    cores = np.zeros(0) if core_radius_m is None else np.asarray(core_radius_m, dtype=np.float64)
    parent, exit_cell, cost, used = _escape(
        blocked,
        flat_sources,
        np.asarray(source_costs, dtype=np.float64) / cell_m,
        _OFFSETS,
        _STEP_COSTS,
        blocked.size if max_expansions is None else int(max_expansions),
        float(cell_m),
        np.ascontiguousarray(centres.reshape(-1, 3)),
        np.ascontiguousarray(cores),
    )
    if exit_cell < 0:
        return None
    leg = _trace(parent, exit_cell)
    path = np.stack(np.unravel_index(leg, shape), axis=1).astype(np.int64)
    return PlanResult(path=path, cost=cost * cell_m, expansions=used, escape_cells=len(leg) - 1)


def astar(
    blocked: np.ndarray,
    start: tuple[int, int, int],
    goal: tuple[int, int, int],
    *,
    cell_m: float = 1.0,
    max_expansions: int | None = None,
) -> PlanResult | None:
    """Shortest 26-connected path from ``start`` to ``goal`` through free cells.

    Args:
        blocked: (nx, ny, nz) bool, True where a cell may not be entered.
        start: start cell; if it is blocked the path first leaves the blocked region by the
            cheapest way out (see ``escape``).
        goal: goal cell; a blocked goal cannot be reached.
        cell_m: cell edge length; scales ``cost`` only.
        max_expansions: search budget in expanded cells (default: one per cell, which never
            truncates a consistent A*).

    Returns:
        The path and its cost, or None when the goal is unreachable within the budget.
    """
    blocked = _check_grid(blocked)
    shape = blocked.shape
    s = _flat(start, shape, "start")
    t = _flat(goal, shape, "goal")
    if blocked.flat[t]:
        return None
    budget = blocked.size if max_expansions is None else int(max_expansions)
    lead = None
    if blocked.flat[s]:
        lead = escape(blocked, np.array([start]), np.zeros(1), cell_m=cell_m, max_expansions=budget)
        if lead is None:
            return None
        budget -= lead.expansions
        s = int(np.ravel_multi_index(tuple(lead.path[-1]), shape))
    parent, end, leg_cost, used = _search(blocked, s, t, _OFFSETS, _STEP_COSTS, budget)
    if end < 0:
        return None
    leg = np.stack(np.unravel_index(_trace(parent, t), shape), axis=1).astype(np.int64)
    rest = PlanResult(path=leg, cost=leg_cost * cell_m, expansions=used)
    return rest if lead is None else lead.followed_by(rest)
