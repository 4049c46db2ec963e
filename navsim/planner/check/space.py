"""The continuous free space of a belief, and the proof that it holds no path.

Part of the OMPL check (``navsim.planner.check``): F is the volume box minus every inflated
sphere (clearance + radius of each believed obstacle). Its tests are analytic and compiled with
numba; ``no_path_certificate`` proves infeasibility on a fine outer grid, independently of A*
and OMPL.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from scipy import ndimage

from navsim.planner.grid import VoxelGrid

TOLERANCE_M = 1e-9
"""Distance slack of the validity tests: a point on a sphere's surface is free."""

CERTIFICATE_CELL_M = 0.5
"""Cell of the fine grid on which infeasibility is proven."""


@numba.njit(cache=True)
def _point_gap(x, y, z, centres, radii):
    """(distance to the nearest inflated surface, its index); negative inside; (inf, -1) if none."""
    best, which = np.inf, -1
    for i in range(centres.shape[0]):
        dx, dy, dz = x - centres[i, 0], y - centres[i, 1], z - centres[i, 2]
        gap = math.sqrt(dx * dx + dy * dy + dz * dz) - radii[i]
        if gap < best:
            best, which = gap, i
    return best, which


@numba.njit(cache=True)
def _segment_gap(ax, ay, az, bx, by, bz, centres, radii):
    """As `_point_gap`, for the closest point of the segment a-b to each centre (exact)."""
    ux, uy, uz = bx - ax, by - ay, bz - az
    length2 = ux * ux + uy * uy + uz * uz
    best, which = np.inf, -1
    for i in range(centres.shape[0]):
        wx, wy, wz = centres[i, 0] - ax, centres[i, 1] - ay, centres[i, 2] - az
        t = 0.0
        if length2 > 0.0:
            t = min(1.0, max(0.0, (wx * ux + wy * uy + wz * uz) / length2))
        ex, ey, ez = wx - t * ux, wy - t * uy, wz - t * uz
        gap = math.sqrt(ex * ex + ey * ey + ez * ez) - radii[i]
        if gap < best:
            best, which = gap, i
    return best, which


@numba.njit(cache=True)
def _solid_cells(shape, cell, centres, radii):
    """Fine cells lying wholly inside one sphere (farthest corner strictly inside)."""
    solid = np.zeros((shape[0], shape[1], shape[2]), dtype=np.bool_)
    half_diagonal = 0.5 * math.sqrt(3.0) * cell
    for s in range(centres.shape[0]):
        reach = radii[s] - half_diagonal
        if reach <= 0.0:
            continue
        lo = np.empty(3, dtype=np.int64)
        hi = np.empty(3, dtype=np.int64)
        for a in range(3):
            lo[a] = max(0, int(math.floor((centres[s, a] - reach) / cell - 0.5)))
            hi[a] = min(shape[a] - 1, int(math.ceil((centres[s, a] + reach) / cell - 0.5)))
        limit = (reach - TOLERANCE_M) ** 2
        for i in range(lo[0], hi[0] + 1):
            dx = (i + 0.5) * cell - centres[s, 0]
            for j in range(lo[1], hi[1] + 1):
                dy = (j + 0.5) * cell - centres[s, 1]
                for k in range(lo[2], hi[2] + 1):
                    dz = (k + 0.5) * cell - centres[s, 2]
                    if dx * dx + dy * dy + dz * dz < limit:
                        solid[i, j, k] = True
    return solid


