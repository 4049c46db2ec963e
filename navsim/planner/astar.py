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
def _search(blocked, start, goal, offsets, step_costs, max_expansions, escape):
    """One best-first search over flat cell indices.

    escape=False: A* from ``start`` to ``goal`` through free cells.
    escape=True: Dijkstra from ``start`` through blocked cells until a free cell is popped;
    ``goal`` is ignored. Returns (parent array, reached cell or -1, cost, expansions).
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
    g[start] = 0.0
    if escape:
        f[start] = 0.0
    else:
        sx, sy, sz = start // (ny * nz), (start // nz) % ny, start % nz
        f[start] = _octile(sx, sy, sz, gx, gy, gz)
    heap[0] = start
    where[start] = 0
    size = 1
    expansions = 0
    while size > 0:
        node, size = _pop(heap, where, f, g, size)
        closed[node] = True
        if escape:
            if not flat[node]:
                return parent, node, g[node], expansions
        elif node == goal:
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
            if closed[nb] or (flat[nb] and not escape):
                continue
            cost = g[node] + step_costs[k]
            if cost < g[nb]:
                g[nb] = cost
                parent[nb] = node
                f[nb] = cost if escape else cost + _octile(cx, cy, cz, gx, gy, gz)
                if where[nb] < 0:
                    heap[size] = nb
                    where[nb] = size
                    size += 1
                    _sift_up(heap, where, f, g, size - 1)
                else:
                    _sift_up(heap, where, f, g, where[nb])
    return parent, -1, np.inf, expansions


@numba.njit(cache=True)
def _trace(parent, start, end):
    length = 1
    node = end
    while node != start:
        node = parent[node]
        length += 1
    out = np.empty(length, dtype=np.int64)
    node = end
    for k in range(length - 1, -1, -1):
        out[k] = node
        node = parent[node]
    return out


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
            cheapest way out.
        goal: goal cell; a blocked goal cannot be reached.
        cell_m: cell edge length; scales ``cost`` only.
        max_expansions: search budget in expanded cells (default: one per cell, which never
            truncates a consistent A*).

    Returns:
        The path and its cost, or None when the goal is unreachable within the budget.
    """
    blocked = np.ascontiguousarray(blocked, dtype=np.bool_)
    if blocked.ndim != 3:
        raise ValueError(f"blocked must be a 3-D array, got shape {blocked.shape}")
    shape = blocked.shape
    for name, cell in (("start", start), ("goal", goal)):
        if len(cell) != 3 or any(not 0 <= c < s for c, s in zip(cell, shape)):
            raise ValueError(f"{name} cell {cell} is outside the grid {shape}")
    budget = blocked.size if max_expansions is None else int(max_expansions)
    s = int(np.ravel_multi_index(start, shape))
    t = int(np.ravel_multi_index(goal, shape))
    if blocked.flat[t]:
        return None
    pieces, cost, expansions, escape_cells = [], 0.0, 0, 0
    if blocked.flat[s]:
        parent, exit_cell, exit_cost, used = _search(
            blocked, s, t, _OFFSETS, _STEP_COSTS, budget, True
        )
        expansions += used
        if exit_cell < 0:
            return None
        leg = _trace(parent, s, exit_cell)
        pieces.append(leg[:-1])
        escape_cells = len(leg) - 1
        cost += exit_cost
        budget -= used
        s = exit_cell
    parent, end, leg_cost, used = _search(blocked, s, t, _OFFSETS, _STEP_COSTS, budget, False)
    expansions += used
    if end < 0:
        return None
    pieces.append(_trace(parent, s, t))
    flat_path = np.concatenate(pieces)
    path = np.stack(np.unravel_index(flat_path, shape), axis=1).astype(np.int64)
    return PlanResult(
        path=path,
        cost=(cost + leg_cost) * cell_m,
        expansions=expansions,
        escape_cells=escape_cells,
    )
