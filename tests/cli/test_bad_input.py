"""Bad input, corpus style: every case exits 2 with one line on stderr, no traceback, and
leaves the working folder exactly as it was (outputs are checked before any work starts)."""

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from conftest import SMALL, one_episode_store

from navsim.cli.main import build_parser, main
from navsim.perception.library import SHIPPED_DIR


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Path:
    """A finished one-episode sweep folder."""
    return one_episode_store(tmp_path_factory.mktemp("store") / "sweep")


def _unwritable(tmp_path: Path) -> Path:
    """A folder this process cannot create anything in (also as root: a sysfs folder)."""
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        os.rmdir(tempfile.mkdtemp(dir=locked))
    except PermissionError:
        return locked
    if Path("/sys/kernel").is_dir():  # root ignores modes; sysfs takes no new entries
        try:
            os.rmdir(tempfile.mkdtemp(dir="/sys/kernel"))
        except OSError:
            return Path("/sys/kernel")
    pytest.skip("no folder here that this process cannot write in")


def _files(root: Path) -> dict:
    return {p: (p.is_dir(), p.read_bytes() if p.is_file() else None) for p in root.rglob("*")}


# (arguments, text the one line must hold); {tmp}: the working folder, {store}: a sweep folder,
# {locked}: a folder this process cannot write in
CASES = {
    "run-trace-missing-folder": (
        ["run", "--objects", "0", "--trace", "{tmp}/nodir/t.json"],
        "--trace: {tmp}/nodir/t.json: folder {tmp}/nodir does not exist",
    ),
    "run-trace-unwritable": (
        ["run", "--objects", "0", "--trace", "{locked}/t.json"],
        "--trace: {locked}/t.json: cannot write in",
    ),
    "run-trace-is-a-folder": (["run", "--objects", "0", "--trace", "{tmp}"], "is a folder"),
    "run-plot-suffix": (
        ["run", "--objects", "0", "--plot", "{tmp}/out.txt"],
        "expected a file ending in .png",
    ),
    "run-plot-missing-folder": (
        ["run", "--objects", "0", "--plot", "{tmp}/nodir/e.png"],
        "does not exist",
    ),
    "sweep-out-is-a-file": (
        ["sweep", str(SMALL), "--out", "{tmp}/afile"],
        "--out: {tmp}/afile is a file, expected a folder",
    ),
    "sweep-out-below-a-file": (
        ["sweep", str(SMALL), "--out", "{tmp}/afile/sub"],
        "{tmp}/afile is a file",
    ),
    "sweep-out-unwritable": (
        ["sweep", str(SMALL), "--out", "{locked}/out"],
        "--out: {locked}/out: cannot write in",
    ),
    "sweep-objects-after": (
        ["sweep", "--objects", "15", "60", str(SMALL)],
        "the scenario file goes before --objects",
    ),
    "sweep-objects-huge": (
        ["sweep", str(SMALL), "--objects", "1000000", "--out", "{tmp}/o"],
        "--allow-large",
    ),
    "report-corrupt-store": (["report", "{tmp}/corrupt"], "not a navsim results store"),
    "report-empty-database": (["report", "{tmp}/empty"], "not a navsim results store"),
    "plot-corrupt-store": (["plot", "{tmp}/corrupt"], "not a navsim results store"),
    "compare-corrupt-store": (["compare", "{tmp}/corrupt"], "not a navsim results store"),
    "compare-empty-database": (["compare", "{tmp}/empty"], "not a navsim results store"),
    "plot-agents-empty": (
        ["plot", "{store}", "--agents", "", "--out-dir", "{tmp}/figs"],
        "navsim plot: --agents: expected one or more distinct names, got ['']",
    ),
    "plot-agents-repeated": (
        ["plot", "{store}", "--agents", "oracle,oracle", "--out-dir", "{tmp}/figs"],
        "--agents: expected one or more distinct names",
    ),
    "plot-subset-over-the-sweeps-figures": (
        ["plot", "{store}", "--agents", "oracle", "--out-dir", "{store}/figures"],
        "navsim plot: --out-dir {store}/figures: a subset would replace the sweep's own",
    ),
    "plot-subset-over-the-sweeps-report": (
        ["plot", "{store}", "--objects-range", "0:0", "--out-dir", "{store}"],
        "or report in {store}; give another folder, or --force",
    ),
    "plot-out-dir-is-a-file": (
        ["plot", "{store}", "--out-dir", "{tmp}/afile"],
        "--out-dir: {tmp}/afile is a file",
    ),
    "plot-episode-missing-folder": (
        ["plot-episode", "{tmp}/t.json", "--out", "{tmp}/nodir/e.png"],
        "does not exist",
    ),
    "plot-episode-animate-suffix": (
        ["plot-episode", "{tmp}/t.json", "--out", "{tmp}/e.png", "--animate", "{tmp}/e.mp4"],
        "--animate: {tmp}/e.mp4: expected a file ending in .gif",
    ),
    "schema-out-suffix": (
        ["schema", "model", "--out", "{tmp}/model.txt"],
        "navsim schema: --out: {tmp}/model.txt: expected a file ending in .json",
    ),
    "schema-out-missing-folder": (
        ["schema", "scenario", "--out", "{tmp}/nodir/s.json"],
        "folder {tmp}/nodir does not exist",
    ),
    "render-suffix": (["render", "--out", "{tmp}/flight.avi"], "expected a file ending in .mp4"),
    "from-detections-missing-folder": (
        ["perception", "from-detections", "{tmp}/d.csv", "--out", "{tmp}/nodir/m.toml"],
        "--out: {tmp}/nodir/m.toml: folder {tmp}/nodir does not exist",
    ),
    "run-objects-huge": (["run", "--objects", "1000000"], "N = 1,000,000 objects is more than"),
    "run-volume-huge": (
        ["run", "--scenario", "{tmp}/huge.toml"],
        "= 192,000,000 cells (world.size_m",
    ),
    "sweep-world-cannot-be-drawn": (
        ["sweep", "{tmp}/crowded.toml", "--out", "{tmp}/o"],
        "{tmp}/crowded.toml: object 5 (ood) could not be placed clear of the start and goal: its "
        "keep-out of 1000.5 to 1001.5 m",
    ),
    "run-goal-at-start": (
        ["run", "--scenario", "{tmp}/short.toml"],
        "world.goal_m: world.goal_m must lie farther",
    ),
    "plot-episode-json-object-not-a-trace": (
        ["plot-episode", "{tmp}/object.json", "--out", "{tmp}/e.png"],
        '{tmp}/object.json: not a trace written by navsim run --trace: no "steps"; expected a '
        'JSON object with a non-empty "steps" list',
    ),
    "plot-episode-json-list-not-a-trace": (
        ["plot-episode", "{tmp}/list.json", "--out", "{tmp}/e.png"],
        "{tmp}/list.json: not a trace written by navsim run --trace: the document is a list",
    ),
    "plot-episode-step-not-an-object": (
        ["plot-episode", "{tmp}/steps.json", "--out", "{tmp}/e.png"],
        "not a trace written by navsim run --trace: step 0 is a number",
    ),
    "render-objects-above-the-check": (
        ["render", "--objects", "200000", "--out", "{tmp}/f.mp4"],
        "navsim render: N = 200,000 objects is more than the 100,000 checked",
    ),
    "check-planner-objects-huge": (
        ["check-planner", "--objects", "15", "1000000000"],
        "navsim check-planner: N = 1,000,000,000 objects is more than",
    ),
    "sweep-scheduler-unreachable": (
        [
            "sweep",
            str(SMALL),
            "--backend",
            "dask",
            "--scheduler",
            "tcp://127.0.0.1:9",
            "--out",
            "{tmp}/o",
        ],
        "navsim sweep: --scheduler tcp://127.0.0.1:9: cannot connect",
    ),  # fmt: skip
    "sweep-scheduler-not-an-address": (
        ["sweep", str(SMALL), "--backend", "dask", "--scheduler", "nowhere", "--out", "{tmp}/o"],
        "navsim sweep: --scheduler nowhere: not a Dask address",
    ),
    "sweep-scheduler-without-dask": (
        ["sweep", str(SMALL), "--scheduler", "tcp://127.0.0.1:8786", "--out", "{tmp}/o"],
        "navsim sweep: --scheduler: only meaningful with --backend dask",
    ),
    "run-trace-suffix": (
        ["run", "--objects", "0", "--trace", "{tmp}/t.txt"],
        "--trace: {tmp}/t.txt: expected a file ending in .json",
    ),
    "sweep-agents-empty": (
        ["sweep", str(SMALL), "--agents", "", "--out", "{tmp}/o"],
        "--agents: expected one or more distinct names, got ['']",
    ),
    "sweep-agents-only-commas": (
        ["sweep", str(SMALL), "--agents", ",,", "--out", "{tmp}/o"],
        "--agents: expected one or more distinct names",
    ),
    "compare-objects-not-stored": (
        ["compare", "{store}", "--objects", "0,999"],
        "navsim compare: --objects: 999 not in {store} (its N values: 0)",
    ),
    "from-detections-threshold-above-1": (
        [
            "perception",
            "from-detections",
            "{tmp}/d.csv",
            "--out",
            "{tmp}/m.toml",
            "--threshold",
            "5",
        ],
        "--threshold: expected an objectness threshold in [0, 1], got '5'",
    ),  # fmt: skip
    "from-detections-threshold-nan": (
        [
            "perception",
            "from-detections",
            "{tmp}/d.csv",
            "--out",
            "{tmp}/m.toml",
            "--threshold",
            "nan",
        ],
        "--threshold: expected an objectness threshold in [0, 1], got 'nan'",
    ),  # fmt: skip
    "from-detections-bootstrap-huge": (
        [
            "perception",
            "from-detections",
            "{tmp}/d.csv",
            "--out",
            "{tmp}/m.toml",
            "--bootstrap",
            "1000000000",
        ],
        "--bootstrap: expected at most 100,000 resamples",
    ),  # fmt: skip
}
NEEDS = {
    "sweep-scheduler-unreachable": "distributed",
    "sweep-scheduler-not-an-address": "distributed",
}
"""Cases whose refusal comes from an optional dependency: skipped without it."""
REFUSED_WITHIN_S = 30.0
"""Every case is refused this fast (an unanswering Dask scheduler used to hold a sweep for 30 s,
N = 200,000 a render for minutes)."""


