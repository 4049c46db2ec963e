"""The sweep: agents x N x seeds, in parallel through joblib, into the results store.

Every episode is a pure function of (scenario, agent, N, seed), so the table is the same for any
worker count, backend or completion order. Episodes run in worker processes (local loky
processes by default, ``navsim.study.workers``; or an existing Dask cluster through joblib); the
parent writes each row to the store as soon as it arrives. A local worker that crashes or runs
past ``episode_timeout_s`` costs only its episode, stored as an error row that says why.
Seeds are paired: at a given (N, seed) every agent flies the same world.
"""

from __future__ import annotations

import json
import math
import numbers
import os
import pickle
import signal
import sys
import time
import traceback
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import cloudpickle
import joblib

from navsim.agents import Agent
from navsim.config import Scenario
from navsim.episode import run_episode
from navsim.kernels import compile_for
from navsim.stages import Stages
from navsim.study.scenario import BASE_VARIANT, ScenarioFile, Variant
from navsim.study.store import ResultStore, check_folder, read_manifest
from navsim.study.workers import Lost, WorkerPool

if TYPE_CHECKING:
    from distributed import Client

BACKENDS = ("loky", "dask")
RESULTS_DIR = Path("results")
"""Where sweeps go by default (``results/<scenario>-<timestamp>``), relative to the working
directory; ``navsim sweep --resume`` looks here."""
DASK_CONNECT_TIMEOUT_S = 30.0
"""How long to try reaching a Dask scheduler before giving up (distributed's own default)."""

FAULT_ENV = "NAVSIM_TEST_FAULT"
"""Fault injection for navsim's own tests, unset in any real use. ``kill:AGENT:N:SEED`` makes
that episode SIGKILL the process running it; ``sleep:AGENT:N:SEED`` makes it sleep for an hour
instead of flying; several are comma-separated. It lets the tests crash and stall real worker
processes, which no valid scenario does on purpose."""


class BackendError(RuntimeError):
    """The backend cannot run the sweep (Dask not installed, no scheduler at the address).

    Raised before anything is written; the message is one line.
    """


@dataclass(frozen=True)
class Cell:
    """One episode of the grid; ``variant`` names a ``[sweep.vary]`` variant."""

    agent: str
    n_objects: int
    seed: int
    variant: str = BASE_VARIANT


def grid(spec: ScenarioFile) -> list[Cell]:
    """All episodes of a sweep, N-major, then seed, then variant, then agent.

    A partial run therefore holds complete (N, seed) pairs for paired comparison.
    """
    variants = [v.name for v in spec.variants]
    return [
        Cell(agent, n, seed, variant)
        for n in spec.objects
        for seed in range(spec.seeds)
        for variant in variants
        for agent in spec.run_agents
    ]


def _cell_key(scenario_hash: str, agent: Agent, cell: Cell) -> dict:
    return {
        "scenario_hash": scenario_hash,
        "agent": cell.agent,
        "model": agent.model.name,
        "n_objects": cell.n_objects,
        "seed": cell.seed,
    }


def _injected_fault(cell: Cell) -> None:
    """Act on ``FAULT_ENV`` (tests only): kill this process or stall, where it names ``cell``."""
    for item in filter(None, os.environ.get(FAULT_ENV, "").split(",")):
        action, _, target = item.partition(":")
        if target.rsplit(":", 2) == [cell.agent, str(cell.n_objects), str(cell.seed)]:
            if action == "kill":
                os.kill(os.getpid(), signal.SIGKILL)
            elif action == "sleep":
                time.sleep(3600)


def run_cell(
    scenario: Scenario,
    scenario_hash: str,
    agent: Agent,
    cell: Cell,
    stages: Stages | bytes | None = None,
) -> dict:
    """Run one episode; never raises: a failure becomes a row with status 'error'.

    ``stages`` may come cloudpickled (bytes), as they travel to worker processes: a class
    defined in the user's own script does not import there by name.
    """
    key = _cell_key(scenario_hash, agent, cell)
    _injected_fault(cell)
    try:
        if isinstance(stages, bytes):
            stages = pickle.loads(stages)
        planner, controller = (None, None) if stages is None else stages.build(scenario)
        result = run_episode(
            scenario, agent, n_objects=cell.n_objects, seed=cell.seed, planner=planner,
            controller=controller,
        )  # fmt: skip
    except Exception as exc:  # noqa: BLE001 - the sweep records every failure and goes on
        if caused_by_interrupt(exc):
            raise KeyboardInterrupt from None  # a Ctrl-C that compiled code wrapped: stop
        return {**key, "status": "error", "error": traceback.format_exc()}
    return {**result.to_dict(), **key, "status": "ok", "error": None}


