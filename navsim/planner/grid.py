"""The voxel grid over the flight volume and the occupancy a belief induces on it.

A believed object with clearance c and radius r blocks every cell whose centre lies within
c + r + margin of its centre, margin = half a cell diagonal. Every point of a free cell is then
at least c + r from the object, so any chain of free cells lies in the continuous free space.
Occupancy is kept as a per-cell count of blocking objects and updated object by object, in the
object's bounding box only, so a belief change costs the size of one object's box. A second
count grid holds the cores (the spheres with half the margin, clearance + radius + margin / 2):
a drone leaving a blocked region crosses only cells outside every core. Centres outside the
cores are far enough apart from a zone that the straight step between two of them (at most a
cell diagonal) stays outside it, for zones of radius >= 1.3 m at 2 m cells.

A third count grid holds the bodies: a believed obstacle of body radius B (its radius plus the
drone's radius plus the tracking allowance) marks every cell whose centre lies within
sqrt(B^2 + m^2). A straight step between two unmarked centres, at most one cell diagonal (2 m)
long, then keeps at least B from that obstacle's centre: of two points at distance >= D
from a centre, the segment between them passes no closer than sqrt(D^2 - (L / 2)^2). Ways out
of a blocked region never enter a marked cell: the hard body constraint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np


@dataclass(frozen=True)
class VoxelGrid:
    """Cubic cells of ``cell_m`` over [0, size] per axis; cell i spans [i, i + 1) * cell_m."""

    size_m: tuple[float, float, float]
    cell_m: float

    @property
    def shape(self) -> tuple[int, int, int]:
        """Cells per axis (40 x 40 x 12 for the paper's volume at 2 m)."""
        return tuple(max(1, math.ceil(s / self.cell_m - 1e-9)) for s in self.size_m)

    @property
    def margin_m(self) -> float:
        """Half a cell diagonal."""
        return 0.5 * math.sqrt(3.0) * self.cell_m

    def cell_of(self, point_m: np.ndarray) -> tuple[int, int, int]:
        """The cell containing a point; points on or beyond the boundary clip to the edge cells."""
        idx = np.floor(np.asarray(point_m, dtype=float) / self.cell_m).astype(np.int64)
        idx = np.clip(idx, 0, np.asarray(self.shape) - 1)
        return int(idx[0]), int(idx[1]), int(idx[2])

    def centres_of(self, cells: np.ndarray) -> np.ndarray:
        """(K, 3) cell indices -> (K, 3) cell-centre coordinates in metres."""
        return (np.asarray(cells, dtype=float) + 0.5) * self.cell_m


class Occupancy:
    """Blocked cells of a grid under a set of inflated spheres that change one at a time.

    Args:
        grid: the voxel grid.
        centres_m: (N, 3) sphere centres; their number and positions never change.
    """

    def __init__(self, grid: VoxelGrid, centres_m: np.ndarray) -> None:
        self.grid = grid
        self._centres = np.asarray(centres_m, dtype=float)
        self._counts = np.zeros(grid.shape, dtype=np.int32)
        self._core_counts = np.zeros(grid.shape, dtype=np.int32)
        self._body_counts = np.zeros(grid.shape, dtype=np.int32)
        self._blocking_radius = np.full(len(self._centres), np.nan)
        self._body_radius = np.full(len(self._centres), np.nan)

    @property
    def blocked(self) -> np.ndarray:
        """(nx, ny, nz) bool: True where at least one believed object blocks the cell."""
        return self._counts > 0

    @property
    def core_blocked(self) -> np.ndarray:
        """(nx, ny, nz) bool: True where a cell centre lies inside a believed sphere's core.

        The core is the sphere with half the margin: clearance + radius + margin / 2.
        """
        return self._core_counts > 0

    def core_blocked_except(self, indices: np.ndarray) -> np.ndarray:
        """``core_blocked`` as if spheres ``indices`` had no core (the zones a drone is in)."""
        counts = self._core_counts.copy()
        half = 0.5 * self.grid.margin_m
        for i in np.atleast_1d(indices):
            radius = self._blocking_radius[i]
            if not np.isnan(radius):
                self._add(counts, i, radius - half, -1)
        return counts > 0

    @property
    def body_blocked(self) -> np.ndarray:
        """(nx, ny, nz) bool: True where a step from the cell centre could touch a body.

        Marked are the centres within sqrt(B^2 + m^2) of a believed obstacle of body radius B.
        """
        return self._body_counts > 0

    @property
    def blocking_radius_m(self) -> np.ndarray:
        """(N,) blocking radius per sphere (clearance + radius + margin); NaN where none."""
        return self._blocking_radius.copy()

    @property
    def body_radius_m(self) -> np.ndarray:
        """(N,) body radius per sphere (radius + drone radius + allowance); NaN where none."""
        return self._body_radius.copy()

    def set(
        self,
        indices: np.ndarray,
        blocking_radius_m: np.ndarray,
        body_radius_m: np.ndarray | None = None,
    ) -> bool:
        """Give spheres ``indices`` new blocking radii and body radii (NaN: none).

        Args:
            indices: the spheres.
            blocking_radius_m: clearance + radius + margin each, NaN where it blocks nothing.
            body_radius_m: the radius a plan keeps from each centre whatever the zones do
                (object radius + drone radius + tracking allowance), NaN where the object is
                not believed to be an obstacle; default NaN for all.

        Returns:
            True when at least one cell changed between free and blocked. (A body changes
            with a change of blocking radius, so a plan a new body could cross is one whose
            way out starts in blocked cells; the caller checks those.)
        """
        indices = np.atleast_1d(indices)
        blocking = np.atleast_1d(np.asarray(blocking_radius_m, dtype=float))
        bodies = (
            np.full(len(indices), np.nan)
            if body_radius_m is None
            else np.atleast_1d(np.asarray(body_radius_m, dtype=float))
        )
        half = 0.5 * self.grid.margin_m
        flipped = False
        for i, radius, body in zip(indices, blocking, bodies):
            old = self._blocking_radius[i]
            if not _same(old, radius):
                if not np.isnan(old):
                    flipped |= self._add(self._counts, i, old, -1)
                    self._add(self._core_counts, i, old - half, -1)
                if not np.isnan(radius):
                    flipped |= self._add(self._counts, i, radius, +1)
                    self._add(self._core_counts, i, radius - half, +1)
                self._blocking_radius[i] = radius
            old_body = self._body_radius[i]
            if not _same(old_body, body):
                if not np.isnan(old_body):
                    self._add(self._body_counts, i, self._body_reach(old_body), -1)
                if not np.isnan(body):
                    self._add(self._body_counts, i, self._body_reach(body), +1)
                self._body_radius[i] = body
        return flipped

    def _body_reach(self, body_m: float) -> float:
        return math.sqrt(body_m * body_m + self.grid.margin_m**2)

    def _add(self, counts: np.ndarray, i: int, radius: float, delta: int) -> bool:
        if radius < 0:
            return False
        c = self._centres[i]
        return _add_ball(counts, c[0], c[1], c[2], radius, delta, self.grid.cell_m)


@numba.njit(cache=True)
def _add_ball(counts, cx, cy, cz, radius, delta, cell):
    """Add ``delta`` to every cell whose centre lies within ``radius`` of (cx, cy, cz).

    Only the sphere's bounding box is visited. Returns True when a cell changed between zero
    and non-zero.
    """
    nx, ny, nz = counts.shape
    x0 = max(0, math.ceil((cx - radius) / cell - 0.5))
    x1 = min(nx - 1, math.floor((cx + radius) / cell - 0.5))
    y0 = max(0, math.ceil((cy - radius) / cell - 0.5))
    y1 = min(ny - 1, math.floor((cy + radius) / cell - 0.5))
    z0 = max(0, math.ceil((cz - radius) / cell - 0.5))
    z1 = min(nz - 1, math.floor((cz + radius) / cell - 0.5))
    r2 = radius * radius
    flipped = False
    for ix in range(x0, x1 + 1):
        dx = (ix + 0.5) * cell - cx
        for iy in range(y0, y1 + 1):
            dy = (iy + 0.5) * cell - cy
            for iz in range(z0, z1 + 1):
                dz = (iz + 0.5) * cell - cz
                if dx * dx + dy * dy + dz * dz <= r2:
                    before = counts[ix, iy, iz] > 0
                    counts[ix, iy, iz] += delta
                    if before != (counts[ix, iy, iz] > 0):
                        flipped = True
    return flipped


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def belief_radii(
    radii_m: np.ndarray, zone_m: np.ndarray, body_m: float, margin_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Blocking and body radii of believed objects, for ``Occupancy.set``.

    Args:
        radii_m: object radii.
        zone_m: believed standoff from each surface to the drone's centre; NaN where the
            object is traversable or unseen.
        body_m: the drone's radius plus the tracking allowance.
        margin_m: the voxel margin.

    Returns:
        (blocking, body): max(zone, body_m) + radius + margin, and radius + body_m, both NaN
        where the zone is NaN. A clearance below the body is raised to it, so every free cell
        keeps the body constraint (``navsim.planner.plan.plan_path``).
    """
    radii = np.asarray(radii_m, dtype=float)
    zone = np.asarray(zone_m, dtype=float)
    blocking = np.fmax(zone, body_m) + radii + margin_m
    body = np.where(np.isnan(zone), np.nan, radii + body_m)
    return np.where(np.isnan(zone), np.nan, blocking), body
