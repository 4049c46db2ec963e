"""Ctrl-C during a sweep: stop at once, say how to resume, never a traceback.

``StopOnInterrupt`` turns the first SIGINT into a one-line notice and a ``KeyboardInterrupt``
where the work is (the sweep catches it, stops its workers and closes the store); every later
SIGINT only prints a line, so that the cleanup always finishes and the store stays intact.
``resume_command`` is the command line that continues an interrupted sweep in its own folder.
"""

from __future__ import annotations

import shlex
import signal
import sys
import threading
from collections.abc import Sequence
from types import FrameType
from typing import TextIO


class StopOnInterrupt:
    """A context in which SIGINT stops the work once, and is then only acknowledged.

    Args:
        notice: the line printed at the first SIGINT (e.g. "stopping: ...").
        again: the line printed at each later SIGINT.
        stream: where the lines go (default: stderr).

    Attributes:
        presses: SIGINTs received inside the context.

    Leaving the context restores the previous handler, unless the work was stopped: then later
    SIGINTs stay acknowledged-only, because what follows a stop is the process winding up
    (a second Ctrl-C there must not turn into a traceback). Outside the main thread (where
    signal handlers cannot be set) it does nothing.
    """

    def __init__(self, notice: str, again: str, stream: TextIO | None = None) -> None:
        self.notice = notice
        self.again = again
        self.stream = stream
        self.presses = 0
        self._previous = None
        self._installed = False

    def __enter__(self) -> StopOnInterrupt:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
            self._installed = True
        return self

    def __exit__(self, *exc_info: object) -> None:
        if self._installed and not self.presses:
            signal.signal(signal.SIGINT, self._previous)
            self._installed = False

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.presses += 1
        stream = self.stream or sys.stderr
        print(self.notice if self.presses == 1 else self.again, file=stream, flush=True)
        if self.presses == 1:
            raise KeyboardInterrupt


def resume_command(
    argv: Sequence[str], out: str, *, drop: Sequence[str] = (), value_flag: str = "--out"
) -> str:
    """The command that resumes an interrupted ``navsim`` run in the folder ``out``.

    Args:
        argv: the command's arguments as given (without the program name).
        out: the output folder the run wrote to.
        drop: flags without a value to leave out (``--resume``: the folder is now named;
            ``--recompute``: the rows were already deleted).
        value_flag: the flag naming the folder; any occurrence (``--out X``, ``--out=X``) is
            replaced by one at the end.

    Returns:
        A shell-quoted command line starting with ``navsim``.
    """
    kept: list[str] = []
    skip = False
    for word in argv:
        if skip:
            skip = False
        elif word == value_flag:
            skip = True
        elif not word.startswith(f"{value_flag}=") and word not in drop:
            kept.append(word)
    return shlex.join(["navsim", *kept, value_flag, out])


def ignore_interrupts() -> None:
    """Ignore SIGINT from now on in this process (its work done, only its exit is left).

    Outside the main thread, where signal handlers cannot be set, it does nothing. A Ctrl-C
    that lands before the handler is set (the check itself is Python code) is swallowed and the
    handler set after it: the command's work is done either way.
    """
    while True:
        try:
            if threading.current_thread() is threading.main_thread():
                signal.signal(signal.SIGINT, signal.SIG_IGN)
            return
        except KeyboardInterrupt:
            continue
