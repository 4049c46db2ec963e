"""What a long command says while it works: the compile line, the sweep's time left, check-planner.

The compile line is checked from the outside: a process with an empty numba cache
(``NUMBA_CACHE_DIR``) must say it is compiling within seconds of starting; a sweep after a
finished sweep must not.
"""

import os
import selectors
import subprocess
import sys
import time

import pytest

from navsim.agents import resolve_agent
from navsim.config import Scenario
from navsim.episode import run_episode
from navsim.kernels import COMPILE_LINE, EPISODE_MODULES, uncached_modules
from navsim.study.sweep import SweepBar

SWEEP = [
    sys.executable, "-m", "navsim", "sweep", "--agents", "oracle", "--objects", "15",
    "--seeds", "1", "--jobs", "1", "--no-figures",
]  # fmt: skip
START_S = 20.0
"""How long a fresh interpreter may take to reach the compile line here (imports take about
2 s on an idle 2-core machine; the suite's other processes can slow it several-fold)."""


def test_an_empty_cache_says_it_compiles_before_anything_else(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    process = subprocess.Popen(
        [*SWEEP, "--out", str(tmp_path / "out")], env=env, stderr=subprocess.PIPE, text=True,
        stdout=subprocess.DEVNULL,
    )  # fmt: skip
    lines, started = [], time.monotonic()
    try:
        with selectors.DefaultSelector() as waiting:
            waiting.register(process.stderr, selectors.EVENT_READ)
            while COMPILE_LINE not in lines and time.monotonic() - started < START_S:
                if waiting.select(timeout=0.5):
                    lines.append(process.stderr.readline().rstrip("\n"))
    finally:
        process.kill()
        process.wait()
    assert COMPILE_LINE in lines, lines
    assert lines.index(COMPILE_LINE) == 1  # right after the sweep's header, before any episode
    assert lines[0].startswith("navsim sweep: paper")


def test_an_empty_cache_lacks_every_episode_module(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    code = "from navsim.kernels import uncached_modules; print(','.join(uncached_modules()))"
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    assert done.stdout.strip().split(",") == list(EPISODE_MODULES)


def test_after_an_episode_no_module_is_reported_uncached():
    run_episode(Scenario(), resolve_agent("oracle"), n_objects=15, seed=0)
    assert uncached_modules() == []


def test_a_sweep_after_a_sweep_prints_no_compile_line(tmp_path):
    first = subprocess.run(
        [*SWEEP, "--out", str(tmp_path / "a")], capture_output=True, text=True, check=True
    )
    again = subprocess.run(
        [*SWEEP, "--seeds", "2", "--out", str(tmp_path / "b")], capture_output=True, text=True,
        check=True,
    )  # fmt: skip
    assert "ran 1 episodes" in first.stderr
    assert COMPILE_LINE not in again.stderr and "ran 2 episodes" in again.stderr


def test_no_time_left_is_shown_before_a_rate_exists():
    bar = SweepBar(10, False, wave=2)
    assert bar.left(0, 0.0) == ""  # nothing finished
    bar.first = (1, 100.0)  # the first episode finished at t = 100 s (after start-up)
    assert bar.left(2, 101.0) == ""  # one more since: less than a wave of workers
    # two more in 4 s since the first: 0.5 episodes/s, 7 to go -> 14 s
    assert bar.left(3, 104.0) == "00:14 left"
    assert bar.left(10, 120.0) == ""  # done: nothing left to say
    bar.first = (1, 0.0)
    assert bar.left(3, 4000.0) == "3:53:20 left"  # 7 / (2 / 4000 s) = 14000 s
    bar.close()


def test_the_time_left_ignores_a_slow_start():
    """The bar's rate starts at the first finished episode, so a minute of compiling before it
    does not stretch the estimate (what once showed an ETA of 79 hours)."""
    bar = SweepBar(100, False, wave=1)
    for _ in range(3):
        bar.finished()
    bar.first = (1, time.perf_counter() - 2.0)  # as if the first finished 2 s ago, after 60 s
    left = bar.left(3, time.perf_counter())  # 2 in 2 s -> about 97 s for the other 97
    assert left in {"01:36 left", "01:37 left", "01:38 left"}, left
    bar.close()


def test_check_worlds_reports_each_world():
    pytest.importorskip("ompl")
    from navsim.planner.check import check_worlds

    seen = []
    checks = check_worlds(Scenario(), 15, range(3, 5), time_limit_s=0.05, on_world=seen.append)
    assert seen == [3, 4] and [c.seed for c in checks] == [3, 4]
