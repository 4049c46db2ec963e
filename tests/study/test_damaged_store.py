"""Damaged results stores: every command that opens one ends in one line naming the folder and
what is wrong, exits 2, and leaves the folder byte for byte as it was."""

import os
import shutil
import sqlite3
from contextlib import closing
from pathlib import Path

import pytest
from conftest import SMALL, one_episode_store

from navsim.cli.main import main
from navsim.study.results import read_sweep
from navsim.study.scenario import load_scenario, with_overrides
from navsim.study.store import DB_NAME, DamagedStore, ResultStore, check_store
from navsim.study.sweep import run_sweep

OVERRIDES = ["--agents", "oracle", "--objects", "0", "--seeds", "1"]
"""The store's own grid: ``sweep`` with them is the same scenario, so the damage is refused."""

COMMANDS = {
    "report": ["report", "{store}", "--no-figures"],
    "compare": ["compare", "{store}"],
    "robustness": ["robustness", "{store}", "--agents", "oracle,x"],
    "plot": ["plot", "{store}"],
    "sweep": ["sweep", str(SMALL), *OVERRIDES, "--out", "{store}", "--no-progress"],
}


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Path:
    """A finished one-episode sweep folder, never damaged itself: each case damages a copy."""
    return one_episode_store(tmp_path_factory.mktemp("store") / "sweep")


def _sql(statement: str):
    def damage(folder: Path) -> None:
        with closing(sqlite3.connect(folder / DB_NAME)) as db:
            db.execute(statement)
            db.commit()

    return damage


def _replace_with_folder(folder: Path) -> None:
    (folder / DB_NAME).unlink()
    (folder / DB_NAME).mkdir()


def _replace_with_dangling_link(folder: Path) -> None:
    (folder / DB_NAME).unlink()
    (folder / DB_NAME).symlink_to(folder / "nowhere.sqlite")


def _replace_with_link_loop(folder: Path) -> None:
    (folder / DB_NAME).unlink()
    (folder / DB_NAME).symlink_to(DB_NAME)


def _replace_with_text(folder: Path) -> None:
    (folder / DB_NAME).write_bytes(b"not a database " * 200)


# damage -> what the one line says: for every command, or per command ("*": the others; a
# command not named reads such a store, as a report reads one of an older navsim)
CASES = {
    "text-in-boolean": (
        _sql("UPDATE episodes SET completed = 'yes' WHERE rowid = 1"),
        "completed holds 'yes', expected 0 or 1",
    ),
    "number-in-boolean": (
        _sql("UPDATE episodes SET unsafe = 2 WHERE rowid = 1"),
        "unsafe holds 2, expected 0 or 1",
    ),
    "text-in-real": (
        _sql("UPDATE episodes SET time_s = 'fast' WHERE rowid = 1"),
        "time_s holds 'fast', expected a number",
    ),
    "text-in-integer": (
        _sql("UPDATE episodes SET replans = 'many' WHERE rowid = 1"),
        "replans holds 'many', expected an integer",
    ),
    "real-in-integer": (
        _sql("UPDATE episodes SET n_objects = 0.5 WHERE rowid = 1"),
        "n_objects holds 0.5, expected an integer",
    ),
    "null-key": (
        _sql("UPDATE episodes SET agent = NULL WHERE rowid = 1"),
        "agent holds None, expected text in every row",
    ),
    "null-in-an-ok-row": (
        _sql("UPDATE episodes SET completed = NULL WHERE rowid = 1"),
        "completed holds None, expected a boolean in an ok row",
    ),
    "unknown-status": (
        _sql("UPDATE episodes SET status = 'maybe' WHERE rowid = 1"),
        "status holds 'maybe', expected 'ok' or 'error'",
    ),
    "negative-seed": (
        _sql("UPDATE episodes SET seed = -1 WHERE rowid = 1"),
        "seed holds -1, expected an integer >= 0",
    ),
    "missing-episodes-table": (_sql("DROP TABLE episodes"), "it has no episodes table"),
    "missing-manifest-table": (_sql("DROP TABLE manifest"), "it has no manifest table"),
    "missing-column": (
        _sql("ALTER TABLE episodes DROP COLUMN replans"),
        "its episodes table has no column replans",
    ),
    "missing-manifest-column": (
        _sql("ALTER TABLE manifest RENAME COLUMN value TO worth"),
        "its manifest table has no column value",
    ),
    "row-of-another-scenario": (
        _sql("UPDATE episodes SET scenario_hash = 'feedbeef' WHERE rowid = 1"),
        "holds results of scenario hash 'feedbeef'",
    ),
    "manifest-of-another-scenario": (
        _sql("UPDATE manifest SET value = 'feedbeef' WHERE key = 'scenario_hash'"),
        {
            "sweep": "holds results of scenario 'small' (hash feedbeef)",  # as before
            "*": "its manifest's is feedbeef",
        },
    ),
    "another-navsim-version": (
        _sql("UPDATE manifest SET value = '0.0.1' WHERE key = 'code_version'"),
        {"sweep": "its rows were written by navsim 0.0.1"},  # only a sweep minds (as before)
    ),
    "store-is-a-folder": (_replace_with_folder, "cannot be opened (a folder"),
    "store-is-a-dangling-link": (_replace_with_dangling_link, "cannot be opened (a link"),
    "store-is-a-link-loop": (_replace_with_link_loop, "cannot be opened (Too many levels"),
    "store-is-text": (_replace_with_text, "not a navsim results store"),
}


