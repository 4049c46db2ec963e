"""What an episode will cost, estimated before any starts, and the checks that refuse too much.

A scenario can ask for work that runs for hours or cannot fit in memory: a planner grid of
hundreds of millions of voxels (a kilometre-scale volume at 2 m cells), a million objects, or
more parallel episodes than the memory holds. ``work_problem`` finds these from the scenario
alone and returns a one-line refusal with the estimate; ``--allow-large`` skips the check.

The memory estimate is the arrays an episode allocates, from the code, as if every cell were
touched (a search that finds no path visits every cell it can reach); the planner's grids are
committed only where written (``navsim.planner.grid.lazy_zeros``), so an episode usually holds a
small part of this:

- per planner cell: the occupancy's count grid and the two the ways out use (2 bytes each, 4
  beyond 65,535 objects) and the two search workspaces, A* and the way out of a blocked cell
  (44 bytes each, ``navsim.planner.search._Workspace``): ``PLANNER_BYTES_PER_CELL``;
- per object: ``OBJECT_BYTES`` for its rows in the world, index, sampler, scorer, occupancy and
  episode arrays and its label stream once drawn (MuJoCo holds only the objects near the drone
  in large worlds, ``navsim.physics.physics_window``);
- per worker process: ``PROCESS_BYTES`` for the interpreter, numpy, numba and MuJoCo.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

from navsim.config import Scenario
from navsim.planner.grid import FINE_MAX_CELLS, VoxelGrid, count_dtype

COUNT_BYTES = 2
"""Bytes of one cell of a count grid (uint16; uint32 from 65,535 objects on)."""

WORKSPACE_BYTES = 44
"""Bytes of one cell of a search workspace (three 8-byte and five 4-byte arrays)."""

PLANNER_BYTES_PER_CELL = 3 * COUNT_BYTES + 2 * WORKSPACE_BYTES
"""Bytes per voxel if every one were touched: three count grids and two search workspaces."""

FEASIBILITY_BYTES_PER_CELL = WORKSPACE_BYTES + 8 + 4
"""Bytes per cell of a feasibility window: a search workspace, the flood's queue entry and its
four one-byte masks (``navsim.planner.feasibility``)."""

OBJECT_BYTES = 1_000
"""Bytes per object: about 250 for its rows in the per-object arrays and about 700 for its label
stream (a numpy Generator, made when the object is first drawn). Measured: a 1 km episode grows
by about 0.9 kB per object from N = 11,700 to N = 100,000."""

PROCESS_BYTES = 300 * 2**20
"""Resident memory of a process with navsim loaded and its kernels compiled (measured: about
210 MB after a small episode), per worker."""

MAX_CELLS = 10_000_000
"""Largest planner grid started without ``--allow-large`` (an assumption, not a physical
limit): 520 times the paper's 40 x 40 x 12 grid and 1.3 times the 1 km box's 500 x 500 x 30, up to
0.9 GB per episode if a search reached every cell."""

MAX_OBJECTS = 100_000
"""Largest N started without ``--allow-large`` (an assumption, not a physical limit): 400 times
the paper's densest world (N = 240). A control step costs what is near the drone, so N costs in
drawing the world and marking the ground truth's occupancy: measured in the 1 km box (oracle,
2 cores), N = 11,700 takes 0.2 s of ground truth and 0.5 s of episode, N = 100,000 2.5 s and
2.2 s (every mission blocked) and 330 MB in all; a million objects would take minutes."""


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


def estimate_episode(scenario: Scenario, n_objects: int) -> EpisodeEstimate:
    """Estimate what an episode at N = ``n_objects`` allocates, whatever the agent.

    An agent's belief costs what the grids already counted cost, so the estimate holds for
    every perception model. Each fine lattice the planner may use (``planner.fine_cells_m``, up
    to ``FINE_MAX_CELLS`` cells) adds a count grid and a search workspace per cell, and a
    feasibility proof one window of at most that size (``FEASIBILITY_BYTES_PER_CELL``).
    """
    grid = VoxelGrid(scenario.world.size_m, scenario.planner.cell_m)
    wider = count_dtype(n_objects).itemsize - COUNT_BYTES  # uint32 counts from 65,535 on
    per_cell = PLANNER_BYTES_PER_CELL + 3 * wider
    total = per_cell * math.prod(grid.shape) + OBJECT_BYTES * n_objects
    for cell_m in scenario.planner.fine_cells_m:
        cells = math.prod(VoxelGrid(scenario.world.size_m, cell_m).shape)
        if cells <= FINE_MAX_CELLS:
            total += (COUNT_BYTES + wider + WORKSPACE_BYTES) * cells
    finest = min(math.prod(grid.shape) * 64, FINE_MAX_CELLS)  # the truth's 0.5 m window
    return EpisodeEstimate(grid.shape, n_objects, total + FEASIBILITY_BYTES_PER_CELL * finest)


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
    *,
    workers: int = 1,
    available_bytes: int | None = None,
) -> str | None:
    """The reason to refuse this work before it starts, as one line; None if it fits.

    Args:
        scenario: the simulation parameters.
        objects: the N values to run.
        workers: episodes that will run at the same time.
        available_bytes: memory available (default: ``available_memory_bytes()``; the memory
            check is skipped where that is unknown).

    Returns:
        e.g. ``"the planner grid is 4000 x 4000 x 12 = 192,000,000 cells ..."``, ending in how
        to go on anyway (``--allow-large``).
    """
    largest = estimate_episode(scenario, max(objects))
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
            f"N = {largest.n_objects:,} objects is more than the {MAX_OBJECTS:,} checked (drawing "
            f"the world and the ground truth's occupancy grow with N), about "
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
