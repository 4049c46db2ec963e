"""Ctrl-C at any moment of a sweep, from the parser's construction to the interpreter's exit:
the command ends with its interrupted line and exit 130 (or its own exit code, once its work is
done), never with a traceback. Real processes, real SIGINTs; about 15 s in all."""

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import SMALL

from navsim.cli.argtypes import EXIT_INTERRUPTED

NOISE = ("Traceback", "Exception ignored")
INTERRUPTED = (EXIT_INTERRUPTED, -signal.SIGINT)
"""Exit 130, or death by SIGINT (a shell shows 130 too): CPython ends a process that way where
a KeyboardInterrupt once left code run by ``exec`` (a dataclass's generated ``__init__`` being
defined), even though the command caught it."""


def _before_main(err: str) -> bool:
    """A traceback of an interrupt that came before ``navsim.cli.main.main`` was called.

    The interpreter's start-up and ``import navsim.cli.main`` (tens of milliseconds: navsim
    imports neither gymnasium nor numpy to start), before any code of ``navsim.cli`` runs:
    Python's own traceback, which the CLI cannot prevent. One from inside ``main`` has a frame
    ``in main`` and fails the test.
    """
    return "Traceback" in err and ", in main\n" not in err


def _sweep(out: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "navsim", "sweep", str(SMALL), "--out", str(out), *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.mark.parametrize(
    "delay_s",
    [
        0.2,  # the first imports (see _before_main)
        0.6,  # building the parser
        1.5,  # loading the scenario, checking the folder
        3.0,  # the sweep's first episodes
    ],
)
def test_an_interrupt_at_any_moment_ends_quietly(delay_s, tmp_path):
    sweep = _sweep(
        tmp_path / "out", "--seeds", "20", "--jobs", "1", "--no-progress", "--no-figures"
    )
    time.sleep(delay_s)
    sweep.send_signal(signal.SIGINT)
    _, err = sweep.communicate(timeout=60)
    if _before_main(err):
        pytest.xfail("the interrupt came before navsim.cli ran (the interpreter's start-up)")
    assert not any(noise in err for noise in NOISE), err
    assert sweep.returncode in INTERRUPTED, err
    assert "interrupted" in err.splitlines()[-1]


def test_an_interrupt_while_the_sweep_exits_ends_quietly(tmp_path):
    sweep = _sweep(
        tmp_path / "out", "--agents", "oracle", "--objects", "0", "--seeds", "2", "--jobs", "2",
        "--no-progress", "--no-figures",
    )  # fmt: skip
    lines = []
    for line in sweep.stderr:  # the sweep's last line: only the interpreter's exit is left
        lines.append(line)
        if line.startswith("ran "):
            break
    while sweep.poll() is None:  # the workers' shutdown and the atexit handlers
        sweep.send_signal(signal.SIGINT)
        time.sleep(0.01)
    err = "".join(lines) + sweep.stderr.read()
    assert not any(noise in err for noise in NOISE), err
    assert sweep.returncode in (0, *INTERRUPTED), err
