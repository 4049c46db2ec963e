"""A uniform grid over the object centres: which objects can be near a point or a segment.

Sensing, scoring, the tracker's guards and the planner's segment checks each ask the same
question many times per control step: which objects lie within some distance of the drone, or
of a segment? Testing all N objects makes an episode's cost grow with the world instead of with
what is near the drone. The index answers with the objects whose centres lie within a given
reach, visiting only the grid cells that can hold them, so a caller that then applies its own
exact test to those objects gets exactly the result of testing all N: every object the exact
test could accept has its centre within the reach, and every such centre is returned.

The grid has cubic cells of ``INDEX_CELL_M`` over the world's volume; a centre outside the
volume belongs to the nearest edge cell, and queries clip their cell ranges the same way, so
the answer does not depend on where the centres are. Object indices come back in ascending
order, as a loop over all objects would visit them, so anything that depends on the order (the
first of several equal distances, the order labels are drawn in) is unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

INDEX_CELL_M = 8.0
"""Edge of the index's cells (a speed choice, not a parameter of any result): queries reach
5-30 m, so a query visits a few cells per axis and a cell holds about one object at the
paper's densities."""

INDEX_MIN_OBJECTS = 400
"""Up to this many objects the index is one cell holding them all (``SphereIndex.whole``): a
query then tests every object, which costs less than walking cells when there are few (a
speed choice; the answers are the same)."""


@dataclass(frozen=True, eq=False)
class SphereIndex:
    """Object centres bucketed by grid cell (compressed rows: ``starts`` into ``order``).

    Attributes:
        cell_m: the cells' edge length.
        dims: (3,) int64 cells per axis.
        starts: (cells + 1,) int64; the objects of flat cell k are ``order[starts[k]:starts[k+1]]``.
        order: (N,) int64 object indices by cell, ascending within a cell.
        centres_m: (N, 3) float64 the centres indexed.
        max_radius_m: the largest object radius (0 for an empty world).
        whole: one cell holds every object (few objects: callers may as well test them all).
    """

    cell_m: float
    dims: np.ndarray
    starts: np.ndarray
    order: np.ndarray
    centres_m: np.ndarray
    max_radius_m: float
    whole: bool = False

    @property
    def arrays(self) -> tuple:
        """(starts, order, dims, cell_m, centres): what the compiled queries take."""
        return self.starts, self.order, self.dims, self.cell_m, self.centres_m

    def near_point(self, point_m: np.ndarray, reach_m: float) -> np.ndarray:
        """Ascending indices of the objects whose centre is within ``reach_m`` of a point."""
        return near_point(*self.arrays, np.asarray(point_m, dtype=np.float64), float(reach_m))

    def near_segment(self, a_m: np.ndarray, b_m: np.ndarray, reach_m: float) -> np.ndarray:
        """Ascending indices of the objects whose centre is within ``reach_m`` of segment a-b."""
        return near_segment(
            *self.arrays,
            np.asarray(a_m, dtype=np.float64),
            np.asarray(b_m, dtype=np.float64),
            float(reach_m),
        )


def build_index(
    centres_m: np.ndarray,
    radii_m: np.ndarray,
    size_m: tuple[float, float, float],
    cell_m: float = INDEX_CELL_M,
) -> SphereIndex:
    """Bucket the centres into cubic cells of ``cell_m`` over [0, size_m] (a counting sort).

    Up to ``INDEX_MIN_OBJECTS`` objects, one cell covers the volume.
    """
    centres = np.ascontiguousarray(centres_m, dtype=np.float64).reshape(-1, 3)
    whole = len(centres) <= INDEX_MIN_OBJECTS
    if whole:
        cell_m = max(max(size_m), 1.0)
    dims = np.array([max(1, math.ceil(s / cell_m)) for s in size_m], dtype=np.int64)
    flat = _flat_cells(centres, dims, float(cell_m))
    order = np.argsort(flat, kind="stable").astype(np.int64)
    counts = np.bincount(flat, minlength=int(dims.prod()))
    starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    radii = np.asarray(radii_m, dtype=float)
    for array in (dims, starts, order, centres):
        array.setflags(write=False)
    return SphereIndex(
        cell_m=float(cell_m),
        dims=dims,
        starts=starts,
        order=order,
        centres_m=centres,
        max_radius_m=float(radii.max()) if radii.size else 0.0,
        whole=whole,
    )


@numba.njit(cache=True, inline="always")
def _cell(x, cell, n):
    """Cell index of coordinate x on an axis of n cells, clipped to [0, n - 1]."""
    k = math.floor(x / cell)
    if k < 0:
        return 0
    if k > n - 1:
        return n - 1
    return int(k)


