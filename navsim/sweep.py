"""The sweep: agents x N x seeds, in parallel through joblib, into the results store.

Every episode is a pure function of (scenario, agent, N, seed), so the table is the same for any
worker count, backend or completion order. Episodes run in worker processes (joblib's loky
by default, or an existing Dask cluster); the parent writes each row to the store as soon as
it arrives. Seeds are paired: at a given (N, seed) every agent flies the same world.
"""

from __future__ import annotations

import math
import os
import sys
import time
import traceback
from collections.abc import Iterator
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import joblib
import numpy as np

from navsim.agents import Agent
from navsim.config import Scenario
from navsim.episode import ground_truth_plan, run_episode
from navsim.scenario import ScenarioFile
from navsim.scoring import min_completion_time_s
from navsim.store import ResultStore, check_folder
from navsim.world import generate_world

if TYPE_CHECKING:
    from distributed import Client

BACKENDS = ("loky", "dask")
DASK_CONNECT_TIMEOUT_S = 30.0
"""How long to try reaching a Dask scheduler before giving up (distributed's own default)."""


class BackendError(RuntimeError):
    """The backend cannot run the sweep (Dask not installed, no scheduler at the address).

    Raised before anything is written; the message is one line.
    """


@dataclass(frozen=True)
class Cell:
    """One episode of the grid."""

    agent: str
    n_objects: int
    seed: int


def grid(spec: ScenarioFile) -> list[Cell]:
    """All episodes of a sweep, N-major, then seed, then agent.

    A partial run therefore holds complete (N, seed) pairs for paired comparison.
    """
    return [
        Cell(agent, n, seed)
        for n in spec.objects
        for seed in range(spec.seeds)
        for agent in spec.run_agents
    ]


def truth_path_length(scenario: Scenario, n_objects: int, seed: int) -> float:
    """Length in metres of the shortened A* path on the true occupancy; NaN if there is none."""
    return truth_path(scenario, n_objects, seed)[0]


@lru_cache(maxsize=512)
def truth_path(scenario: Scenario, n_objects: int, seed: int) -> tuple[float, float]:
    """(length m, T* s) of the shortened A* path on the true occupancy; NaNs if there is none.

    T* is the SCT reference time (``navsim.scoring.min_completion_time_s``). Cached per
    process: every agent at one (N, seed) shares the world.
    """
    world = generate_world(scenario.world, scenario.scoring, n_objects, seed)
    plan = ground_truth_plan(scenario, world)
    if plan is None:
        return math.nan, math.nan
    length = float(np.linalg.norm(np.diff(plan.waypoints_m, axis=0), axis=1).sum())
    fastest = min_completion_time_s(
        plan.waypoints_m, np.asarray(scenario.world.goal_m, dtype=float),
        scenario.world.goal_radius_m, max_accel_mps2=scenario.drone.max_accel_mps2,
        max_speed_mps=scenario.drone.max_speed_mps,
    )  # fmt: skip
    return length, fastest


def run_cell(scenario: Scenario, scenario_hash: str, agent: Agent, cell: Cell) -> dict:
    """Run one episode; never raises: a failure becomes a row with status 'error'."""
    key = {
        "scenario_hash": scenario_hash,
        "agent": cell.agent,
        "model": agent.model.name,
        "n_objects": cell.n_objects,
        "seed": cell.seed,
    }
    try:
        result = run_episode(scenario, agent, n_objects=cell.n_objects, seed=cell.seed)
        truth, fastest = truth_path(scenario, cell.n_objects, cell.seed)
    except Exception:  # noqa: BLE001 - the sweep records every failure and goes on
        return {**key, "status": "error", "error": traceback.format_exc()}
    truths = {"truth_path_m": truth, "truth_min_time_s": fastest}
    return {**result.to_dict(), **key, **truths, "status": "ok", "error": None}


@dataclass
class SweepOutcome:
    """What a sweep did."""

    total: int
    skipped: int
    ran: int
    errors: int
    elapsed_s: float
    interrupted: bool = False


