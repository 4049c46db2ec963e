"""Local worker processes that outlive a crashing or overrunning task.

joblib's loky pool cannot say which task a dead worker held, nor stop one task that runs too
long: a segfault or an out-of-memory kill of one worker ends the whole ``Parallel`` call with
``TerminatedWorkerError``. ``WorkerPool`` starts the same loky worker processes but gives each
one task at a time, so the parent always knows what every worker holds:

- a worker that dies is replaced, and its task comes back as ``Lost`` with the signal (or exit
  code) that ended it;
- a task that runs past ``timeout_s`` has its worker killed and replaced, and comes back as
  ``Lost`` saying so;
- workers ignore SIGINT (a terminal's Ctrl-C reaches the whole process group; the parent decides
  when to stop) and exit when the parent goes away, also in the middle of a task.

Every task is a pure function of its arguments, so a replaced worker changes no result. As
joblib's reusable loky executor does, a pool that closes keeps its idle workers for the next
pool of the same function in this process (a worker starting costs its imports and loading the
compiled kernels, about a second), provided the environment they were started with is still
the environment; they are stopped when the interpreter exits.
"""

from __future__ import annotations

import atexit
import os
import signal
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Hashable, Iterable, Iterator
from dataclasses import dataclass
from multiprocessing import connection

# loky's process start method: a fresh interpreter per worker, as joblib's loky pool starts
# them (no fork of the parent, no re-import of the parent's __main__).
from joblib.externals.loky.backend.context import get_context

PARENT_POLL_S = 1.0
"""How often a worker checks that its parent is still alive."""

MAX_SPARE = 64
"""Idle workers kept for the next pool, at most."""


@dataclass(frozen=True)
class Lost:
    """A task whose worker returned nothing.

    Attributes:
        reason: one line: which signal or exit code ended the worker, or the time limit passed.
        timed_out: True when the worker was killed for passing the time limit.
    """

    reason: str
    timed_out: bool = False


def describe_exit(exitcode: int | None) -> str:
    """How a worker process ended, for an error row: ``was killed by signal SIGKILL (9)``."""
    if exitcode is None:
        return "did not report how it ended"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = "an unknown signal"
        hint = " (the signal the kernel's out-of-memory killer sends)" if name == "SIGKILL" else ""
        return f"was killed by signal {name} ({-exitcode}){hint}"
    return f"exited with code {exitcode}"


READY = "ready"
RESULT = "result"
"""A worker sends (READY, pid) once it has started, then (RESULT, value) for every task."""


