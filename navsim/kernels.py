"""navsim's compiled kernels: whether this machine has them cached, and compiling them once.

Every kernel is a numba function with ``cache=True``: the first process that calls it compiles
it (about a minute for all of them on a 2-core machine) and writes the machine code to numba's
cache (beside the sources in ``__pycache__``, or under ``NUMBA_CACHE_DIR``); later processes load
it in about a second. A sweep's workers would otherwise each compile the same kernels at once,
silently, so ``navsim sweep`` first says so and compiles them in its own process
(``compile_for``), and commands that compile as they go say so first (``announce``).

numba checks only the source file of a cached function, so a kernel that calls another
module's kernel (``navsim.loop.fly_steady`` calls the sampler's, the physics', the scorer's)
would keep its machine code when only the other file changed. ``drop_stale`` guards against
that: when any navsim source differs from the stamp kept beside a cache folder, it removes
that folder's cached kernels first, and numba compiles them again.

Whether the cache holds a module's kernels is read from numba's cache index (a private part of
numba, read only): a module counts as cached when at least one of its kernels has an index
entry for the module's current source (numba drops the entries of an edited file; kernels that
are only inlined into others never get one). Where numba's layout is not the expected one the
answer is "unknown", and nothing is announced.
"""

from __future__ import annotations

import hashlib
import importlib
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import TextIO

EPISODE_MODULES = (
    "navsim.dynamics",
    "navsim.episode",
    "navsim.geometry",
    "navsim.loop",
    "navsim.perception.sampler",
    "navsim.physics",
    "navsim.planner.grid",
    "navsim.planner.plan",
    "navsim.planner.search",
    "navsim.planner.shorten",
    "navsim.scoring",
    "navsim.spatial",
    "navsim.world",
)
"""The modules whose kernels every episode calls. Two more compile where first needed: the
sensing stages' ``navsim.perception.sight`` and ``navsim.planner.feasibility`` (the proof that
a stuck drone is walled in), a few seconds each."""

CHECK_MODULES = (
    "navsim.planner.check.space",
    "navsim.planner.grid",
    "navsim.planner.plan",
    "navsim.planner.search",
    "navsim.planner.shorten",
    "navsim.world",
)
"""The modules whose kernels ``navsim check-planner`` calls."""

KERNEL_MODULES = (
    *EPISODE_MODULES,
    "navsim.perception.sight",
    "navsim.planner.feasibility",
    "navsim.planner.check.space",
)
"""Every module that defines cached kernels (``drop_stale`` looks after those imported)."""

STAMP = "navsim-sources.stamp"
"""The file beside a cache folder's kernels that names the navsim sources they were made from."""

_fresh: set[Path] = set()  # cache folders this process has already checked

COMPILE_LINE = (
    "navsim: compiling navsim's kernels once for this machine, about a minute "
    "(later runs load them in about a second)"
)


def _dispatchers(module_name: str) -> list:
    from numba.core.registry import CPUDispatcher

    module = importlib.import_module(module_name)
    return [
        value
        for value in vars(module).values()
        if isinstance(value, CPUDispatcher) and value.__module__ == module_name
    ]


def _has_cache_entry(dispatcher) -> bool:
    # numba's FunctionCache -> IndexDataCacheFile; _load_index() is {} for a missing index or
    # one written for another version of the source file or of numba.
    return bool(dispatcher._cache._cache_file._load_index())


def sources_stamp(root: Path | None = None) -> str:
    """A digest of every source file under ``root`` (navsim's package): path, size, mtime."""
    root = Path(__file__).resolve().parent if root is None else Path(root)
    digest = hashlib.blake2b(digest_size=16)
    for path in sorted(root.rglob("*.py")):
        stat = path.stat()
        digest.update(f"{path.relative_to(root)}:{stat.st_size}:{stat.st_mtime_ns}\n".encode())
    return digest.hexdigest()


def drop_stale(modules: Iterable[str] = KERNEL_MODULES) -> int:
    """Remove cached kernels made from other navsim sources than these; return how many files.

    For each imported module of ``modules``, the cache folder of its kernels keeps a
    ``STAMP`` of the sources (``sources_stamp``) its entries were made from; where it is
    missing or differs, every cached kernel in that folder (numba's ``*.nbi`` index and
    ``*.nbc`` data files) is removed and the stamp rewritten, before any kernel of the
    process loads. Each folder is checked once per process. Where numba's layout is not the
    expected one, or a folder cannot be written, nothing is removed.
    """
    stamp = None
    removed = 0
    for name in modules:
        if name not in sys.modules:
            continue
        try:
            folders = {Path(k._cache._cache_path) for k in _dispatchers(name)}
        except (AttributeError, ImportError, TypeError):
            continue
        for folder in folders - _fresh:
            _fresh.add(folder)
            stamp = sources_stamp() if stamp is None else stamp
            try:
                if (folder / STAMP).read_text() == stamp:
                    continue
            except OSError:
                pass
            try:
                for cached in [*folder.glob("*.nbi"), *folder.glob("*.nbc")]:
                    cached.unlink(missing_ok=True)
                    removed += 1
                folder.mkdir(parents=True, exist_ok=True)
                (folder / STAMP).write_text(stamp)
            except OSError:
                continue
    return removed


def uncached_modules(modules: Iterable[str] = EPISODE_MODULES) -> list[str] | None:
    """The modules none of whose kernels numba's cache holds; None when that cannot be read."""
    try:
        return [
            name
            for name in modules
            if (kernels := _dispatchers(name)) and not any(map(_has_cache_entry, kernels))
        ]
    except (AttributeError, ImportError, OSError, TypeError, ValueError, EOFError):
        return None


def announce(modules: Iterable[str] = EPISODE_MODULES, *, file: TextIO | None = None) -> bool:
    """Print ``COMPILE_LINE`` to ``file`` (stderr) when some of ``modules`` must compile.

    Returns whether it printed.
    """
    missing = uncached_modules(modules)
    if not missing:
        return False
    print(COMPILE_LINE, file=file or sys.stderr, flush=True)
    return True


def compile_for(scenario, agent, n_objects: int, *, file: TextIO | None = None) -> float | None:
    """Compile an episode's kernels in this process when numba's cache lacks them.

    Flies one episode of ``scenario`` with ``agent`` among ``n_objects`` objects (seed 0) and
    discards it: it is recorded nowhere, and no result depends on whether it ran.
    Prints ``COMPILE_LINE`` before and the time taken after, to ``file`` (stderr).

    Returns:
        The seconds it took, or None when the kernels were cached (nothing ran).
    """
    if not announce(file=file):
        return None
    from navsim.episode import run_episode

    start = time.perf_counter()
    run_episode(scenario, agent, n_objects=n_objects, seed=0)
    elapsed = time.perf_counter() - start
    print(f"navsim: kernels compiled in {elapsed:.0f} s", file=file or sys.stderr, flush=True)
    return elapsed