def _write_inputs(tmp_path: Path) -> None:
    """The files the cases name under {tmp}."""
    (tmp_path / "afile").write_text("a file, not a folder\n")
    (tmp_path / "corrupt").mkdir()
    (tmp_path / "corrupt" / "results.sqlite").write_bytes(b"not a database " * 200)
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "results.sqlite").write_bytes(b"")
    (tmp_path / "d.csv").write_text("true,predicted\nid,id\nood,ood\nbg,bg\n")
    (tmp_path / "huge.toml").write_text(
        '[agents]\noracle = "oracle"\n[world]\nsize_m = [8000.0, 8000.0, 24.0]\n'
    )
    (tmp_path / "crowded.toml").write_text(
        '[agents]\noracle = "oracle"\n[sweep]\nobjects = [0, 15]\n[scoring]\nzone_ood_m = 1000.0\n'
    )
    (tmp_path / "short.toml").write_text(
        '[agents]\noracle = "oracle"\n[world]\ngoal_m = [3.0, 40.0, 12.0]\n'
    )
    (tmp_path / "object.json").write_text('{"a": 1}\n')
    (tmp_path / "list.json").write_text("[1, 2]\n")
    (tmp_path / "steps.json").write_text('{"steps": [1, 2]}\n')


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_exits_2_with_one_line_and_writes_nothing(
    case, store, tmp_path, monkeypatch, capfd
):
    if case in NEEDS:
        pytest.importorskip(NEEDS[case])
    monkeypatch.chdir(tmp_path)
    _write_inputs(tmp_path)
    argv, needle = CASES[case]
    places = {"tmp": str(tmp_path), "store": str(store)}
    if "{locked}" in " ".join(argv):
        places["locked"] = str(_unwritable(tmp_path))
    before, stored_before = _files(tmp_path), _files(store)
    started = time.monotonic()
    try:
        code = main([word.format(**places) for word in argv])
    finally:
        if (tmp_path / "locked").exists():
            (tmp_path / "locked").chmod(0o755)
    assert time.monotonic() - started < REFUSED_WITHIN_S
    out, err = capfd.readouterr()
    assert code == 2, err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert needle.format(**places) in lines[0]
    assert "Traceback" not in err and out == ""
    assert _files(tmp_path) == before and _files(store) == stored_before


