import faulthandler
import io
import json
import os
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from contextlib import closing, redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import SCENARIO_CORPUS, SMALL

import navsim.study.sweep as sweep_module
from navsim.cli.main import main
from navsim.study.scenario import load_scenario, with_overrides
from navsim.study.store import DB_NAME, ResultStore, StoreMismatch, check_folder
from navsim.study.sweep import BackendError, Cell, grid, run_cell, run_sweep

FAILING = SCENARIO_CORPUS / "failing.toml"
AGENTS = ["oracle", "binary-t075", "yolov8-aot-m0"]
TOTAL = 3 * 2 * 3  # small.toml: agents x N [15, 30] x 3 seeds


def run_cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def sweep_args(scenario: Path, out: Path, *extra: str) -> list[str]:
    return ["sweep", str(scenario), "--out", str(out), "--no-progress", "--no-figures", *extra]


def stored(folder: Path) -> pd.DataFrame:
    """Every row of the store as SQLite holds it, in key order (timestamps included)."""
    with closing(sqlite3.connect(folder / DB_NAME)) as db:
        return pd.read_sql_query("SELECT * FROM episodes ORDER BY agent, n_objects, seed", db)


def manifest(folder: Path) -> dict[str, str]:
    with closing(sqlite3.connect(folder / DB_NAME)) as db:
        return dict(db.execute("SELECT key, value FROM manifest").fetchall())


def count_rows(folder: Path) -> tuple[int, int]:
    """(rows, distinct keys) in the store."""
    with closing(sqlite3.connect(folder / DB_NAME)) as db:
        return db.execute(
            "SELECT COUNT(*), COUNT(DISTINCT scenario_hash || '/' || agent || '/' || n_objects "
            "|| '/' || seed) FROM episodes"
        ).fetchone()


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """An uninterrupted run of small.toml in this process (--jobs 1)."""
    out = tmp_path_factory.mktemp("reference") / "out"
    code, stdout, stderr = run_cli(*sweep_args(SMALL, out, "--jobs", "1"))
    assert code == 0, stderr
    assert f"ran {TOTAL} episodes" in stderr and "0 errors" in stderr
    assert "oracle" in stdout  # the summary table
    return out


@pytest.fixture
def copy_of(tmp_path):
    def copy(folder: Path) -> Path:
        return Path(shutil.copytree(folder, tmp_path / "copy"))

    return copy


def test_grid_is_n_major_with_complete_seed_pairs():
    spec = with_overrides(load_scenario(SMALL), objects=[30, 15], seeds=2)
    cells = grid(spec)
    assert len(cells) == 3 * 2 * 2 and len(set(cells)) == len(cells)
    assert cells[:3] == [Cell(a, 30, 0) for a in AGENTS]
    assert [c.n_objects for c in cells] == [30] * 6 + [15] * 6
    for start in range(0, len(cells), 3):  # every prefix of whole (N, seed) blocks is paired
        assert {(c.n_objects, c.seed) for c in cells[start : start + 3]} == {
            (cells[start].n_objects, cells[start].seed)
        }


def _wrapped_interrupt(scenario):
    """A planner factory hit by Ctrl-C inside compiled code: a SystemError caused by it."""
    try:
        raise KeyboardInterrupt
    except KeyboardInterrupt as interrupt:
        raise SystemError("returned a result with an exception set") from interrupt


def _plain_failure(scenario):
    raise SystemError("a genuine failure")


def test_an_interrupt_wrapped_by_compiled_code_stops_the_cell_instead_of_failing_it():
    from navsim.stages import Stages

    spec = load_scenario(SMALL)
    oracle, cell = spec.agents["oracle"], Cell("oracle", 0, 0)
    with pytest.raises(KeyboardInterrupt):
        run_cell(spec.scenario, spec.content_hash, oracle, cell,
                 Stages("hit", planner=_wrapped_interrupt))  # fmt: skip
    row = run_cell(spec.scenario, spec.content_hash, oracle, cell,
                   Stages("broken", planner=_plain_failure))  # fmt: skip
    assert row["status"] == "error" and "a genuine failure" in row["error"]


