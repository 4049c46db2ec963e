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

import contextlib
import functools
import math
import mmap
from collections.abc import Iterator
from dataclasses import dataclass

import numba
import numpy as np

from navsim.spatial import SphereIndex, build_index


@dataclass(frozen=True)
class VoxelGrid:
    """Cubic cells of ``cell_m`` over [0, size] per axis; cell i spans [i, i + 1) * cell_m."""

    size_m: tuple[float, float, float]
    cell_m: float

    @functools.cached_property
    def shape(self) -> tuple[int, int, int]:
        """Cells per axis (40 x 40 x 12 for the paper's volume at 2 m)."""
        return tuple(max(1, math.ceil(s / self.cell_m - 1e-9)) for s in self.size_m)

    @property
    def margin_m(self) -> float:
        """Half a cell diagonal."""
        return 0.5 * math.sqrt(3.0) * self.cell_m

    def cell_of(self, point_m: np.ndarray) -> tuple[int, int, int]:
        """The cell containing a point; points on or beyond the boundary clip to the edge cells."""
        cell, shape = self.cell_m, self.shape
        x, y, z = (float(v) for v in point_m)
        return (
            min(max(math.floor(x / cell), 0), shape[0] - 1),
            min(max(math.floor(y / cell), 0), shape[1] - 1),
            min(max(math.floor(z / cell), 0), shape[2] - 1),
        )

    def centres_of(self, cells: np.ndarray) -> np.ndarray:
        """(K, 3) cell indices -> (K, 3) cell-centre coordinates in metres."""
        return (np.asarray(cells, dtype=float) + 0.5) * self.cell_m


FINE_MAX_CELLS = 2_000_000
"""Largest fine lattice a plan or a feasibility proof uses (an assumption, a cost choice): the
paper's volume at 0.5 m is 1,228,800 cells, about 57 MB if a search reached every one. A larger
world keeps its coarse planner (and leaves what the coarse proofs do not decide undecided)."""