def _serve(conn: connection.Connection, function: Callable) -> None:
    """A worker's loop: receive arguments, send back ``function(*arguments)``, until EOF."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent = os.getppid()

    def watch_parent() -> None:
        while True:
            time.sleep(PARENT_POLL_S)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch_parent, daemon=True).start()
    try:
        conn.send((READY, os.getpid()))
        while True:
            arguments = conn.recv()
            conn.send((RESULT, function(*arguments)))
    except (EOFError, OSError):
        return


class _Worker:
    """One loky process with a pipe.

    ``task`` is the key of the task it holds; ``started`` the time its clock started, which is
    when it got the task or, for a worker still starting, when it said it was ready: its
    start-up (a new interpreter importing navsim) is not the task's time.
    """

    def __init__(self, function: Callable) -> None:
        self.function = function
        self.environ = dict(os.environ)
        context = get_context("loky")
        self.conn, child = context.Pipe()
        self.process = context.Process(target=_serve, args=(child, function), daemon=True)
        # An ignored SIGINT is the one disposition a new process inherits: the worker never
        # sees a Ctrl-C, not even while it starts (a press in these few ms is not seen here).
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            self.process.start()
        finally:
            signal.signal(signal.SIGINT, previous)
        child.close()
        self.ready = False
        self.task: Hashable | None = None
        self.started: float | None = None
        self.group: Hashable | None = None  # the group of the last task it was given

    def give(self, key: Hashable, arguments: tuple) -> None:
        self.conn.send(arguments)
        self.task = key
        self.started = time.monotonic() if self.ready else None

    def receive(self) -> tuple[bool, object]:
        """Read one message: (True, the task's result), or (False, None) for READY.

        Raises:
            EOFError, OSError: the worker is gone.
        """
        kind, value = self.conn.recv()
        if kind == READY:
            self.ready = True
            if self.task is not None:
                self.started = time.monotonic()
            return False, None
        return True, value

    def alive(self) -> bool:
        """Whether the process runs and has sent nothing but READY (an idle worker never does)."""
        try:
            while self.process.is_alive() and self.conn.poll():
                if self.receive()[0]:
                    return False
        except (EOFError, OSError):
            return False
        return self.process.is_alive()

    def stop(self) -> int | None:
        """Kill the process (if alive), reap it and close the pipe; returns its exit code."""
        if self.process.is_alive():
            try:  # loky's Popen has no kill(): SIGKILL by hand
                os.kill(self.process.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self.process.join()
        self.conn.close()
        return self.process.exitcode


_PENDING = object()
"""What ``WorkerPool._collect`` returns for a task without an outcome yet (None is a result)."""

_spare: list[_Worker] = []
"""Idle workers of closed pools, for the next pool."""


def _next_task(queue: deque, worker: _Worker, workers: list[_Worker], group, left: Counter):
    """Take the task ``worker`` should run next off ``queue`` (see ``map_unordered``).

    ``left`` counts the tasks of each group still queued.
    """
    if group is None:
        return queue.popleft()
    chosen = None
    if left[worker.group]:
        chosen = next(k for k, (key, _) in enumerate(queue) if group(key) == worker.group)
    else:
        others = {w.group for w in workers if w is not worker and w.task is not None}
        chosen = next((k for k, (key, _) in enumerate(queue) if group(key) not in others), 0)
    task = queue[chosen]
    del queue[chosen]
    worker.group = group(task[0])
    left[worker.group] -= 1
    return task


def _take_worker(function: Callable) -> _Worker:
    """An idle spare worker for ``function`` started with the current environment, or a new one."""
    environ = dict(os.environ)
    for worker in list(_spare):
        _spare.remove(worker)
        if worker.function is function and worker.environ == environ and worker.alive():
            return worker
        worker.stop()
    return _Worker(function)


@atexit.register
def stop_spare_workers() -> None:
    """Stop every idle worker kept for reuse."""
    while _spare:
        _spare.pop().stop()


class WorkerPool:
    """``n_workers`` loky processes, each running one task at a time.

    Args:
        function: a picklable module-level function; a task's arguments are passed to it.
        n_workers: number of processes (>= 1).
        timeout_s: wall-clock limit per task in seconds, None for none.

    Use as a context manager; leaving it kills every busy worker (an interrupted map) and keeps
    the idle ones for the next pool.
    """

    def __init__(
        self, function: Callable, n_workers: int, *, timeout_s: float | None = None
    ) -> None:
        if n_workers < 1:
            raise ValueError(f"n_workers must be >= 1, got {n_workers}")
        self._function = function
        self._n_workers = n_workers
        self._timeout_s = timeout_s
        self._workers: list[_Worker] = []

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def close(self) -> None:
        """Kill and reap every busy worker; keep the idle ones for the next pool."""
        while self._workers:
            worker = self._workers.pop()
            if worker.task is None and len(_spare) < MAX_SPARE and worker.alive():
                _spare.append(worker)
            else:
                worker.stop()

    def map_unordered(
        self,
        tasks: Iterable[tuple[Hashable, tuple]],
        group: Callable[[Hashable], Hashable] | None = None,
    ) -> Iterator[tuple[Hashable, object]]:
        """Run ``function(*arguments)`` for every ``(key, arguments)``; yield ``(key, result)``.

        Results come in completion order. A task whose worker died or passed the time limit
        yields ``(key, Lost(...))``; its worker is replaced and the rest go on. With ``group``
        (key -> group), an idle worker takes the next task of the group it last worked on,
        else the next one of a group no other worker is on, else the next one: the tasks of a
        group (a sweep's agents at one world) mostly share one worker and what it caches.
        """
        queue = deque(tasks)
        left = Counter(group(key) for key, _ in queue) if group is not None else Counter()
        while queue or any(w.task is not None for w in self._workers):
            while queue and len(self._workers) < self._n_workers:
                self._workers.append(_take_worker(self._function))
            for worker in list(self._workers):
                if worker.task is None and queue:
                    key, arguments = _next_task(queue, worker, self._workers, group, left)
                    try:
                        worker.give(key, arguments)
                    except OSError:  # it died while idle: the task never reached it
                        yield key, self._lost(worker)
            busy = [w for w in self._workers if w.task is not None]
            if not busy:
                continue
            waitables = [w.conn for w in busy] + [w.process.sentinel for w in busy]
            ready = set(connection.wait(waitables, timeout=self._wait_s(busy)))
            for worker in busy:
                outcome = self._collect(worker, ready)
                if outcome is not _PENDING:
                    key, worker.task = worker.task, None
                    yield key, outcome

    def _wait_s(self, busy: list[_Worker]) -> float | None:
        clocks = [w.started for w in busy if w.started is not None]
        if self._timeout_s is None or not clocks:
            return None
        return max(0.0, min(clocks) + self._timeout_s - time.monotonic())

    def _collect(self, worker: _Worker, ready: set) -> object:
        """The outcome of ``worker``'s task if it has one now, else ``_PENDING``.

        A worker that died or passed the time limit is retired (a new one starts when there is
        work for it).
        """
        if worker.conn in ready:
            try:
                done, value = worker.receive()
                if done:
                    return value
            except (EOFError, OSError):
                return self._lost(worker)  # it died: say how, from its exit code
        if worker.process.sentinel in ready and not worker.conn.poll():
            return self._lost(worker)
        overdue = (
            self._timeout_s is not None
            and worker.started is not None
            and time.monotonic() - worker.started >= self._timeout_s
        )
        if overdue:
            self._retire(worker)
            return Lost(f"ran past the episode time limit of {self._timeout_s:g} s", True)
        return _PENDING

    def _lost(self, worker: _Worker) -> Lost:
        return Lost(f"the worker process running it {describe_exit(self._retire(worker))}")

    def _retire(self, worker: _Worker) -> int | None:
        self._workers.remove(worker)
        return worker.stop()