def test_run_cell_turns_a_failure_into_an_error_row():
    spec = load_scenario(FAILING)
    row = run_cell(spec.scenario, spec.content_hash, spec.agents["oracle"], Cell("oracle", 15, 0))
    assert row["status"] == "error" and row["agent"] == "oracle" and row["n_objects"] == 15
    assert "ValueError" in row["error"] and "could not be placed" in row["error"]
    ok = run_cell(spec.scenario, spec.content_hash, spec.agents["oracle"], Cell("oracle", 0, 1))
    assert ok["status"] == "ok" and ok["completed"] and ok["error"] is None


def test_reference_run_stores_every_episode_once(reference):
    rows = stored(reference)
    assert count_rows(reference) == (TOTAL, TOTAL)
    expected = {(c.agent, c.n_objects, c.seed) for c in grid(load_scenario(SMALL))}
    assert set(zip(rows["agent"], rows["n_objects"], rows["seed"])) == expected
    assert (rows["status"] == "ok").all() and rows["error"].isna().all()
    assert (rows["scenario_hash"] == load_scenario(SMALL).content_hash).all()
    info = manifest(reference)
    assert info["scenario_text"] == SMALL.read_text() and info["scenario_name"] == "small"
    assert "numpy" in json.loads(info["versions"])
    assert info["created_at"] and info["started_at"] and info["finished_at"]
    with closing(sqlite3.connect(reference / DB_NAME)) as db:
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    table = pd.read_csv(reference / "episodes.csv")
    assert len(table) == TOTAL and "wall_s" not in table and "finished_at" not in table
    assert list(table["agent"].unique()) == AGENTS  # the scenario's order
    timings = pd.read_csv(reference / "timings.csv")
    assert len(timings) == TOTAL and (timings["wall_s"] > 0).all()


def test_seeds_are_paired_every_agent_flies_the_same_world(reference):
    table = pd.read_csv(reference / "episodes.csv")
    per_world = table.groupby(["n_objects", "seed"])["truth_path_m"].nunique()
    assert (per_world == 1).all()  # one ground-truth path per (N, seed), whatever the agent
    assert table.groupby("n_objects")["truth_path_m"].nunique().min() > 1  # seeds differ
    assert table.groupby(["n_objects", "seed"])["labels_drawn"].nunique().max() > 1


def test_summary_relative_time_spl_and_rates(reference):
    summary = pd.read_csv(reference / "summary.csv")
    table = pd.read_csv(reference / "episodes.csv")
    assert len(summary) == 3 * 2 and (summary["episodes"] == 3).all()
    oracle = summary[summary["agent"] == "oracle"]
    assert (oracle["relative_time"] == 1.0).all() and (oracle["relative_pairs"] == 3).all()
    assert summary["spl"].between(0.0, 1.0).all() and (summary["spl_episodes"] == 3).all()
    others = summary[summary["agent"] != "oracle"]
    assert (others["relative_time"].dropna() > 0).all()
    for name, column in [("completion", "completed"), ("unsafe", "unsafe"),
                         ("collision", "collided"), ("safe_mission", "safe_mission")]:  # fmt: skip
        by_hand = table.groupby(["agent", "n_objects"])[column].mean()
        got = summary.set_index(["agent", "n_objects"])[f"{name}_rate"]
        pd.testing.assert_series_equal(got.sort_index(), by_hand.sort_index(), check_names=False)
        assert (summary[f"{name}_lo"] <= summary[f"{name}_rate"]).all()
        assert (summary[f"{name}_rate"] <= summary[f"{name}_hi"]).all()


def test_jobs_2_gives_the_same_tables(reference, tmp_path):
    out = tmp_path / "jobs2"
    code, _, stderr = run_cli(*sweep_args(SMALL, out, "--jobs", "2"))
    assert code == 0, stderr
    assert (out / "episodes.csv").read_bytes() == (reference / "episodes.csv").read_bytes()
    assert (out / "summary.csv").read_bytes() == (reference / "summary.csv").read_bytes()