def lazy_zeros(shape: tuple[int, ...] | int, dtype: np.dtype | type) -> np.ndarray:
    """A zero-filled array whose memory is committed only where it is written (4 KB pages).

    An anonymous private mapping: untouched pages cost no memory, and no transparent huge
    pages are asked for (numpy asks for them on large arrays, which makes one write commit
    2 MB), so a grid-sized array costs what a search or a belief actually touches. Falls back
    to ``np.zeros`` where the platform has no such mapping.
    """
    count = int(np.prod(shape))
    nbytes = max(1, count * np.dtype(dtype).itemsize)
    try:
        memory = mmap.mmap(-1, nbytes, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
    except (AttributeError, OSError, ValueError):
        return np.zeros(shape, dtype=dtype)
    if hasattr(mmap, "MADV_NOHUGEPAGE"):
        memory.madvise(mmap.MADV_NOHUGEPAGE)
    return np.frombuffer(memory, dtype=dtype, count=count).reshape(shape)


def count_dtype(n_objects: int) -> np.dtype:
    """The dtype of a count grid over ``n_objects`` objects: uint16, uint32 from 65,535 on."""
    return np.dtype(np.uint16 if n_objects < np.iinfo(np.uint16).max else np.uint32)


class Occupancy:
    """Blocked cells of a grid under a set of inflated spheres that change one at a time.

    Each grid is a count per cell of the spheres that cover it, 2 bytes a cell (4 beyond 65,535
    objects, so a count can never overflow), committed only where a belief writes. The core and
    body counts serve only ways out of blocked cells: they are made from the current belief the
    first time a way out needs them (``ways_out``) and kept up to date from then on, so an
    episode that never starts in a blocked cell, or the ground truth's plan, never makes them.

    Args:
        grid: the voxel grid.
        centres_m: (N, 3) sphere centres; their number and positions never change.
        index: their spatial index (``navsim.spatial``), where the caller has one.
        reports_flips: whether ``set`` tells if a cell flipped (False: it always says no, and
            costs less: a fine lattice's flips concern no one).
    """

    def __init__(
        self,
        grid: VoxelGrid,
        centres_m: np.ndarray,
        index: SphereIndex | None = None,
        *,
        reports_flips: bool = True,
    ) -> None:
        self.grid = grid
        self._reports_flips = reports_flips
        self._centres = np.ascontiguousarray(centres_m, dtype=np.float64).reshape(-1, 3)
        n = len(self._centres)
        self._dtype = count_dtype(n)
        self._counts = lazy_zeros(grid.shape, self._dtype)
        self._core_counts: np.ndarray | None = None
        self._body_counts: np.ndarray | None = None
        self._blocking_radius = np.full(n, np.nan)
        self._body_radius = np.full(n, np.nan)
        self.max_blocking_radius_m = 0.0
        self.max_body_radius_m = 0.0
        # a box holding every blocking sphere ever set (it never shrinks)
        self.box_m = np.array([[np.inf] * 3, [-np.inf] * 3])
        self._index = index
        self._fine: dict[float, Occupancy] = {}  # by cell edge
        self._pending: dict[float, dict[int, None]] = {}  # spheres changed since, by cell edge
        # by cell edge, the last fine search of this belief that found nothing, kept for the
        # planner (``navsim.planner.plan.DeadEnd``): what it proves outlives later changes
        self.dead_ends: dict[float, object] = {}

    @property
    def ways_out_made(self) -> bool:
        """The grids of ``ways_out`` exist (made the first time a way out is needed)."""
        return self._core_counts is not None

    @property
    def index(self) -> SphereIndex:
        """The spatial index of the centres (built on first use where none was given)."""
        if self._index is None:
            size = tuple(float(n * self.grid.cell_m) for n in self.grid.shape)
            self._index = build_index(self._centres, np.zeros(len(self._centres)), size)
        return self._index

    @property
    def counts(self) -> np.ndarray:
        """(nx, ny, nz) unsigned counts of blocking spheres per cell (read only: nonzero blocks)."""
        return self._counts

    def is_blocked(self, cell: tuple[int, int, int]) -> bool:
        """True where at least one believed object blocks the cell."""
        return bool(self._counts[cell])

    @property
    def blocked(self) -> np.ndarray:
        """(nx, ny, nz) bool: True where at least one believed object blocks the cell."""
        return self._counts > 0

    def ways_out(self) -> tuple[np.ndarray, np.ndarray]:
        """(core counts, body counts) per cell, made from the current belief on first use."""
        if self._core_counts is None:
            self._core_counts = lazy_zeros(self.grid.shape, self._dtype)
            self._body_counts = lazy_zeros(self.grid.shape, self._dtype)
            half = 0.5 * self.grid.margin_m
            for i in np.flatnonzero(~np.isnan(self._blocking_radius)):
                self._add(self._core_counts, i, self._blocking_radius[i] - half, +1)
            for i in np.flatnonzero(~np.isnan(self._body_radius)):
                self._add(self._body_counts, i, self._body_reach(self._body_radius[i]), +1)
        return self._core_counts, self._body_counts

    def refined(self, cell_m: float) -> Occupancy:
        """The same belief on a lattice of ``cell_m`` cells, made on first use, then kept.

        A believed sphere of zone radius R (clearance + radius, raised to the body as in
        ``belief_radii``) blocks every fine cell whose centre lies within sqrt(R^2 + m^2),
        m = half a fine cell diagonal: the straight step between two free fine centres (at
        most a cell diagonal long) then keeps R from every believed centre, since of two points
        at distance >= D from a centre the segment between them passes no closer than
        sqrt(D^2 - (L / 2)^2). From then on ``set`` records what changes and the next call
        applies it, each sphere once at its latest radius (a label that flips back and forth
        between two calls costs nothing). Its flips are not reported by ``set``: a plan made
        on it is checked against each changed zone by whoever flies it.
        """
        fine, pending = self._fine.get(cell_m), self._pending.get(cell_m)
        if fine is None:
            fine = Occupancy(VoxelGrid(self.grid.size_m, cell_m), self._centres, self._index,
                             reports_flips=False)  # fmt: skip
            held = np.flatnonzero(~np.isnan(self._blocking_radius))
            fine.set(held, self._fine_radii(self._blocking_radius[held], fine.grid))
            self._fine[cell_m] = fine
        elif pending:
            indices = np.fromiter(pending, dtype=np.int64, count=len(pending))
            fine.set(indices, self._fine_radii(self._blocking_radius[indices], fine.grid))
        self._pending[cell_m] = {}
        return fine

    @contextlib.contextmanager
    def replaced(self, indices: np.ndarray, blocking_m: np.ndarray) -> Iterator[None]:
        """Spheres ``indices`` with blocking radii ``blocking_m`` for the duration, then back.

        The counts are changed in place (no grid is copied): nothing else may use this
        occupancy meanwhile. With no indices it changes nothing.
        """
        indices = np.asarray(indices, dtype=np.int64)
        if not indices.size:
            yield
            return
        before = self._blocking_radius[indices].copy()
        self.set(indices, blocking_m)
        try:
            yield
        finally:
            self.set(indices, before)

    def _fine_radii(self, blocking_m: np.ndarray, fine: VoxelGrid) -> np.ndarray:
        """Fine blocking radii, sqrt(R^2 + m^2), of coarse blocking radii (R + margin)."""
        zone = np.asarray(blocking_m, dtype=float) - self.grid.margin_m
        return np.sqrt(zone * zone + fine.margin_m**2)

    @property
    def zone_radii(self) -> np.ndarray:
        """(N,) believed zone radius per sphere, clearance + radius (raised to the body); NaN none.

        The blocking radius less the margin: what a plan between fine cells keeps exactly.
        """
        return self._blocking_radius - self.grid.margin_m

    @property
    def core_blocked(self) -> np.ndarray:
        """(nx, ny, nz) bool: True where a cell centre lies inside a believed sphere's core.

        The core is the sphere with half the margin: clearance + radius + margin / 2.
        """
        return self.ways_out()[0] > 0

    def core_blocked_except(self, indices: np.ndarray) -> np.ndarray:
        """``core_blocked`` as if spheres ``indices`` had no core (the zones a drone is in)."""
        with self.cores_removed(indices) as cores:
            return cores > 0

    @contextlib.contextmanager
    def cores_removed(self, indices: np.ndarray) -> Iterator[np.ndarray]:
        """The core counts with spheres ``indices`` taken out, put back on leaving the block.

        The counts are changed in place for the duration (no grid is copied): nothing else may
        use this occupancy meanwhile.
        """
        cores, _ = self.ways_out()
        half = 0.5 * self.grid.margin_m
        removed = [int(i) for i in np.atleast_1d(indices) if not np.isnan(self._blocking_radius[i])]
        for i in removed:
            self._add(cores, i, self._blocking_radius[i] - half, -1)
        try:
            yield cores
        finally:
            for i in removed:
                self._add(cores, i, self._blocking_radius[i] - half, +1)

    @property
    def body_blocked(self) -> np.ndarray:
        """(nx, ny, nz) bool: True where a step from the cell centre could touch a body.

        Marked are the centres within sqrt(B^2 + m^2) of a believed obstacle of body radius B.
        """
        return self.ways_out()[1] > 0

    @property
    def blocking_radius_m(self) -> np.ndarray:
        """(N,) blocking radius per sphere (clearance + radius + margin); NaN where none."""
        return self._blocking_radius.copy()

    @property
    def blocking_radii(self) -> np.ndarray:
        """``blocking_radius_m`` without the copy: a read-only view that follows ``set``."""
        view = self._blocking_radius.view()
        view.setflags(write=False)
        return view

    @property
    def body_radii(self) -> np.ndarray:
        """``body_radius_m`` without the copy: a read-only view that follows ``set``."""
        view = self._body_radius.view()
        view.setflags(write=False)
        return view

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
        made = self._core_counts is not None
        extremes = np.array([self.max_blocking_radius_m, self.max_body_radius_m])
        flipped = _set_many(
            self._counts,
            self._core_counts if made else self._counts,
            self._body_counts if made else self._counts,
            made,
            self._centres,
            self._blocking_radius,
            self._body_radius,
            np.asarray(indices, dtype=np.int64),
            blocking,
            bodies,
            0.5 * self.grid.margin_m,
            self.grid.margin_m,
            self.grid.cell_m,
            self.box_m,
            extremes,
            self._reports_flips,
        )
        self.max_blocking_radius_m, self.max_body_radius_m = float(extremes[0]), float(extremes[1])
        for pending in self._pending.values():
            pending.update(dict.fromkeys(indices.tolist()))
        return bool(flipped)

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

    Only the sphere's bounding box is visited, one z column at a time. Returns True when a
    cell changed between zero and non-zero.
    """
    return _ball(counts, cx, cy, cz, radius, delta, cell, True)


@numba.njit(cache=True)
def _add_ball_quiet(counts, cx, cy, cz, radius, delta, cell):
    """``_add_ball`` without telling whether a cell flipped (it always returns False)."""
    return _ball(counts, cx, cy, cz, radius, delta, cell, False)


@numba.njit(cache=True, inline="always")
def _ball(counts, cx, cy, cz, radius, delta, cell, flips):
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
            across = dx * dx + dy * dy
            if across > r2:
                continue
            lo, hi = _column(across, cz, r2, cell, z0, z1)
            if flips:
                for iz in range(lo, hi + 1):
                    before = counts[ix, iy, iz] > 0
                    counts[ix, iy, iz] += delta
                    if before != (counts[ix, iy, iz] > 0):
                        flipped = True
            else:
                for iz in range(lo, hi + 1):
                    counts[ix, iy, iz] += delta
    return flipped


@numba.njit(cache=True, inline="always")
def _within(across, iz, cz, r2, cell):
    """The ball's rule for cell iz of a column: its centre within the radius (r2 = radius^2)."""
    dz = (iz + 0.5) * cell - cz
    return across + dz * dz <= r2


@numba.njit(cache=True, inline="always")
def _column(across, cz, r2, cell, z0, z1):
    """The cells (lo .. hi) of a z column inside the ball, exactly those of ``_within``.

    The half chord sqrt(r^2 - across) gives the ends up to a rounding, far less than a cell:
    from one cell beyond each, the ends move in to where the rule holds. It holds on one run
    of cells (the rounded dz grows with iz, the rounded sum with |dz|), so those are its ends.
    """
    half = math.sqrt(r2 - across)
    lo = max(z0, math.ceil((cz - half) / cell - 0.5) - 1)
    hi = min(z1, math.floor((cz + half) / cell - 0.5) + 1)
    while lo <= hi and not _within(across, lo, cz, r2, cell):
        lo += 1
    while hi >= lo and not _within(across, hi, cz, r2, cell):
        hi -= 1
    return lo, hi


@numba.njit(cache=True)
def _set_many(counts, cores, body_counts, made, centres, blocking, body_radius, indices,
              new_blocking, new_body, half, margin, cell, box, extremes, flips):  # fmt: skip
    """``Occupancy.set`` in one call; True if a blocked cell flipped.

    Per sphere in order, its old balls are taken out and its new ones added (cores and bodies
    only where ``made``). Without ``flips`` it never says a cell flipped, and costs less.

    ``box`` (low and high corners) grows to hold every blocking sphere set, ``extremes``
    (largest blocking radius, largest body radius) to hold their radii.
    """
    flipped = False
    for k in range(indices.shape[0]):
        i = indices[k]
        cx, cy, cz = centres[i, 0], centres[i, 1], centres[i, 2]
        old, radius = blocking[i], new_blocking[k]
        if not (old == radius or (old != old and radius != radius)):
            if old == old:
                if old >= 0 and flips:
                    flipped |= _add_ball(counts, cx, cy, cz, old, -1, cell)
                elif old >= 0:
                    _add_ball_quiet(counts, cx, cy, cz, old, -1, cell)
                if made and old - half >= 0:
                    _add_ball_quiet(cores, cx, cy, cz, old - half, -1, cell)
            if radius == radius:
                if radius >= 0 and flips:
                    flipped |= _add_ball(counts, cx, cy, cz, radius, 1, cell)
                elif radius >= 0:
                    _add_ball_quiet(counts, cx, cy, cz, radius, 1, cell)
                if made and radius - half >= 0:
                    _add_ball_quiet(cores, cx, cy, cz, radius - half, 1, cell)
                extremes[0] = max(extremes[0], radius)
                for j in range(3):
                    box[0, j] = min(box[0, j], centres[i, j] - radius)
                    box[1, j] = max(box[1, j], centres[i, j] + radius)
            blocking[i] = radius
        old_body, body = body_radius[i], new_body[k]
        if not (old_body == body or (old_body != old_body and body != body)):
            if made:
                if old_body == old_body:
                    reach = math.sqrt(old_body * old_body + margin * margin)
                    _add_ball_quiet(body_counts, cx, cy, cz, reach, -1, cell)
                if body == body:
                    reach = math.sqrt(body * body + margin * margin)
                    _add_ball_quiet(body_counts, cx, cy, cz, reach, 1, cell)
            if body == body:
                extremes[1] = max(extremes[1], body)
            body_radius[i] = body
    return flipped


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
    radii, zone = np.broadcast_arrays(np.asarray(radii_m, dtype=float),
                                      np.asarray(zone_m, dtype=float))  # fmt: skip
    flat = np.ascontiguousarray(radii).ravel(), np.ascontiguousarray(zone).ravel()
    blocking, body = _belief_radii(*flat, body_m, margin_m)
    return blocking.reshape(radii.shape), body.reshape(radii.shape)


@numba.njit(cache=True, inline="always")
def sphere_radii(zone, radius, body_m, margin):
    """``belief_radii`` of one object: (blocking, body) radii, both NaN where ``zone`` is NaN."""
    if zone != zone:
        return np.nan, np.nan
    return max(zone, body_m) + radius + margin, radius + body_m


@numba.njit(cache=True)
def _belief_radii(radii, zone, body_m, margin):
    blocking = np.empty(radii.shape[0])
    body = np.empty(radii.shape[0])
    for k in range(radii.shape[0]):
        blocking[k], body[k] = sphere_radii(zone[k], radii[k], body_m, margin)
    return blocking, body