@numba.njit(cache=True)
def _flat_cells(centres, dims, cell):
    out = np.empty(centres.shape[0], dtype=np.int64)
    for i in range(centres.shape[0]):
        ix = _cell(centres[i, 0], cell, dims[0])
        iy = _cell(centres[i, 1], cell, dims[1])
        iz = _cell(centres[i, 2], cell, dims[2])
        out[i] = (ix * dims[1] + iy) * dims[2] + iz
    return out


@numba.njit(cache=True)
def near_point(starts, order, dims, cell, centres, point, reach):
    """Ascending indices of the objects whose centre is within ``reach`` of ``point``."""
    reach = reach + 1e-9 * (1.0 + reach)
    x0, x1 = _cell(point[0] - reach, cell, dims[0]), _cell(point[0] + reach, cell, dims[0])
    y0, y1 = _cell(point[1] - reach, cell, dims[1]), _cell(point[1] + reach, cell, dims[1])
    z0, z1 = _cell(point[2] - reach, cell, dims[2]), _cell(point[2] + reach, cell, dims[2])
    reach2 = reach * reach
    found = 0
    out = np.empty(16, dtype=np.int64)
    for ix in range(x0, x1 + 1):
        for iy in range(y0, y1 + 1):
            base = (ix * dims[1] + iy) * dims[2]
            for k in range(starts[base + z0], starts[base + z1 + 1]):
                i = order[k]
                d0 = centres[i, 0] - point[0]
                d1 = centres[i, 1] - point[1]
                d2 = centres[i, 2] - point[2]
                if d0 * d0 + d1 * d1 + d2 * d2 <= reach2:
                    if found == out.size:
                        out = _grown(out)
                    out[found] = i
                    found += 1
    result = out[:found].copy()
    result.sort()
    return result


@numba.njit(cache=True)
def _grown(out):
    bigger = np.empty(2 * out.size, dtype=np.int64)
    bigger[: out.size] = out
    return bigger


@numba.njit(cache=True)
def near_segment(starts, order, dims, cell, centres, a, b, reach):
    """Ascending indices of the objects whose centre is within ``reach`` of segment a-b.

    The cells are swept slab by slab along the segment's longest axis; in each slab only the
    cells within ``reach`` of the part of the segment whose longest-axis coordinate is within
    ``reach`` of the slab are visited, so a long segment costs its length, not its bounding box.
    """
    reach = reach + 1e-9 * (1.0 + reach)
    d = np.empty(3)
    for j in range(3):
        d[j] = b[j] - a[j]
    major = 0
    for j in range(1, 3):
        if abs(d[j]) > abs(d[major]):
            major = j
    u, v = (major + 1) % 3, (major + 2) % 3
    length2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    reach2 = reach * reach
    n_major = dims[major]
    s0 = _cell(min(a[major], b[major]) - reach, cell, n_major)
    s1 = _cell(max(a[major], b[major]) + reach, cell, n_major)
    found = 0
    out = np.empty(16, dtype=np.int64)
    index = np.empty(3, dtype=np.int64)
    for s in range(s0, s1 + 1):
        # the slab holds centres with major coordinate in [low, high) (unbounded at the edges)
        t0, t1 = 0.0, 1.0
        if d[major] != 0.0:
            low = -np.inf if s == 0 else s * cell - reach
            high = np.inf if s == n_major - 1 else (s + 1) * cell + reach
            ta, tb = (low - a[major]) / d[major], (high - a[major]) / d[major]
            t0, t1 = max(0.0, min(ta, tb)), min(1.0, max(ta, tb))
            if t0 > t1:
                continue
        pu0, pu1 = a[u] + t0 * d[u], a[u] + t1 * d[u]
        pv0, pv1 = a[v] + t0 * d[v], a[v] + t1 * d[v]
        u0 = _cell(min(pu0, pu1) - reach, cell, dims[u])
        u1 = _cell(max(pu0, pu1) + reach, cell, dims[u])
        v0 = _cell(min(pv0, pv1) - reach, cell, dims[v])
        v1 = _cell(max(pv0, pv1) + reach, cell, dims[v])
        index[major] = s
        for iu in range(u0, u1 + 1):
            index[u] = iu
            for iv in range(v0, v1 + 1):
                index[v] = iv
                flat = (index[0] * dims[1] + index[1]) * dims[2] + index[2]
                for k in range(starts[flat], starts[flat + 1]):
                    i = order[k]
                    w0 = centres[i, 0] - a[0]
                    w1 = centres[i, 1] - a[1]
                    w2 = centres[i, 2] - a[2]
                    t = 0.0
                    if length2 > 0.0:
                        t = min(1.0, max(0.0, (w0 * d[0] + w1 * d[1] + w2 * d[2]) / length2))
                    e0, e1, e2 = w0 - t * d[0], w1 - t * d[1], w2 - t * d[2]
                    if e0 * e0 + e1 * e1 + e2 * e2 <= reach2:
                        if found == out.size:
                            out = _grown(out)
                        out[found] = i
                        found += 1
    result = out[:found].copy()
    result.sort()
    return result
