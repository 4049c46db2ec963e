"""Line-of-sight shortening of a waypoint chain against inflated spheres (numba).

A waypoint is skipped when the straight segment from the last kept waypoint to the next one
keeps at least the blocking radius (clearance + radius + margin, the spheres that block voxels)
from every believed object. Consecutive waypoints are always kept as a fallback. Between two
centres of adjacent free cells the straight step lies in the union of the two cells' boxes
(each of whose points keeps clearance + radius), so it lies in the continuous free space; the
first segment runs from the drone's position to its own cell's centre, and the last from a goal
cell's centre to the goal point, inside the goal ball (see ``navsim.planner.plan.plan_path``).
Where shortening cuts a corner it keeps the margin as room for the tracking controller.
"""

from __future__ import annotations

import numba
import numpy as np

from navsim.geometry import segment_clearance, segment_clearance_among
from navsim.spatial import SphereIndex, near_segment

__all__ = ["blocked_lead", "segment_clearance", "shorten_path"]


@numba.njit(cache=True)
def _clip(a, b, box):
    """The part [t0, t1] of the segment a + t (b - a), t in [0, 1], inside a closed box.

    ``box[0]`` is its low corner, ``box[1]`` its high one; t0 > t1 when no part is inside
    (Liang-Barsky clipping).
    """
    t0, t1 = 0.0, 1.0
    for j in range(3):
        d = b[j] - a[j]
        if d == 0.0:
            if a[j] < box[0, j] or a[j] > box[1, j]:
                return 1.0, 0.0
            continue
        lo, hi = (box[0, j] - a[j]) / d, (box[1, j] - a[j]) / d
        if lo > hi:
            lo, hi = hi, lo
        t0, t1 = max(t0, lo), min(t1, hi)
        if t0 > t1:
            return 1.0, 0.0
    return t0, t1


@numba.njit(cache=True)
def _clearance_near(a, b, centres, radii, index, reach, box):
    """``segment_clearance``, exact in sign, from the spheres near the part of a-b in ``box``.

    Only the spheres whose centres lie within ``reach`` of the part of a-b inside ``box`` are
    tested (inf when no part is inside: every sphere lies inside the box).
    """
    starts, order, dims, cell, indexed = index
    t0, t1 = _clip(a, b, box)
    if t0 > t1:
        return np.inf
    d = b - a
    near = near_segment(starts, order, dims, cell, indexed, a + t0 * d, a + t1 * d, reach)
    return segment_clearance_among(a, b, centres, radii, near)


@numba.njit(cache=True)
def _clearance(a, b, centres, radii, index, reach, box):
    """``segment_clearance`` (exact in sign), from the nearby spheres where ``reach`` >= 0."""
    if reach >= 0.0:
        return _clearance_near(a, b, centres, radii, index, reach, box)
    return segment_clearance(a, b, centres, radii)


@numba.njit(cache=True)
def _shorten(points, centres, radii, index, reach, box):
    n = points.shape[0]
    keep = np.zeros(n, dtype=np.bool_)
    keep[0] = True
    keep[n - 1] = True
    i = 0
    while i < n - 1:
        j = i + 1
        while j + 1 < n:
            clear = _clearance(points[i], points[j + 1], centres, radii, index, reach, box)
            if clear < 0.0:
                break
            j += 1
        keep[j] = True
        i = j
    return keep


@numba.njit(cache=True)
def _blocked_lead(points, centres, radii, index, reach, box):
    n = 0
    while n < points.shape[0] - 1:
        if _clearance(points[n], points[n + 1], centres, radii, index, reach, box) >= 0.0:
            break
        n += 1
    return n


_NO_INDEX = (np.zeros(2, np.int64), np.zeros(0, np.int64), np.ones(3, np.int64), 1.0,
             np.zeros((0, 3)))  # fmt: skip


_UNBOUNDED = np.array([[-np.inf] * 3, [np.inf] * 3])


def shorten_path(
    points_m: np.ndarray,
    centres_m: np.ndarray,
    blocking_radius_m: np.ndarray,
    *,
    index: SphereIndex | None = None,
    reach_m: float | None = None,
    box_m: np.ndarray | None = None,
) -> np.ndarray:
    """Drop waypoints that a straight segment can skip.

    Args:
        points_m: (K, 3) waypoints, K >= 1.
        centres_m: (N, 3) object centres.
        blocking_radius_m: (N,) clearance + radius + margin per object; NaN where the object
            is traversable or unseen.
        index: the spatial index of ``centres_m``; with ``reach_m`` (at least every finite
            blocking radius), a segment is tested against the objects whose centres lie within
            ``reach_m`` of it only: no other can come closer than its blocking radius.
        reach_m: see ``index``.
        box_m: (2, 3) low and high corners of a box holding every blocking sphere: only the
            part of a segment inside it is searched (default: unbounded).

    Returns:
        (K', 3) the kept waypoints, first and last always among them, in order.
    """
    points = np.ascontiguousarray(points_m, dtype=np.float64)
    if len(points) <= 2:
        return points.copy()
    return points[_shorten(points, *_spheres(centres_m, blocking_radius_m, index, reach_m, box_m))]


def blocked_lead(
    points_m: np.ndarray,
    centres_m: np.ndarray,
    blocking_radius_m: np.ndarray,
    *,
    index: SphereIndex | None = None,
    reach_m: float | None = None,
    box_m: np.ndarray | None = None,
) -> int:
    """How many segments at the start of the chain pass inside a blocking sphere.

    The count of leading segments of ``points_m`` whose clearance (``segment_clearance``)
    against the blocking spheres is negative, up to the first that keeps them all. Arguments
    as for ``shorten_path``.
    """
    points = np.ascontiguousarray(points_m, dtype=np.float64)
    return int(_blocked_lead(points, *_spheres(centres_m, blocking_radius_m, index, reach_m,
                                               box_m)))  # fmt: skip


def _spheres(centres_m, blocking_radius_m, index, reach_m, box_m) -> tuple:
    """The kernels' sphere arguments: centres, radii, index arrays, reach (-1: test all), box."""
    use_index = index is not None and reach_m is not None and not index.whole
    return (
        np.ascontiguousarray(centres_m, dtype=np.float64).reshape(-1, 3),
        np.ascontiguousarray(blocking_radius_m, dtype=np.float64),
        index.arrays if use_index else _NO_INDEX,
        float(reach_m) if use_index else -1.0,
        _UNBOUNDED if box_m is None else np.asarray(box_m, dtype=np.float64),
    )