def test_grid_order_does_not_change_the_table(reference, tmp_path):
    out = tmp_path / "reversed"
    code, _, stderr = run_cli(*sweep_args(SMALL, out, "--objects", "30,15", "--jobs", "1"))
    assert code == 0, stderr
    assert "N [30, 15]" in stderr
    assert (out / "episodes.csv").read_bytes() == (reference / "episodes.csv").read_bytes()
    assert (out / "summary.csv").read_bytes() == (reference / "summary.csv").read_bytes()


def test_dask_backend_gives_the_same_table(reference, tmp_path):
    distributed = pytest.importorskip("distributed", reason="dask[distributed] not installed")
    out = tmp_path / "dask"
    faulthandler.dump_traceback_later(180, exit=True)  # a hung cluster fails, never hangs
    try:
        with distributed.LocalCluster(
            host="127.0.0.1", n_workers=2, threads_per_worker=1, processes=True,
            dashboard_address=None,
        ) as cluster:  # fmt: skip
            code, _, stderr = run_cli(
                *sweep_args(
                    SMALL, out, "--backend", "dask", "--scheduler", cluster.scheduler_address
                )
            )
        assert cluster.status.name == "closed"
    finally:
        faulthandler.cancel_dump_traceback_later()
    assert code == 0, stderr
    assert f"ran {TOTAL} episodes" in stderr
    assert (out / "episodes.csv").read_bytes() == (reference / "episodes.csv").read_bytes()


def test_dask_backend_needs_a_scheduler(tmp_path, capsys):
    assert main(sweep_args(SMALL, tmp_path / "out", "--backend", "dask")) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and "--scheduler" in lines[0]
    assert not (tmp_path / "out").exists()


def _closed_port() -> str:
    with closing(socket.socket()) as probe:
        probe.bind(("127.0.0.1", 0))
        return f"tcp://127.0.0.1:{probe.getsockname()[1]}"


def test_an_unreachable_scheduler_is_refused_before_anything_is_written(tmp_path, monkeypatch):
    pytest.importorskip("distributed", reason="dask[distributed] not installed")
    monkeypatch.setattr(sweep_module, "DASK_CONNECT_TIMEOUT_S", 1.0)
    address = _closed_port()
    out = tmp_path / "out"
    with pytest.raises(BackendError) as caught:
        run_sweep(load_scenario(SMALL), out, backend="dask", scheduler=address, progress=False)
    message = str(caught.value)
    assert message.startswith(f"--scheduler {address}: cannot connect") and "\n" not in message
    assert not out.exists()


def test_an_unreachable_scheduler_exits_2(tmp_path, monkeypatch, capsys):
    pytest.importorskip("distributed", reason="dask[distributed] not installed")
    monkeypatch.setattr(sweep_module, "DASK_CONNECT_TIMEOUT_S", 1.0)
    address = _closed_port()
    argv = sweep_args(SMALL, tmp_path / "out", "--backend", "dask", "--scheduler", address)
    assert main(argv) == 2
    last = capsys.readouterr().err.splitlines()[-1]  # after the sweep's header line
    assert last.startswith(f"navsim sweep: --scheduler {address}: cannot connect")
    assert not (tmp_path / "out").exists()


def _live_members(pgid: int) -> list[int]:
    """Processes of the group that are not zombies (Linux /proc)."""
    members = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[2]) == pgid and fields[0] not in ("Z", "X"):
            members.append(int(entry.name))
    return members