@dataclass(frozen=True, eq=False)
class FreeSpace:
    """The continuous free space F: the volume box minus the believed inflated spheres.

    Attributes:
        size_m: the box [0, size] per axis, metres.
        centres_m: (K, 3) centres of the spheres that block (traversable objects dropped).
        radii_m: (K,) inflated radii, clearance + object radius, metres.
        objects: (K,) the world index of each sphere, for messages.
    """

    size_m: tuple[float, float, float]
    centres_m: np.ndarray
    radii_m: np.ndarray
    objects: np.ndarray

    @classmethod
    def from_belief(
        cls,
        size_m: tuple[float, float, float],
        centres_m: np.ndarray,
        inflated_radius_m: np.ndarray,
    ) -> FreeSpace:
        """F for per-object inflated radii (clearance + radius, metres; NaN: traversable)."""
        radii = np.asarray(inflated_radius_m, dtype=float)
        keep = np.flatnonzero(np.isfinite(radii))
        return cls(
            size_m=tuple(float(s) for s in size_m),
            centres_m=np.ascontiguousarray(np.asarray(centres_m, dtype=float)[keep].reshape(-1, 3)),
            radii_m=np.ascontiguousarray(radii[keep]),
            objects=keep,
        )

    def grown(self, extra_m: float) -> FreeSpace:
        """F_d: every sphere grown by ``extra_m`` metres."""
        return FreeSpace(self.size_m, self.centres_m, self.radii_m + extra_m, self.objects)

    def in_box(self, point_m: np.ndarray) -> bool:
        """True when the point lies in the volume box (with ``TOLERANCE_M`` slack)."""
        p = np.asarray(point_m, dtype=float)
        return bool(
            np.all(p >= -TOLERANCE_M) and np.all(p <= np.asarray(self.size_m) + TOLERANCE_M)
        )

    def point_gap(self, point_m: np.ndarray) -> tuple[float, int]:
        """(distance from the point to the nearest inflated surface in metres, world index).

        Negative inside a sphere; (inf, -1) when nothing blocks.
        """
        x, y, z = (float(v) for v in point_m)
        gap, which = _point_gap(x, y, z, self.centres_m, self.radii_m)
        return float(gap), int(self.objects[which]) if which >= 0 else -1

    def segment_gap(self, a_m: np.ndarray, b_m: np.ndarray) -> tuple[float, int]:
        """As `point_gap` for the whole segment a-b (exact closest points)."""
        ax, ay, az = (float(v) for v in a_m)
        bx, by, bz = (float(v) for v in b_m)
        gap, which = _segment_gap(ax, ay, az, bx, by, bz, self.centres_m, self.radii_m)
        return float(gap), int(self.objects[which]) if which >= 0 else -1

    def contains(self, point_m: np.ndarray) -> bool:
        """True when the point lies in F."""
        return self.in_box(point_m) and self.point_gap(point_m)[0] >= -TOLERANCE_M


def polyline_length(points_m: np.ndarray) -> float:
    """Length of a (K, 3) polyline in metres."""
    points = np.asarray(points_m, dtype=float)
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()) if len(points) > 1 else 0.0


def no_path_certificate(
    free: FreeSpace,
    start_m: np.ndarray,
    goal_m: np.ndarray,
    *,
    cell_m: float = CERTIFICATE_CELL_M,
) -> bool:
    """True when no path from start to goal exists in F (a proof); False: not proven.

    A fine grid of ``cell_m`` cells marks a cell solid only when it lies wholly inside one
    inflated sphere, so the non-solid cells cover F (an outer approximation). A path in F visits
    only non-solid, 26-adjacent cells; start and goal in different 26-connected components of
    the non-solid cells therefore prove that there is none. Independent of A* and OMPL.
    """
    start, goal = np.asarray(start_m, dtype=float), np.asarray(goal_m, dtype=float)
    if not (free.contains(start) and free.contains(goal)):
        return True
    shape = np.array([max(1, math.ceil(s / cell_m - 1e-9)) for s in free.size_m], dtype=np.int64)
    solid = _solid_cells(shape, float(cell_m), free.centres_m, free.radii_m)
    components, _ = ndimage.label(~solid, structure=np.ones((3, 3, 3), dtype=bool))

    def cell(point: np.ndarray) -> tuple[int, ...]:
        return tuple(np.clip(np.floor(point / cell_m).astype(np.int64), 0, shape - 1))

    return bool(components[cell(start)] != components[cell(goal)])


def validation_start(free: FreeSpace, waypoints_m: np.ndarray) -> int:
    """Index of the first waypoint lying in F: where validation of a plan starts.

    0 unless the drone's position is inside a believed sphere (a label just changed around
    it); then the waypoints before this one are the way out, inside by construction.
    """
    for k, point in enumerate(np.asarray(waypoints_m, dtype=float)):
        if free.contains(point):
            return k
    return len(waypoints_m) - 1


def cell_blocked(
    grid: VoxelGrid, point_m: np.ndarray, centres_m: np.ndarray, blocking_radius_m: np.ndarray
) -> bool:
    """True when the voxel containing the point is blocked (the rule of `Occupancy`)."""
    radii = np.asarray(blocking_radius_m, dtype=float)
    keep = np.isfinite(radii)
    centre = grid.centres_of(np.array([grid.cell_of(point_m)]))[0]
    distances = np.linalg.norm(np.asarray(centres_m, dtype=float)[keep] - centre, axis=1)
    return bool(np.any(distances <= radii[keep]))
