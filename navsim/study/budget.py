"""What an episode will cost, estimated before any starts, and the checks that refuse too much.

A scenario can ask for work that runs for hours or cannot fit in memory: a planner grid of
hundreds of millions of voxels (a kilometre-scale volume at 2 m cells), a million objects, or
more parallel episodes than the memory holds. ``work_problem`` finds these from the scenario
alone and returns a one-line refusal with the estimate; ``--allow-large`` skips the check.

The memory estimate is the arrays an episode allocates, from the code:

- per planner cell: the occupancy's two int32 count grids (8 B), the eight 8-byte arrays of
  each of the two search workspaces (A*, and the way out of a blocked cell, allocated the first
  time one is needed: 128 B) and the bool blocked grid of a plan (1 B):
  ``PLANNER_BYTES_PER_CELL``;
- per object: the occupancy's cached masks of the cells it blocks, one for each clearance its
  labels may give it and one for each core (a bool per cell of the object's bounding box), plus
  ``OBJECT_BYTES`` for its MuJoCo geom and its rows in the world, sampler and scorer arrays;
- per worker process: ``PROCESS_BYTES`` for the interpreter, numpy, numba and MuJoCo.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from navsim.config import Scenario
from navsim.perception.model import PerceptionModel
from navsim.planner.grid import VoxelGrid

PLANNER_BYTES_PER_CELL = 2 * 4 + 2 * 8 * 8 + 1
"""Bytes allocated per voxel: two int32 count grids, two search workspaces of eight 8-byte
arrays each, one bool grid."""

OBJECT_BYTES = 1_000
"""Bytes per object besides its masks: about 700 for its MuJoCo geom in the model and the data
(measured with mujoco 4.0: mj_sizeModel grows 560 B per geom, the data 130 B) and about 300 for
its rows in the per-object arrays."""

PROCESS_BYTES = 300 * 2**20
"""Resident memory of a process with navsim loaded (measured: about 280 MB), per worker."""

MAX_CELLS = 10_000_000
"""Largest planner grid started without ``--allow-large`` (an assumption, not a physical
limit): 520 times the paper's 40 x 40 x 12 grid, about 0.7 GB per episode; an A* search that
finds no path visits every cell of it."""

MAX_OBJECTS = 10_000
"""Largest N started without ``--allow-large`` (an assumption, not a physical limit): 40 times
the paper's densest world (N = 240). Sensing tests every object at every control step and
MuJoCo's model build grows faster than N: an N = 30,000 episode takes about 25 s on a 2-core
machine, a million objects hours."""


@dataclass(frozen=True)
class EpisodeEstimate:
    """What one episode allocates.

    Attributes:
        grid_shape: planner cells per axis.
        n_objects: N.
        bytes: estimated bytes the episode allocates (process overhead not included).
    """

    grid_shape: tuple[int, int, int]
    n_objects: int
    bytes: int

    @property
    def cells(self) -> int:
        """Planner cells in all."""
        return math.prod(self.grid_shape)


def _mask_cells(radius_m: float, grid: VoxelGrid) -> int:
    """Cells of the bounding box of a ball of ``radius_m``, clipped to the grid."""
    per_axis = [min(n, math.floor(2 * radius_m / grid.cell_m) + 1) for n in grid.shape]
    return math.prod(per_axis)


def estimate_episode(
    scenario: Scenario, n_objects: int, models: Iterable[PerceptionModel]
) -> EpisodeEstimate:
    """Estimate what an episode at N = ``n_objects`` allocates, for the costliest of ``models``."""
    grid = VoxelGrid(scenario.world.size_m, scenario.planner.cell_m)
    largest_radius = scenario.world.radius_range_m[1]
    masks = 0
    for model in models:
        clearances = [c for c in model.clearance_m if c is not None]
        blocking = [c + largest_radius + grid.margin_m for c in clearances]
        cells = sum(
            _mask_cells(r, grid) + _mask_cells(r - grid.margin_m / 2, grid) for r in blocking
        )
        masks = max(masks, cells)
    per_object = OBJECT_BYTES + masks
    total = PLANNER_BYTES_PER_CELL * math.prod(grid.shape) + per_object * n_objects
    return EpisodeEstimate(grid.shape, n_objects, total)


def available_memory_bytes() -> int | None:
    """Memory available to new processes (Linux MemAvailable, else free pages); None if unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def gib(n_bytes: float) -> str:
    """Bytes as GiB with one decimal (two below 1 GiB)."""
    value = n_bytes / 2**30
    return f"{value:.1f} GiB" if value >= 1 else f"{value:.2f} GiB"


def work_problem(
    scenario: Scenario,
    objects: Sequence[int],
    models: Iterable[PerceptionModel],
    *,
    workers: int = 1,
    available_bytes: int | None = None,
) -> str | None:
    """The reason to refuse this work before it starts, as one line; None if it fits.

    Args:
        scenario: the simulation parameters.
        objects: the N values to run.
        models: the perception models of the agents to run.
        workers: episodes that will run at the same time.
        available_bytes: memory available (default: ``available_memory_bytes()``; the memory
            check is skipped where that is unknown).

    Returns:
        e.g. ``"the planner grid is 4000 x 4000 x 12 = 192,000,000 cells ..."``, ending in how
        to go on anyway (``--allow-large``).
    """
    models = list(models)
    largest = estimate_episode(scenario, max(objects), models)
    shape = " x ".join(str(n) for n in largest.grid_shape)
    anyway = "--allow-large starts it anyway"
    if largest.cells > MAX_CELLS:
        return (
            f"the planner grid is {shape} = {largest.cells:,} cells (world.size_m / "
            f"planner.cell_m), more than the {MAX_CELLS:,} checked; an episode needs about "
            f"{gib(largest.bytes)}: coarsen planner.cell_m or shrink world.size_m, or {anyway}"
        )
    if largest.n_objects > MAX_OBJECTS:
        return (
            f"N = {largest.n_objects:,} objects is more than the {MAX_OBJECTS:,} checked (every "
            f"control step senses every object; MuJoCo's build grows faster than N), about "
            f"{gib(largest.bytes)} per episode: fewer objects, or {anyway}"
        )
    available = available_memory_bytes() if available_bytes is None else available_bytes
    needed = workers * (PROCESS_BYTES + largest.bytes)
    if available is not None and needed > available:
        return (
            f"{workers} worker{'s' if workers > 1 else ''} need about {gib(needed)} "
            f"({gib(largest.bytes)} per episode at N = {largest.n_objects}, planner grid "
            f"{shape}), {gib(available)} is available: fewer --jobs, a coarser planner.cell_m "
            f"or a smaller world.size_m, or {anyway}"
        )
    return None