def test_sigkill_part_way_then_rerun_gives_the_uninterrupted_table(reference, tmp_path):
    out = tmp_path / "killed"
    argv = sweep_args(SMALL, out, "--jobs", "2")
    db = out / DB_NAME
    proc = subprocess.Popen(
        [sys.executable, "-m", "navsim", *argv],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120
        rows = 0
        while proc.poll() is None and time.monotonic() < deadline:
            if db.exists():
                try:
                    rows = count_rows(out)[0]
                except sqlite3.OperationalError:  # the table is not created yet
                    rows = 0
            if rows >= 3:
                os.killpg(proc.pid, signal.SIGKILL)
                break
            time.sleep(0.005)
    finally:
        if proc.poll() is None and rows < 3:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL, "the sweep ended before it could be killed"
    if Path("/proc").is_dir():  # the workers died with it
        deadline = time.monotonic() + 10
        while _live_members(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _live_members(proc.pid) == []

    kept, distinct = count_rows(out)
    assert 3 <= kept < TOTAL and distinct == kept
    assert not (out / "episodes.csv").exists()

    # navsim report works on the partial run, and what was kept is correct
    code, stdout, stderr = run_cli("report", out)
    assert code == 0, stderr
    partial = pd.read_csv(out / "episodes.csv")
    assert len(partial) == kept and (out / "summary.csv").exists()
    full = pd.read_csv(reference / "episodes.csv")
    merged = partial.merge(full, on=["agent", "n_objects", "seed"], suffixes=("", "_ref"))
    assert len(merged) == kept
    for column in ("outcome", "time_s", "path_length_m", "labels_drawn", "truth_path_m"):
        assert (merged[column] == merged[f"{column}_ref"]).all(), column

    code, _, stderr = run_cli(*argv)  # the same command on the same folder
    assert code == 0, stderr
    assert f"ran {TOTAL - kept} episodes" in stderr and f"{kept} already in the store" in stderr
    assert count_rows(out) == (TOTAL, TOTAL)
    assert (out / "episodes.csv").read_bytes() == (reference / "episodes.csv").read_bytes()
    assert (out / "summary.csv").read_bytes() == (reference / "summary.csv").read_bytes()


def test_rerunning_a_finished_sweep_computes_nothing(reference, copy_of):
    out = copy_of(reference)
    before = stored(out)
    code, _, stderr = run_cli(*sweep_args(SMALL, out, "--jobs", "2"))
    assert code == 0, stderr
    assert "ran 0 episodes" in stderr and f"{TOTAL} already in the store" in stderr
    pd.testing.assert_frame_equal(stored(out), before)  # finished_at too: nothing rewritten
    assert (out / "episodes.csv").read_bytes() == (reference / "episodes.csv").read_bytes()
    assert manifest(out)["started_at"] >= manifest(reference)["started_at"]


def test_an_edited_comment_is_not_a_changed_scenario(reference, copy_of, tmp_path):
    out = copy_of(reference)
    edited = tmp_path / "small.toml"
    edited.write_text("# reworded\n" + SMALL.read_text().replace("test sweep", "a test sweep"))
    code, _, stderr = run_cli(*sweep_args(edited, out, "--jobs", "1"))
    assert code == 0, stderr
    assert "ran 0 episodes" in stderr


def test_a_changed_scenario_is_refused_and_nothing_is_written(reference, copy_of, tmp_path):
    out = copy_of(reference)
    changed = tmp_path / "small.toml"
    changed.write_text(SMALL.read_text().replace("time_limit_s = 60.0", "time_limit_s = 61.0"))
    before_rows, before_manifest = stored(out), manifest(out)
    before_files = {p.name: p.read_bytes() for p in out.iterdir()}
    code, stdout, stderr = run_cli(*sweep_args(changed, out, "--jobs", "1"))
    assert code == 2
    last = stderr.splitlines()[-1]
    assert last.startswith("navsim sweep: ") and str(out) in last and "'small'" in last
    assert "choose another --out" in last
    assert stdout == ""
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before_files
    pd.testing.assert_frame_equal(stored(out), before_rows)
    assert manifest(out) == before_manifest


def test_a_changed_scenario_is_refused_in_one_line(reference, copy_of, tmp_path):
    out = copy_of(reference)
    changed = tmp_path / "small.toml"
    changed.write_text(SMALL.read_text().replace("time_limit_s = 60.0", "time_limit_s = 61.0"))
    code, _, stderr = run_cli(*sweep_args(changed, out, "--jobs", "1"))
    assert code == 2
    assert len(stderr.splitlines()) == 1, stderr


def test_the_store_refuses_another_scenario_without_touching_the_file(reference, copy_of):
    out = copy_of(reference)
    before = (out / DB_NAME).read_bytes()
    with pytest.raises(StoreMismatch, match="choose another --out"):
        check_folder(out, "0" * 64)
    with pytest.raises(StoreMismatch, match="choose another --out"):
        ResultStore(out, scenario_hash="0" * 64)
    assert (out / DB_NAME).read_bytes() == before
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in reference.iterdir())
    check_folder(out, load_scenario(SMALL).content_hash)  # its own scenario is accepted
    check_folder(out.parent / "elsewhere", "0" * 64)  # so is a folder without a store
    assert not (out.parent / "elsewhere").exists()


def test_a_folder_with_a_foreign_file_is_refused(tmp_path):
    (tmp_path / DB_NAME).write_text("not a database, just text " * 100)
    with pytest.raises(StoreMismatch, match="not a navsim results store"):
        check_folder(tmp_path, "0" * 64)


def test_overrides_run_exactly_the_subgrid_with_the_same_results(reference, tmp_path):
    out = tmp_path / "subset"
    code, _, stderr = run_cli(
        *sweep_args(SMALL, out, "--agents", "yolov8-aot-m0,oracle", "--objects", "30",
                    "--seeds", "2", "--jobs", "1")
    )  # fmt: skip
    assert code == 0, stderr
    assert "2 agents x N [30] x 2 seeds = 4 episodes" in stderr
    rows = stored(out)
    assert set(zip(rows["agent"], rows["n_objects"], rows["seed"])) == {
        (a, 30, s) for a in ("yolov8-aot-m0", "oracle") for s in (0, 1)
    }
    subset = pd.read_csv(out / "episodes.csv")
    full = pd.read_csv(reference / "episodes.csv")
    full = full[full["agent"].isin(["yolov8-aot-m0", "oracle"]) & (full["n_objects"] == 30)]
    full = full[full["seed"] < 2].reset_index(drop=True)
    # an episode does not depend on the grid (a text column that is empty in the subset reads
    # back as floats: the values are compared, not what the reader guessed of their type)
    pd.testing.assert_frame_equal(subset, full, check_dtype=False)


def test_more_seeds_extend_a_finished_sweep_in_place(reference, copy_of):
    out = copy_of(reference)
    code, _, stderr = run_cli(*sweep_args(SMALL, out, "--seeds", "4", "--jobs", "2"))
    assert code == 0, stderr
    assert "ran 6 episodes" in stderr and f"{TOTAL} already in the store" in stderr
    assert count_rows(out) == (TOTAL + 6, TOTAL + 6)
    table = pd.read_csv(out / "episodes.csv")
    assert sorted(table.loc[table["seed"] == 3, "n_objects"]) == [15, 15, 15, 30, 30, 30]
    old = table[table["seed"] < 3].reset_index(drop=True)
    pd.testing.assert_frame_equal(old, pd.read_csv(reference / "episodes.csv"))


def test_unknown_override_agent_exits_2(tmp_path, capsys):
    assert main(sweep_args(SMALL, tmp_path / "out", "--agents", "oracle,nobody")) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and "nobody" in lines[0] and str(SMALL) in lines[0]
    assert not (tmp_path / "out").exists()


def test_a_failing_episode_is_recorded_with_its_traceback_and_the_rest_finish(tmp_path):
    out = tmp_path / "failing"
    code, _, stderr = run_cli(*sweep_args(FAILING, out, "--jobs", "2"))
    assert code == 1
    assert "4 episodes failed" in stderr and "4 errors" in stderr
    rows = stored(out)
    assert len(rows) == 2 * 2 * 2
    errors = rows[rows["n_objects"] == 15]
    assert (errors["status"] == "error").all() and len(errors) == 4
    for text in errors["error"]:
        assert text.startswith("Traceback (most recent call last)")
        assert "generate_world" in text and "ValueError: object" in text
        assert "could not be placed" in text
    fine = rows[rows["n_objects"] == 0]
    assert (fine["status"] == "ok").all() and len(fine) == 4
    assert fine["completed"].astype(bool).all() and fine["error"].isna().all()
    table = pd.read_csv(out / "episodes.csv")
    assert list(table["status"]) == ["ok", "ok", "error", "error"] * 2
    summary = pd.read_csv(out / "summary.csv")
    assert list(summary["n_objects"]) == [0, 0] and (summary["episodes"] == 2).all()

    # a rerun retries the error rows (and only them), replacing each in place
    code, _, stderr = run_cli(*sweep_args(FAILING, out, "--jobs", "1"))
    assert code == 1 and "ran 4 episodes" in stderr and "4 already in the store" in stderr
    again = stored(out)
    assert len(again) == 8 and count_rows(out) == (8, 8)
    ok_before = rows[rows["status"] == "ok"].reset_index(drop=True)
    pd.testing.assert_frame_equal(again[again["status"] == "ok"].reset_index(drop=True), ok_before)


def test_an_error_row_that_succeeds_on_rerun_is_replaced(reference, copy_of):
    out = copy_of(reference)
    with closing(sqlite3.connect(out / DB_NAME)) as db, db:  # as a transient failure leaves it
        db.execute(
            "UPDATE episodes SET status = 'error', error = 'Traceback: MemoryError', "
            "completed = NULL, time_s = NULL WHERE agent = 'binary-t075' AND n_objects = 30 "
            "AND seed = 1"
        )
    code, _, stderr = run_cli(*sweep_args(SMALL, out, "--jobs", "1"))
    assert code == 0, stderr
    assert "ran 1 episodes" in stderr
    assert count_rows(out) == (TOTAL, TOTAL)
    assert (out / "episodes.csv").read_bytes() == (reference / "episodes.csv").read_bytes()


def test_report_rebuilds_the_exports(reference, copy_of):
    out = copy_of(reference)
    for name in ("episodes.csv", "summary.csv", "timings.csv"):
        (out / name).unlink()
    code, stdout, stderr = run_cli("report", out)
    assert code == 0, stderr
    assert (out / "episodes.csv").read_bytes() == (reference / "episodes.csv").read_bytes()
    assert (out / "summary.csv").read_bytes() == (reference / "summary.csv").read_bytes()
    assert "yolov8-aot-m0" in stdout and f"{TOTAL} episodes (0 errors)" in stderr


def test_report_without_a_store_exits_2(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and DB_NAME in lines[0]
    assert list(tmp_path.iterdir()) == []


def test_the_default_scenario_is_the_paper(tmp_path):
    out = tmp_path / "paper"
    code, _, stderr = run_cli(
        "sweep", "--agents", "oracle", "--objects", "0", "--seeds", "1", "--jobs", "1",
        "--out", out, "--no-progress",
    )  # fmt: skip
    assert code == 0, stderr
    assert manifest(out)["scenario_name"] == "paper"
    assert count_rows(out) == (1, 1)


def test_every_row_stores_the_sct_reference_time(reference):
    from navsim.dynamics import min_time_to_cover
    from navsim.episode import generated_truth_reference

    rows = stored(reference)
    scenario = load_scenario(SMALL).scenario
    beaten = 0
    for _, row in rows.iterrows():
        truth = generated_truth_reference(scenario, int(row["n_objects"]), int(row["seed"]))
        length, fastest = truth.path_m, truth.min_time_s
        if length is None:
            assert np.isnan(row["truth_path_m"]) and np.isnan(row["truth_min_time_s"])
            continue
        assert row["truth_path_m"] == pytest.approx(length)
        assert row["truth_min_time_s"] == pytest.approx(fastest)
        if not row["completed"]:
            continue
        # no flight is faster than the bang-coast time of the length it flew (up to MuJoCo's
        # semi-implicit Euler, a few centimetres ahead of the exact double integrator) ...
        assert row["time_s"] >= min_time_to_cover(row["path_length_m"], 2.5, 4.0) - 0.05
        # ... so one that beats T* took a shortcut the truth's zones and margins forbid: it
        # flew less than the truth chain's reach, itself at most its length minus the radius
        if row["time_s"] < row["truth_min_time_s"]:
            assert row["path_length_m"] < row["truth_path_m"] - 2.0
            beaten += 1
    assert beaten < len(rows) / 4  # rare, and SCT caps it at 1
