"""WorkerPool: real loky processes running builtins, killed, stalled and interrupted for real.

Every task is ``operator.call(function, *args)`` on a builtin (no mock, nothing of navsim's), so
a task can return a value, raise a signal in its own process, or sleep.
"""

import math
import operator
import os
import signal
import time

import pytest

from navsim.study import workers
from navsim.study.workers import Lost, WorkerPool, describe_exit


def run(tasks, n_workers=2, timeout_s=None):
    with WorkerPool(operator.call, n_workers, timeout_s=timeout_s) as pool:
        return dict(pool.map_unordered(tasks))


def test_results_are_the_functions_values_by_key():
    tasks = [(k, (math.sqrt, float(k * k))) for k in range(12)]
    assert run(tasks, n_workers=3) == {k: float(k) for k in range(12)}
    assert run([("none", (time.sleep, 0.0))]) == {"none": None}  # None is a result too


def test_a_worker_killed_by_a_signal_costs_only_its_task():
    tasks = [
        ("a", (math.sqrt, 4.0)),
        ("killed", (signal.raise_signal, signal.SIGKILL)),
        ("terminated", (signal.raise_signal, signal.SIGTERM)),
        *[(k, (math.sqrt, 9.0)) for k in range(6)],
    ]
    results = run(tasks)
    assert results["a"] == 2.0 and all(results[k] == 3.0 for k in range(6))
    killed, terminated = results["killed"], results["terminated"]
    assert isinstance(killed, Lost) and not killed.timed_out
    assert "killed by signal SIGKILL (9)" in killed.reason and "out-of-memory" in killed.reason
    assert "killed by signal SIGTERM (15)" in terminated.reason


def test_a_task_past_the_time_limit_is_stopped_and_the_rest_finish():
    tasks = [("slow", (time.sleep, 60.0)), *[(k, (math.sqrt, 1.0)) for k in range(4)]]
    start = time.monotonic()
    results = run(tasks, timeout_s=1.5)
    assert time.monotonic() - start < 30  # not the 60 s of the sleep
    assert all(results[k] == 1.0 for k in range(4))
    slow = results["slow"]
    assert isinstance(slow, Lost) and slow.timed_out
    assert slow.reason == "ran past the episode time limit of 1.5 s"


def test_workers_ignore_sigint_and_are_reused_by_the_next_pool():
    first = run([(k, (os.getpid,)) for k in range(4)])
    pids = set(first.values())
    assert len(pids) == 2 and os.getpid() not in pids
    for pid in pids:  # a terminal's Ctrl-C reaches the whole process group
        os.kill(pid, signal.SIGINT)
    time.sleep(0.3)
    again = run([(k, (os.getpid,)) for k in range(4)])
    assert set(again.values()) == pids  # alive, idle, and taken again


def test_a_changed_environment_gets_new_workers(monkeypatch):
    before = set(run([(k, (os.getpid,)) for k in range(2)]).values())
    monkeypatch.setenv("NAVSIM_WORKERS_TEST", "1")
    after = run([(k, (os.getenv, "NAVSIM_WORKERS_TEST")) for k in range(2)])
    assert after == {0: "1", 1: "1"}
    assert before.isdisjoint(run([(k, (os.getpid,)) for k in range(2)]).values())


def test_stopping_spare_workers_ends_their_processes():
    run([(k, (os.getpid,)) for k in range(2)])
    spare = list(workers._spare)
    assert spare and all(w.process.is_alive() for w in spare)
    workers.stop_spare_workers()
    assert workers._spare == [] and not any(w.process.is_alive() for w in spare)


def test_exit_descriptions():
    assert describe_exit(-9).startswith("was killed by signal SIGKILL (9)")
    assert describe_exit(-11) == "was killed by signal SIGSEGV (11)"
    assert describe_exit(3) == "exited with code 3"
    with pytest.raises(ValueError, match="n_workers"):
        WorkerPool(operator.call, 0)