def caused_by_interrupt(exc: BaseException) -> bool:
    """True when a KeyboardInterrupt is among the causes of ``exc``.

    A Ctrl-C that lands while compiled code calls back into Python (numba unpickling a
    constant, say) comes out as a ``SystemError`` whose cause is the interrupt: that is the
    user stopping the sweep, not an episode failing.
    """
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def lost_row(scenario_hash: str, agent: Agent, cell: Cell, lost: Lost) -> dict:
    """The error row of an episode whose worker died or passed the time limit."""
    kind = "EpisodeTimeout" if lost.timed_out else "WorkerLost"
    return {
        **_cell_key(scenario_hash, agent, cell),
        "status": "error",
        "error": f"{kind}: {lost.reason}",
    }


@dataclass
class SweepOutcome:
    """What a sweep did."""

    total: int
    skipped: int
    ran: int
    errors: int
    elapsed_s: float
    interrupted: bool = False
    workers: int = 1  # local worker processes (1: possibly this process); 0 on a Dask cluster
    crashed: int = 0
    timed_out: int = 0


def run_sweep(
    spec: ScenarioFile,
    folder: str | Path,
    *,
    jobs: int | None = None,
    backend: str = "loky",
    scheduler: str | None = None,
    progress: bool = True,
    command: str = "",
    episode_timeout_s: float | None = None,
    recompute: bool = False,
    stages: Stages | None = None,
) -> SweepOutcome:
    """Run every missing episode of ``spec`` into the store in ``folder``.

    Args:
        spec: the scenario file (with any command-line overrides applied).
        folder: output folder; created if missing, refused if it holds another scenario or
            rows of another navsim version.
        jobs: worker processes (default: all cores), never more than the episodes to run;
            1 runs in this process (unless ``episode_timeout_s`` is set).
        backend: "loky" (local processes) or "dask" (an existing cluster at ``scheduler``).
        scheduler: the Dask scheduler address, e.g. "tcp://127.0.0.1:8786".
        progress: show a progress bar on stderr.
        command: the command line, recorded in the manifest.
        episode_timeout_s: wall-clock limit per episode in seconds (loky only); an episode past
            it is stopped and stored as an error row.
        recompute: delete every stored row first and run the whole grid (also accepts a folder
            written by another navsim version).
        stages: a planner and/or controller of your own for every episode (``Stages``); the
            store is then keyed by the scenario and the stages' name together.

    Raises:
        StoreMismatch: ``folder`` holds another scenario's results, or (without ``recompute``)
            rows of another navsim version (nothing is written).
        BackendError: Dask is not installed or no scheduler answers at ``scheduler`` within
            ``DASK_CONNECT_TIMEOUT_S`` (nothing is written).
        TypeError, ValueError: an argument of the wrong type or out of range; the message names
            it (nothing is written).
    """
    _check_sweep_arguments(
        spec, folder, jobs, backend, scheduler, progress, command, episode_timeout_s, recompute,
        stages,
    )  # fmt: skip
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "dask" and not scheduler:
        raise ValueError("the dask backend needs --scheduler ADDRESS")
    if backend == "dask" and episode_timeout_s is not None:
        raise ValueError("an episode time limit needs the loky backend")
    scenario_hash = spec.content_hash if stages is None else stages.key(spec.content_hash)
    check_folder(folder, scenario_hash, recompute=recompute)
    client = _dask_client(scheduler) if backend == "dask" else None
    existing = None if recompute else (read_manifest(folder) or {}).get("variants")
    store = ResultStore(
        folder,
        scenario_hash=scenario_hash,
        scenario_text=spec.text,
        scenario_name=spec.scenario.name,
        recompute=recompute,
        extra=_manifest_extra(spec, stages, existing),
    )
    try:
        return _run(
            spec, store, scenario_hash, jobs, client, progress, command, episode_timeout_s, stages
        )
    finally:
        store.close()
        if client is not None:
            client.close()


