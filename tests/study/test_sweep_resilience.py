"""Sweeps that survive: crashed and stalled workers, Ctrl-C, other code versions, --resume.

Faults are injected for real through ``NAVSIM_TEST_FAULT`` (navsim.study.sweep.FAULT_ENV): the named
episode SIGKILLs its own worker process, or sleeps for an hour.
"""

import io
import json
import os
import shlex
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from contextlib import closing, redirect_stderr, redirect_stdout
from pathlib import Path

import pandas as pd
import pytest
from conftest import SMALL

import navsim
from navsim.cli.main import main
from navsim.perception.library import SHIPPED_DIR
from navsim.study.scenario import load_scenario, with_overrides
from navsim.study.store import DB_NAME, code_version, git_commit
from navsim.study.sweep import FAULT_ENV

GRID = ["--agents", "oracle,binary-t075", "--objects", "15", "--seeds", "3"]
TOTAL = 6


def run_cli(*argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def sweep_args(out: Path, *extra) -> list[str]:
    return ["sweep", SMALL, *GRID, "--out", out, "--no-progress", "--no-figures", *extra]


def rows(folder: Path) -> pd.DataFrame:
    with closing(sqlite3.connect(folder / DB_NAME)) as db:
        return pd.read_sql_query("SELECT * FROM episodes ORDER BY agent, n_objects, seed", db)


def manifest(folder: Path) -> dict:
    with closing(sqlite3.connect(folder / DB_NAME)) as db:
        return dict(db.execute("SELECT key, value FROM manifest").fetchall())


def snapshot(folder: Path) -> dict:
    return {p: p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("reference") / "out"
    code, _, stderr = run_cli(*sweep_args(out, "--jobs", "1"))
    assert code == 0, stderr
    return out


def test_a_worker_that_dies_costs_one_error_row_and_the_sweep_goes_on(
    reference, tmp_path, monkeypatch
):
    monkeypatch.setenv(FAULT_ENV, "kill:binary-t075:15:1")
    out = tmp_path / "crash"
    code, _, stderr = run_cli(*sweep_args(out, "--jobs", "2"))
    assert code == 1, stderr
    assert "Traceback" not in stderr and "1 errors (1 lost with their worker)" in stderr
    table = rows(out)
    assert len(table) == TOTAL
    (lost,) = table[table["status"] == "error"].itertuples()
    assert (lost.agent, lost.n_objects, lost.seed) == ("binary-t075", 15, 1)
    assert lost.error == (
        "WorkerLost: the worker process running it was killed by signal SIGKILL (9) "
        "(the signal the kernel's out-of-memory killer sends)"
    )
    # every other episode is exactly the uninterrupted run's
    ok = pd.read_csv(out / "episodes.csv").query("status == 'ok'").reset_index(drop=True)
    expected = pd.read_csv(reference / "episodes.csv")
    expected = expected[~((expected["agent"] == "binary-t075") & (expected["seed"] == 1))]
    # (the error row's empty cells make the CSV's boolean columns objects)
    pd.testing.assert_frame_equal(ok, expected.reset_index(drop=True), check_dtype=False)

    # without the fault, a rerun computes that one episode and the tables match
    monkeypatch.delenv(FAULT_ENV)
    code, _, stderr = run_cli(*sweep_args(out, "--jobs", "2"))
    assert code == 0 and "ran 1 episodes" in stderr and f"{TOTAL - 1} already" in stderr
    assert (out / "episodes.csv").read_bytes() == (reference / "episodes.csv").read_bytes()


def test_an_episode_past_its_time_limit_is_an_error_row(reference, tmp_path, monkeypatch):
    monkeypatch.setenv(FAULT_ENV, "sleep:oracle:15:2")
    out = tmp_path / "slow"
    start = time.monotonic()
    code, _, stderr = run_cli(*sweep_args(out, "--jobs", "2", "--episode-timeout", "6"))
    assert time.monotonic() - start < 60
    assert code == 1 and "1 errors (1 past --episode-timeout)" in stderr
    table = rows(out)
    late = table[table["status"] == "error"]
    assert list(zip(late["agent"], late["seed"])) == [("oracle", 2)]
    assert late["error"].iloc[0] == "EpisodeTimeout: ran past the episode time limit of 6 s"
    assert (table["status"] == "ok").sum() == TOTAL - 1


def test_the_time_limit_applies_with_one_job_too(tmp_path, monkeypatch):
    monkeypatch.setenv(FAULT_ENV, "sleep:oracle:15:0")
    out = tmp_path / "one"
    argv = ["sweep", SMALL, "--agents", "oracle", "--objects", "15", "--seeds", "1"]
    code, _, stderr = run_cli(
        *argv, "--out", out, "--no-progress", "--no-figures", "--jobs", "1",
        "--episode-timeout", "3",
    )  # fmt: skip
    assert code == 1 and "1 past --episode-timeout" in stderr and "on 1 worker," in stderr


def test_jobs_are_capped_at_the_work(tmp_path):
    out = tmp_path / "capped"
    argv = ["sweep", SMALL, "--agents", "oracle", "--objects", "15", "--seeds", "2"]
    code, _, stderr = run_cli(*argv, "--out", out, "--no-progress", "--no-figures", "--jobs", "500")
    assert code == 0, stderr
    assert "ran 2 episodes" in stderr and "on 2 workers," in stderr


def test_episode_timeout_needs_local_workers(tmp_path, capsys):
    argv = ["sweep", str(SMALL), "--backend", "dask", "--scheduler", "tcp://127.0.0.1:1"]
    assert main([*argv, "--episode-timeout", "5", "--out", str(tmp_path / "o")]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert "--episode-timeout" in line and not (tmp_path / "o").exists()


def _start(out: Path, env: dict) -> subprocess.Popen:
    argv = [str(a) for a in sweep_args(out, "--jobs", "2")]
    return subprocess.Popen(
        [sys.executable, "-m", "navsim", *argv],
        start_new_session=True,  # its own process group, as a terminal's foreground job
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def _wait_for_rows(out: Path, proc: subprocess.Popen, n: int) -> None:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            if len(rows(out)) >= n:
                return
        except (sqlite3.Error, pd.errors.DatabaseError):
            pass
        time.sleep(0.05)
    raise AssertionError(f"the sweep did not store {n} rows: {proc.communicate()}")


@pytest.mark.parametrize("presses", [1, 2])
def test_ctrl_c_stops_at_once_and_prints_the_command_that_resumes(presses, reference, tmp_path):
    out = tmp_path / "interrupted"
    # the stalled episode holds the sweep open until it is interrupted
    proc = _start(out, {**os.environ, FAULT_ENV: "sleep:binary-t075:15:2"})
    try:
        _wait_for_rows(out, proc, TOTAL - 1)
        pressed = time.monotonic()
        for _ in range(presses):
            try:
                os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C reaches the whole process group
            except ProcessLookupError:  # it had already stopped
                break
            time.sleep(0.05)
        stdout, stderr = proc.communicate(timeout=60)
        assert time.monotonic() - pressed < 20  # it stops; it does not finish the sleep
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr
    lines = stderr.splitlines()
    assert "navsim sweep: stopping (every finished episode is kept in the store)" in lines
    assert lines.count("navsim sweep: still stopping: closing the store") <= presses - 1
    (resume,) = [line.split("resume with: ", 1)[1] for line in lines if "resume with: " in line]
    words = shlex.split(resume)
    assert words[:2] == ["navsim", "sweep"] and words[-2:] == ["--out", str(out)]
    assert words.count("--out") == 1

    with closing(sqlite3.connect(out / DB_NAME)) as db:
        assert db.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    kept = rows(out)
    assert len(kept) == TOTAL - 1 and (kept["status"] == "ok").all()
    assert manifest(out)["finished_at"]

    if presses > 1:
        return
    # the printed command, as printed, finishes the sweep in the same folder
    done = subprocess.run(
        [sys.executable, "-m", "navsim", *words[1:]], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    assert "ran 1 episodes" in done.stderr
    assert (out / "episodes.csv").read_bytes() == (reference / "episodes.csv").read_bytes()


def _with_version(folder: Path, version: str | None) -> None:
    with closing(sqlite3.connect(folder / DB_NAME)) as db, db:
        if version is None:
            db.execute("DELETE FROM manifest WHERE key = 'code_version'")
        else:
            db.execute("UPDATE manifest SET value = ? WHERE key = 'code_version'", (version,))


def test_the_store_records_the_code_version(reference):
    version = manifest(reference)["code_version"]
    assert version == code_version() and version.startswith(navsim.__version__)
    here = subprocess.run(
        ["git", "-C", str(Path(navsim.__file__).parent), "rev-parse", "HEAD"],
        capture_output=True, text=True,
    )  # fmt: skip
    if here.returncode == 0:  # a checkout: the commit is part of the version
        assert git_commit() == here.stdout.strip()
        assert version == f"{navsim.__version__}+git.{here.stdout.strip()[:12]}"


@pytest.mark.parametrize("written_by", ["0.0.1+git.0123456789ab", None])
def test_a_folder_of_another_version_is_refused_until_recompute(written_by, reference, tmp_path):
    out = Path(shutil.copytree(reference, tmp_path / "old"))
    _with_version(out, written_by)
    before = snapshot(out)
    code, stdout, stderr = run_cli(*sweep_args(out, "--jobs", "1"))
    assert code == 2 and stdout == ""
    (line,) = stderr.splitlines()
    shown = written_by or "unknown (a store from before navsim recorded its version)"
    assert line.startswith(f"navsim sweep: {out}: its rows were written by navsim {shown}, ")
    assert f"this is navsim {code_version()}" in line
    assert "choose a new --out, or add --recompute to redo all its rows" in line
    assert snapshot(out) == before

    code, _, stderr = run_cli(*sweep_args(out, "--jobs", "1", "--recompute"))
    assert code == 0, stderr
    assert f"ran {TOTAL} episodes" in stderr and "0 already in the store" in stderr
    assert manifest(out)["code_version"] == code_version()
    assert (out / "episodes.csv").read_bytes() == (reference / "episodes.csv").read_bytes()
    code, _, stderr = run_cli(*sweep_args(out, "--jobs", "1"))  # now it simply resumes
    assert code == 0 and "ran 0 episodes" in stderr


def test_resume_continues_the_newest_folder_of_the_scenario(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    base = ["sweep", SMALL, "--agents", "oracle", "--objects", "15", "--no-progress"]
    code, _, stderr = run_cli(*base, "--seeds", "1", "--no-figures", "--jobs", "1")
    assert code == 0, stderr
    (first,) = Path("results").iterdir()
    assert first.name.startswith("small-")
    # a later folder of another scenario: the same file with an added agent (the scenario's own
    # agents only select, so they would keep its hash)
    other = Path("results") / "another"
    code, _, stderr = run_cli(
        "sweep", SMALL, "--agents", "oracle,frcnn-aot-m0", "--objects", "15", "--seeds", "1",
        "--out", other, "--no-progress", "--no-figures", "--jobs", "1",
    )  # fmt: skip
    assert code == 0, stderr
    code, _, stderr = run_cli(*base, "--seeds", "2", "--resume", "--no-figures", "--jobs", "1")
    assert code == 0, stderr
    assert f"-> {first}" in stderr and "ran 1 episodes" in stderr and "1 already" in stderr
    assert sorted(p.name for p in Path("results").iterdir()) == sorted([first.name, "another"])


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--resume"], "--resume: no folder in results/ holds results of 'small'"),
        (["--resume", "--out", "x"], "--resume and --out: give one"),
    ],
)
def test_resume_refusals_are_one_line(extra, needle, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["sweep", str(SMALL), "--no-progress", *extra]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert needle in line
    assert list(tmp_path.iterdir()) == []


def test_agents_takes_models_by_name_or_path_named_after_the_model(reference, tmp_path, capsys):
    model = tmp_path / "models" / "mydet.toml"
    model.parent.mkdir()
    text = (SHIPPED_DIR / "yolov8-aot-m1.toml").read_text()
    model.write_text(text.replace('name = "yolov8-aot-m1"', 'name = "mydet"'))
    out = tmp_path / "added"
    code, _, stderr = run_cli(
        "sweep", SMALL, "--agents", f"oracle,{model},frcnn-aot-m0", "--objects", "15,30",
        "--seeds", "2", "--out", out, "--no-progress", "--no-figures", "--jobs", "2",
    )  # fmt: skip
    assert code == 0, stderr
    assert "3 agents x N [15, 30] x 2 seeds = 12 episodes" in stderr
    table = pd.read_csv(out / "episodes.csv")
    assert list(table["agent"].unique()) == ["oracle", "mydet", "frcnn-aot-m0"]
    assert set(table.loc[table["agent"] == "mydet", "model"]) == {"mydet"}
    added = json.loads(manifest(out)["added_agents"])
    assert added == {"mydet": str(model), "frcnn-aot-m0": "frcnn-aot-m0"}
    # the scenario's agent is the reference run's; an added agent flies exactly as
    # `navsim run --agent` does, because its name (the model's) keys its streams
    oracle = table[table["agent"] == "oracle"].reset_index(drop=True)
    ref = pd.read_csv(reference / "episodes.csv")
    ref = ref[ref["agent"] == "oracle"].reset_index(drop=True)
    same = [c for c in oracle.columns if c != "scenario_hash"]  # the hash covers the agents
    pd.testing.assert_frame_equal(oracle[same].iloc[:2], ref[same].iloc[:2])
    capsys.readouterr()
    argv = ["run", "--scenario", str(SMALL), "--agent", str(model), "--objects", "30"]
    assert main([*argv, "--seed", "1", "--json"]) == 0
    single = json.loads(capsys.readouterr().out)
    row = table[(table["agent"] == "mydet") & (table["n_objects"] == 30) & (table["seed"] == 1)]
    for key in ("outcome", "time_s", "labels_drawn", "belief_changes", "path_length_m"):
        assert row[key].iloc[0] == single[key], key


def test_an_added_model_may_not_take_an_agents_name(tmp_path, capsys):
    copy = tmp_path / "oracle.toml"
    copy.write_text((SHIPPED_DIR / "oracle.toml").read_text())
    spec = load_scenario(SMALL)
    assert with_overrides(spec, agents=["oracle"]).added_agents == {}
    assert main(["sweep", str(SMALL), "--agents", str(copy), "--out", str(tmp_path / "o")]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert "is the model 'oracle', which is already the name of an agent" in line


def test_objects_may_be_space_separated(tmp_path, capsys):
    out = tmp_path / "o"
    argv = ["sweep", str(SMALL), "--agents", "oracle", "--seeds", "1", "--out", str(out)]
    assert main([*argv, "--objects", "0", "15,60", "--no-progress", "--no-figures"]) == 0
    assert "N [0, 15, 60]" in capsys.readouterr().err
    assert main(["sweep", "--objects", "15", "60", str(SMALL)]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert "got '" in line and "(the scenario file goes before --objects)" in line
