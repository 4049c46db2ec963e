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

from navsim.geometry import segment_clearance, segment_deepening

__all__ = ["segment_clearance", "segment_deepening", "shorten_path"]


@numba.njit(cache=True)
def _shorten(points, centres, radii):
    n = points.shape[0]
    keep = np.zeros(n, dtype=np.bool_)
    keep[0] = True
    keep[n - 1] = True
    i = 0
    while i < n - 1:
        j = i + 1
        while j + 1 < n and segment_clearance(points[i], points[j + 1], centres, radii) >= 0.0:
            j += 1
        keep[j] = True
        i = j
    return keep


def shorten_path(
    points_m: np.ndarray, centres_m: np.ndarray, blocking_radius_m: np.ndarray
) -> np.ndarray:
    """Drop waypoints that a straight segment can skip.

    Args:
        points_m: (K, 3) waypoints, K >= 1.
        centres_m: (N, 3) object centres.
        blocking_radius_m: (N,) clearance + radius + margin per object; NaN where the object
            is traversable or unseen.

    Returns:
        (K', 3) the kept waypoints, first and last always among them, in order.
    """
    points = np.ascontiguousarray(points_m, dtype=np.float64)
    if len(points) <= 2:
        return points.copy()
    keep = _shorten(
        points,
        np.ascontiguousarray(centres_m, dtype=np.float64).reshape(-1, 3),
        np.ascontiguousarray(blocking_radius_m, dtype=np.float64),
    )
    return points[keep]