def _check_sweep_arguments(
    spec, folder, jobs, backend, scheduler, progress, command, episode_timeout_s, recompute, stages
) -> None:
    """Refuse an argument of ``run_sweep`` of the wrong type or out of range, naming it."""
    kinds = (
        ("spec", spec, ScenarioFile, "a ScenarioFile (navsim.study.scenario.load_scenario)"),
        ("folder", folder, (str, os.PathLike), "a folder's path"),
        ("backend", backend, str, f"one of {BACKENDS}"),
        ("scheduler", scheduler, (str, type(None)), "an address or None"),
        ("progress", progress, bool, "True or False"),
        ("command", command, str, "text"),
        ("recompute", recompute, bool, "True or False"),
        ("stages", stages, (Stages, type(None)), "a navsim.stages.Stages or None"),
    )
    for name, value, kind, what in kinds:
        if not isinstance(value, kind):
            raise TypeError(f"{name} must be {what}, got {type(value).__name__}")
    if os.path.exists(folder) and not os.path.isdir(folder):
        raise ValueError(f"folder must be a folder, got {os.fspath(folder)!r}: it is a file")
    if jobs is not None:
        if not isinstance(jobs, numbers.Integral) or isinstance(jobs, bool):
            raise TypeError(f"jobs must be an integer >= 1 or None, got {type(jobs).__name__}")
        if jobs < 1:
            raise ValueError(f"jobs must be an integer >= 1 or None (all cores), got {jobs!r}")
    if episode_timeout_s is not None:
        if not isinstance(episode_timeout_s, numbers.Real) or isinstance(episode_timeout_s, bool):
            raise TypeError(
                "episode_timeout_s must be a number of seconds > 0 or None, got "
                f"{type(episode_timeout_s).__name__}"
            )
        if not 0 < episode_timeout_s < math.inf:
            raise ValueError(
                f"episode_timeout_s must be a finite number of seconds > 0 or None, got "
                f"{episode_timeout_s!r}"
            )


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


def worker_count(jobs: int | None, episodes: int) -> int:
    """Worker processes for ``episodes`` episodes: ``jobs`` (default: all cores), capped.

    Never more than one per episode (``--jobs 500`` for 2 episodes starts 2), at least one.
    """
    return max(1, min(jobs or os.cpu_count() or 1, episodes))


def _manifest_extra(
    spec: ScenarioFile, stages: Stages | None, existing: str | None = None
) -> dict[str, str] | None:
    extra = {}
    if spec.added_agents:
        extra["added_agents"] = json.dumps(spec.added_agents)
    if stages is not None:
        extra["stages"] = stages.name
    if spec.varied:
        extra["variants"] = json.dumps(variants_manifest(spec, stages, existing))
    return extra or None


def variants_manifest(
    spec: ScenarioFile, stages: Stages | None = None, existing: str | None = None
) -> dict[str, dict]:
    """The manifest's ``variants`` entry: row hash -> {"name", "values"} of every variant.

    Merged with an ``existing`` entry (JSON), so a folder resumed with another grid still
    names the variants an earlier run stored.
    """
    found = json.loads(existing) if existing else {}
    for variant in spec.variants:
        key = variant.content_hash if stages is None else stages.key(variant.content_hash)
        found[key] = {"name": variant.name, "values": _plain_values(variant.values)}
    return found


def _plain_values(values: dict[str, object]) -> dict[str, object]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in values.items()}


def _run(
    spec: ScenarioFile,
    store: ResultStore,
    scenario_hash: str,
    jobs: int | None,
    client: Client | None,
    progress: bool,
    command: str,
    episode_timeout_s: float | None,
    stages: Stages | None,
) -> SweepOutcome:
    store.mark_started(command)
    variants = {v.name: v for v in spec.variants}
    hashes = {
        name: v.content_hash if stages is None else stages.key(v.content_hash)
        for name, v in variants.items()
    }
    done = {(name, *key) for name, h in hashes.items() for key in store.done_keys(h)}
    cells = grid(spec)
    todo = [c for c in cells if (c.variant, c.agent, c.n_objects, c.seed) not in done]
    if todo and client is None:
        _compile_first(variants, todo)  # before the clock starts: the rate is the episodes'
    start = time.perf_counter()
    outcome = SweepOutcome(
        total=len(cells), skipped=len(cells) - len(todo), ran=0, errors=0, elapsed_s=0.0,
        workers=0 if client is not None else worker_count(jobs, len(todo)),
    )  # fmt: skip
    bar = SweepBar(len(todo), progress, wave=max(1, outcome.workers))
    rows = _execute(variants, hashes, todo, jobs, client, episode_timeout_s, stages)
    try:
        for row in rows:
            store.put(row)
            _count(outcome, row)
            bar.finished(errors=outcome.errors)
    except KeyboardInterrupt:
        outcome.interrupted = True
    finally:
        rows.close()  # stops the workers at once, whatever was running
        bar.close()
        store.mark_finished()
    outcome.elapsed_s = time.perf_counter() - start
    return outcome


