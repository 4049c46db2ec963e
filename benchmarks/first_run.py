"""What a new user waits for: the first run with an empty kernel cache, and the runs after it.

Run: python benchmarks/first_run.py

Each measurement is a fresh process, as from the shell, with ``NUMBA_CACHE_DIR`` pointing at a
new empty folder (numba then neither reads nor writes the checkout's own cache). Prints:

- ``navsim run --objects 30`` with the empty cache (it compiles every kernel an episode calls),
  then again with the cache that run filled;
- a one-episode ``navsim sweep`` with another empty cache: how long after the process started
  its compile line appeared, how long compiling took (its own "kernels compiled in" line), the
  whole run; then the same sweep again, which must print no compile line.

The numbers depend on the machine and its load; the README and docs/getting-started.md quote
them with the conditions.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from navsim.kernels import COMPILE_LINE

NAVSIM = [sys.executable, "-m", "navsim"]


def timed(argv: list[str], cache: Path) -> tuple[float, float | None, str]:
    """(wall s, s until the compile line or None, stderr) of one fresh process."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    start = time.perf_counter()
    process = subprocess.Popen(
        argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    seen, lines = None, []
    for line in process.stderr:
        lines.append(line)
        if seen is None and COMPILE_LINE in line:
            seen = time.perf_counter() - start
    if process.wait() != 0:
        raise SystemExit(f"{' '.join(argv)} failed:\n{''.join(lines)}")
    return time.perf_counter() - start, seen, "".join(lines)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        run = [*NAVSIM, "run", "--objects", "30", "--seed", "0"]
        first, line_at, _ = timed(run, root / "cache-run")
        again, again_line, _ = timed(run, root / "cache-run")
        print(f"navsim run --objects 30, empty cache: {first:.1f} s "
              f"(compile line after {line_at:.1f} s)")  # fmt: skip
        print(f"navsim run --objects 30, cache filled: {again:.1f} s "
              f"(compile line: {again_line is not None})")  # fmt: skip
        sweep = [*NAVSIM, "sweep", "--agents", "oracle", "--objects", "15", "--seeds", "1",
                 "--jobs", "1", "--no-progress", "--no-figures"]  # fmt: skip
        first, line_at, err = timed([*sweep, "--out", str(root / "a")], root / "cache-sweep")
        compiled = next(x for x in err.splitlines() if "kernels compiled in" in x)
        print(f"navsim sweep (1 episode), empty cache: {first:.1f} s; compile line after "
              f"{line_at:.1f} s; {compiled.removeprefix('navsim: ')}")  # fmt: skip
        again, again_line, _ = timed([*sweep, "--out", str(root / "b")], root / "cache-sweep")
        print(f"navsim sweep (1 episode), cache filled: {again:.1f} s (compile line: "
              f"{again_line is not None})")  # fmt: skip


if __name__ == "__main__":
    main()