# every command with --objects, and what it needs besides to reach the check of N
OBJECTS_COMMANDS = {
    ("run",): [],
    ("sweep",): [str(SMALL), "--out", "{tmp}/o"],
    ("check-planner",): [],
    ("render",): ["--out", "{tmp}/f.mp4"],
    ("view",): [],
    ("compare",): ["{store}"],
    ("robustness",): ["{store}", "--agents", "oracle,binary-t075"],
    ("estimate",): ["--agent", "oracle", "--event", "unsafe", "--episodes", "5", "--out={tmp}/o"],
}
WORK_REFUSAL = "N = 1,000,000,000 objects is more than the 100,000 checked"


def _commands_with(parser, option: str, path: tuple[str, ...] = ()) -> set[tuple[str, ...]]:
    """The (sub)command paths of ``parser`` that take ``option``."""
    found = set()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                found |= _commands_with(sub, option, (*path, name))
        elif option in action.option_strings:
            found.add(path)
    return found


def test_every_command_with_objects_is_listed_here():
    assert _commands_with(build_parser(), "--objects") == set(OBJECTS_COMMANDS)


@pytest.mark.parametrize("command", sorted(OBJECTS_COMMANDS), ids=" ".join)
def test_a_billion_objects_is_refused_by_every_command(
    command, store, tmp_path, monkeypatch, capfd
):
    monkeypatch.chdir(tmp_path)
    places = {"tmp": str(tmp_path), "store": str(store)}
    extra = [word.format(**places) for word in OBJECTS_COMMANDS[command]]
    code = main([*command, *extra, "--objects", "1000000000"])
    out, err = capfd.readouterr()
    assert code == 2 and out == "", err
    (line,) = err.splitlines()
    if command in {("compare",), ("robustness",)}:  # a filter on the store's N values
        assert line.startswith(f"navsim {command[0]}: --objects: 1000000000 not in {store}")
    else:
        assert line.startswith(f"navsim {' '.join(command)}: {WORK_REFUSAL}")
        assert line.endswith("--allow-large starts it anyway")
    assert not any(tmp_path.iterdir())


