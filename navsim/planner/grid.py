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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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
        self._blocking_radius = np.full(len(self._centres), np.nan)
        self._axes = [(np.arange(n) + 0.5) * grid.cell_m for n in grid.shape]
        self._balls: dict[tuple[int, float], tuple] = {}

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

    @property
    def blocking_radius_m(self) -> np.ndarray:
        """(N,) blocking radius per sphere (clearance + radius + margin); NaN where none."""
        return self._blocking_radius.copy()

    def set(self, indices: np.ndarray, blocking_radius_m: np.ndarray) -> bool:
        """Give spheres ``indices`` new blocking radii (NaN: blocks nothing).

        Returns:
            True when at least one cell changed between free and blocked.
        """
        flipped = False
        for i, radius in zip(np.atleast_1d(indices), np.atleast_1d(blocking_radius_m)):
            old = self._blocking_radius[i]
            if old == radius or (np.isnan(old) and np.isnan(radius)):
                continue
            half = 0.5 * self.grid.margin_m
            if not np.isnan(old):
                flipped |= self._add(self._counts, i, old, -1)
                self._add(self._core_counts, i, old - half, -1)
            if not np.isnan(radius):
                flipped |= self._add(self._counts, i, radius, +1)
                self._add(self._core_counts, i, radius - half, +1)
            self._blocking_radius[i] = radius
        return flipped

    def _add(self, counts: np.ndarray, i: int, radius: float, delta: int) -> bool:
        if radius < 0:
            return False
        key = (int(i), float(radius))
        ball = self._balls.get(key)
        if ball is None:
            ball = self._balls[key] = self._ball(self._centres[i], radius)
        box, inside = ball
        if box is None:
            return False
        region = counts[box]
        before = region[inside] > 0
        region[inside] += delta
        return bool(np.any(before != (region[inside] > 0)))

    def _ball(self, centre: np.ndarray, radius: float):
        cell = self.grid.cell_m
        slices, offsets = [], []
        for axis, (c, n) in enumerate(zip(centre, self.grid.shape)):
            lo = max(0, math.ceil((c - radius) / cell - 0.5))
            hi = min(n - 1, math.floor((c + radius) / cell - 0.5))
            if lo > hi:
                return None, None
            slices.append(slice(lo, hi + 1))
            offsets.append(self._axes[axis][lo : hi + 1] - c)
        dx, dy, dz = offsets
        inside = (
            dx[:, None, None] ** 2 + dy[None, :, None] ** 2 + dz[None, None, :] ** 2
            <= radius * radius
        )
        return tuple(slices), inside


def blocking_radii(radii_m: np.ndarray, clearance_m: np.ndarray, margin_m: float) -> np.ndarray:
    """Clearance + radius + margin per object; NaN (no blocking) where the clearance is NaN."""
    return np.asarray(clearance_m, dtype=float) + np.asarray(radii_m, dtype=float) + margin_m