def _count(outcome: SweepOutcome, row: dict) -> None:
    outcome.ran += 1
    if row["status"] != "ok":
        outcome.errors += 1
        outcome.crashed += row["error"].startswith("WorkerLost:")
        outcome.timed_out += row["error"].startswith("EpisodeTimeout:")


def _execute(
    variants: dict[str, Variant],
    hashes: dict[str, str],
    todo: list[Cell],
    jobs: int | None,
    client: Client | None,
    episode_timeout_s: float | None,
    stages: Stages | None,
) -> Iterator[dict]:
    """Rows of ``todo`` as they finish, in completion order.

    On the Dask ``client``'s cluster; in this process for ``jobs`` 1 without a time limit;
    else in local worker processes that survive a crash or an overrun (``WorkerPool``).
    """
    if not todo:
        return
    shipped = None if stages is None else cloudpickle.dumps(stages)

    def arguments(c: Cell) -> tuple:
        variant = variants[c.variant]
        return variant.scenario, hashes[c.variant], variant.agents[c.agent], c, shipped

    if client is not None:
        tasks = (joblib.delayed(run_cell)(*arguments(c)) for c in todo)
        with joblib.parallel_config(backend="dask", client=client):
            yield from joblib.Parallel(return_as="generator_unordered")(tasks)
        return
    if jobs == 1 and episode_timeout_s is None:
        for c in todo:
            yield run_cell(*arguments(c))
        return
    with WorkerPool(run_cell, worker_count(jobs, len(todo)), timeout_s=episode_timeout_s) as pool:
        tasks = ((c, arguments(c)) for c in todo)
        for cell, row in pool.map_unordered(tasks, group=lambda c: (c.n_objects, c.seed)):
            if isinstance(row, Lost):
                variant = variants[cell.variant]
                row = lost_row(hashes[cell.variant], variant.agents[cell.agent], cell, row)
            yield row


def _compile_first(variants: dict[str, Variant], todo: list[Cell]) -> None:
    """Compile the kernels here, once, when numba's cache lacks them (``navsim.kernels``).

    Else every local worker compiles the same kernels at the same time, silently. The episode
    this flies is discarded; one that fails leaves the failure to the sweep's own rows.
    """
    first = min(todo, key=lambda c: (c.n_objects, c.seed))
    try:
        variant = variants[first.variant]
        compile_for(variant.scenario, variant.agents[first.agent], first.n_objects)
    except Exception:  # noqa: BLE001 - the sweep's own episode records it
        pass


class SweepBar:
    """The sweep's progress bar on stderr, with the time left once a rate has been measured.

    The rate is counted from the first finished episode on (so neither starting the workers
    nor compiling is in it), and the time left is shown only once a further ``wave`` episodes
    (one per worker) have finished since: before that there is no rate, and no guess is shown.
    """

    def __init__(self, total: int, enabled: bool, *, wave: int = 1) -> None:
        from tqdm import tqdm

        self.wave = wave
        self.first: tuple[int, float] | None = None
        self.bar = tqdm(
            total=total,
            unit="ep",
            desc="episodes",
            file=sys.stderr,
            disable=not enabled,
            dynamic_ncols=True,
            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]",
        )

    def finished(self, *, errors: int = 0) -> None:
        """One more episode finished; ``errors`` is the count of failed ones so far."""
        now, done = time.perf_counter(), self.bar.n + 1
        if self.first is None:
            self.first = (done, now)
        parts = [self.left(done, now), f"errors={errors}" if errors else ""]
        self.bar.set_postfix_str(", ".join(p for p in parts if p), refresh=False)
        self.bar.update(1)

    def left(self, done: int, now: float) -> str:
        """``'12:34 left'`` once a rate exists, else ``''``."""
        if self.first is None or done - self.first[0] < self.wave or done >= self.bar.total:
            return ""
        rate = (done - self.first[0]) / max(now - self.first[1], 1e-9)
        seconds = int(round((self.bar.total - done) / rate))
        hours, rest = divmod(seconds, 3600)
        clock = f"{rest // 60:02d}:{rest % 60:02d}"
        return f"{hours}:{clock} left" if hours else f"{clock} left"

    def close(self) -> None:
        """Close the bar (its last state stays on the terminal)."""
        self.bar.close()