def test_a_closed_output_pipe_ends_quietly():
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before anything is written (`| head` that exited)
    try:
        done = subprocess.run(
            [sys.executable, "-m", "navsim", "perception", "list"],
            stdout=write_end,
            stderr=subprocess.PIPE,
            text=True,
            timeout=120,
        )
    finally:
        os.close(write_end)
    assert done.returncode == 1 and done.stderr == ""


def test_a_model_named_like_a_shipped_one_is_written_with_a_warning(tmp_path, capsys):
    table = tmp_path / "d.csv"
    table.write_text("true,predicted\n" + "id,id\nood,ood\nbg,bg\n" * 5)
    out = tmp_path / "oracle.toml"
    argv = ["perception", "from-detections", str(table), "--out", str(out), "--bootstrap", "0"]
    assert main(argv) == 0
    _, err = capsys.readouterr()
    (line,) = err.splitlines()
    assert line.startswith("navsim perception from-detections: warning: 'oracle' is also the ")
    assert "shipped model" in line and str(out) in line
    assert out.is_file() and (SHIPPED_DIR / "oracle.toml").is_file()
    mine = tmp_path / "mine.toml"
    assert main([*argv[:4], str(mine), "--bootstrap", "0"]) == 0
    assert capsys.readouterr().err == ""


def test_list_reports_a_models_folder_that_is_not_there(tmp_path, monkeypatch, capsys):
    missing = tmp_path / "absent"
    present = tmp_path / "models"
    present.mkdir()
    monkeypatch.setenv("NAVSIM_MODELS", os.pathsep.join([str(present), str(missing)]))
    assert main(["perception", "list"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert f"  NAVSIM_MODELS: {missing} does not exist: no models read from it" in out
    assert not any(str(present) in line and "does not exist" in line for line in out)