def run_sweep(
    spec: ScenarioFile,
    folder: str | Path,
    *,
    jobs: int | None = None,
    backend: str = "loky",
    scheduler: str | None = None,
    progress: bool = True,
    command: str = "",
) -> SweepOutcome:
    """Run every missing episode of ``spec`` into the store in ``folder``.

    Args:
        spec: the scenario file (with any command-line overrides applied).
        folder: output folder; created if missing, refused if it holds another scenario.
        jobs: worker processes (default: all cores); 1 runs in this process.
        backend: "loky" (local processes) or "dask" (an existing cluster at ``scheduler``).
        scheduler: the Dask scheduler address, e.g. "tcp://127.0.0.1:8786".
        progress: show a progress bar on stderr.
        command: the command line, recorded in the manifest.

    Raises:
        StoreMismatch: ``folder`` holds another scenario's results (nothing is written).
        BackendError: Dask is not installed or no scheduler answers at ``scheduler`` within
            ``DASK_CONNECT_TIMEOUT_S`` (nothing is written).
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "dask" and not scheduler:
        raise ValueError("the dask backend needs --scheduler ADDRESS")
    scenario_hash = spec.content_hash
    check_folder(folder, scenario_hash)
    client = _dask_client(scheduler) if backend == "dask" else None
    try:
        return _run(spec, folder, scenario_hash, jobs, client, progress, command)
    finally:
        if client is not None:
            client.close()


def _dask_client(scheduler: str) -> Client:
    try:
        from distributed import Client
    except ImportError:
        raise BackendError(
            "the dask backend needs dask[distributed]: pip install 'navsim-openset[dask]'"
        ) from None
    try:
        return Client(scheduler, timeout=DASK_CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise BackendError(f"--scheduler {scheduler}: cannot connect: {first}") from None


def _run(
    spec: ScenarioFile,
    folder: str | Path,
    scenario_hash: str,
    jobs: int | None,
    client: Client | None,
    progress: bool,
    command: str,
) -> SweepOutcome:
    store = ResultStore(
        folder,
        scenario_hash=scenario_hash,
        scenario_text=spec.text,
        scenario_name=spec.scenario.name,
    )
    store.mark_started(command)
    done = store.done_keys(scenario_hash)
    cells = grid(spec)
    todo = [c for c in cells if (c.agent, c.n_objects, c.seed) not in done]
    start = time.perf_counter()
    errors = ran = 0
    interrupted = False
    bar = _progress_bar(len(todo), progress)
    try:
        for row in _execute(spec, scenario_hash, todo, jobs, client):
            store.put(row)
            ran += 1
            errors += row["status"] != "ok"
            bar.update(1)
            if errors:
                bar.set_postfix(errors=errors)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
        store.mark_finished()
        store.close()
    return SweepOutcome(
        total=len(cells),
        skipped=len(cells) - len(todo),
        ran=ran,
        errors=errors,
        elapsed_s=time.perf_counter() - start,
        interrupted=interrupted,
    )


def _execute(
    spec: ScenarioFile,
    scenario_hash: str,
    todo: list[Cell],
    jobs: int | None,
    client: Client | None,
) -> Iterator[dict]:
    """Rows of ``todo`` as they finish: on the Dask ``client``'s cluster, else local processes."""
    if not todo:
        return
    tasks = (
        joblib.delayed(run_cell)(spec.scenario, scenario_hash, spec.agents[c.agent], c)
        for c in todo
    )
    if client is not None:
        with joblib.parallel_config(backend="dask", client=client):
            yield from joblib.Parallel(return_as="generator_unordered")(tasks)
        return
    n_jobs = jobs or os.cpu_count() or 1
    if n_jobs == 1:
        for c in todo:
            yield run_cell(spec.scenario, scenario_hash, spec.agents[c.agent], c)
        return
    yield from joblib.Parallel(n_jobs=n_jobs, return_as="generator_unordered")(tasks)


def _progress_bar(total: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(
        total=total,
        unit="ep",
        desc="episodes",
        file=sys.stderr,
        disable=not enabled,
        dynamic_ncols=True,
        smoothing=0.05,
    )