def _files(root: Path) -> dict:
    return {
        p: (p.is_dir(), os.readlink(p) if p.is_symlink() else p.read_bytes() if p.is_file() else 0)
        for p in root.rglob("*")
    }


def _damaged(store: Path, tmp_path: Path, case: str) -> Path:
    copy = Path(shutil.copytree(store, tmp_path / "damaged"))
    CASES[case][0](copy)
    return copy


def _refusal(argv: list[str], folder: Path, capfd) -> str:
    """Run the command; assert exit 2, one line naming the folder, no traceback; the line."""
    code = main([word.format(store=folder) for word in argv])
    out, err = capfd.readouterr()
    assert code == 2, err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert str(folder) in lines[0] and "Traceback" not in err and out == ""
    return lines[0]


def _needle(case: str, command: str) -> str | None:
    needle = CASES[case][1]
    return needle.get(command, needle.get("*")) if isinstance(needle, dict) else needle


@pytest.mark.parametrize(
    ("case", "command"),
    [(case, command) for case in sorted(CASES) for command in COMMANDS if _needle(case, command)],
)
def test_a_damaged_store_is_refused_in_one_line_and_left_as_it_was(
    case, command, store, tmp_path, capfd
):
    needle = _needle(case, command)
    folder = _damaged(store, tmp_path, case)
    before = _files(folder)
    line = _refusal(COMMANDS[command], folder, capfd)
    assert line.startswith(f"navsim {command}: ")
    assert needle in line, line
    assert _files(folder) == before


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_a_store_in_a_folder_that_cannot_be_searched_is_refused(command, store, tmp_path, capfd):
    folder = Path(shutil.copytree(store, tmp_path / "locked"))
    folder.chmod(0o000)
    try:
        if os.access(folder, os.X_OK):
            pytest.skip("this process reads any folder (root)")
        line = _refusal(COMMANDS[command], folder, capfd)
    finally:
        folder.chmod(0o755)
    assert "cannot be opened" in line or "cannot write in" in line, line


def test_the_python_api_raises_damaged_store_and_changes_nothing(store, tmp_path):
    folder = _damaged(store, tmp_path, "text-in-boolean")
    before = _files(folder)
    for read in (read_sweep, check_store, ResultStore):
        with pytest.raises(DamagedStore, match="completed holds 'yes'"):
            read(folder)
    spec = with_overrides(load_scenario(SMALL), agents=["oracle"], objects=[0], seeds=1)
    with pytest.raises(DamagedStore, match="choose another --out"):
        run_sweep(spec, folder, jobs=1, progress=False)
    with pytest.raises(DamagedStore, match="choose another --out"):
        run_sweep(spec, folder, jobs=1, progress=False, recompute=True)
    assert _files(folder) == before


def test_an_error_row_and_a_nan_are_not_damage(store, tmp_path):
    folder = Path(shutil.copytree(store, tmp_path / "fine"))
    with closing(sqlite3.connect(folder / DB_NAME)) as db:
        (scenario_hash,) = db.execute("SELECT scenario_hash FROM episodes").fetchone()
        db.execute(
            "INSERT INTO episodes (scenario_hash, agent, model, n_objects, seed, status, error) "
            "VALUES (?, 'oracle', 'oracle', 0, 1, 'error', 'Traceback ...')",
            (scenario_hash,),
        )
        db.execute("UPDATE episodes SET escape_time_s = NULL WHERE seed = 0")  # NaN, stored
        db.commit()
    assert check_store(folder)["scenario_hash"] == scenario_hash
    episodes = read_sweep(folder).episodes
    assert list(episodes["status"]) == ["ok", "error"]
    assert episodes["completed"].isna().tolist() == [False, True]


def test_reading_a_store_does_not_rewrite_it(store, tmp_path):
    folder = Path(shutil.copytree(store, tmp_path / "read"))
    with closing(sqlite3.connect(folder / DB_NAME)) as db:  # a store in rollback-journal mode
        db.execute("PRAGMA journal_mode=DELETE")
    before = _files(folder)
    assert len(read_sweep(folder).episodes) == 1
    assert _files(folder) == before
