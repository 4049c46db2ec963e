"""The results store: one SQLite file per output folder, one row per finished episode.

Rows are keyed by (scenario hash, agent, N, seed) and committed one by one as episodes finish,
in WAL mode, so a sweep killed at any point keeps every episode that had finished and a rerun
computes only what is missing. A manifest table records the scenario text, package versions
and start/end times; a folder holding another scenario's results is refused.
"""

from __future__ import annotations

import dataclasses
import json
import sqlite3
import typing
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path

import pandas as pd

from navsim.scoring import EpisodeResult

DB_NAME = "results.sqlite"

KEY = ("scenario_hash", "agent", "n_objects", "seed")
TIMING_COLUMNS = ("planner_s", "wall_s")
"""Measured, not simulated: they vary run to run and are kept out of the result tables."""

_SQL_TYPES = {bool: "INTEGER", int: "INTEGER", float: "REAL", str: "TEXT"}


def _record_columns() -> list[tuple[str, str]]:
    hints = typing.get_type_hints(EpisodeResult)
    columns = []
    for f in dataclasses.fields(EpisodeResult):
        base = next(
            (
                t
                for t in (bool, int, float, str)
                if t is hints[f.name] or t in typing.get_args(hints[f.name])
            ),
            str,
        )
        columns.append((f.name, _SQL_TYPES[base]))
    return columns


RECORD_COLUMNS = _record_columns()
EXTRA_COLUMNS = [
    ("truth_path_m", "REAL"),
    ("truth_min_time_s", "REAL"),  # T* of SCT (navsim.scoring.min_completion_time_s)
    ("status", "TEXT"),
    ("error", "TEXT"),
    ("finished_at", "TEXT"),
]


class StoreMismatch(ValueError):
    """The output folder holds results of a different scenario."""


def check_folder(folder: str | Path, scenario_hash: str) -> None:
    """Refuse an output folder that holds another scenario's results; writes nothing.

    A folder without a store, or whose store holds no scenario yet, is accepted. Call it before
    announcing a sweep, so that a refusal is the only thing the user sees.

    Raises:
        StoreMismatch: the folder's store holds results of another scenario, or its
            ``results.sqlite`` is not a navsim results store.
    """
    folder = Path(folder)
    path = folder / DB_NAME
    if not path.is_file():
        return
    try:
        db = sqlite3.connect(path)
        try:
            tables = {name for (name,) in db.execute("SELECT name FROM sqlite_master")}
            manifest = (
                dict(db.execute("SELECT key, value FROM manifest").fetchall())
                if "manifest" in tables
                else {}
            )
        finally:
            db.close()
    except sqlite3.DatabaseError as exc:
        raise StoreMismatch(
            f"{path}: not a navsim results store ({exc}): choose another --out"
        ) from None
    held = manifest.get("scenario_hash")
    if held is not None and held != scenario_hash:
        raise StoreMismatch(
            f"{folder}: holds results of scenario {manifest.get('scenario_name')!r} "
            f"(hash {held[:12]}); this scenario differs (hash {scenario_hash[:12]}): "
            "choose another --out"
        )


def package_versions() -> dict[str, str]:
    """Versions of navsim and the packages that decide its numbers."""
    names = ["navsim-openset", "numpy", "scipy", "mujoco", "numba", "pandas", "joblib"]
    versions = {}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


class ResultStore:
    """The SQLite store of one output folder.

    Args:
        folder: the output folder (created if missing).
        scenario_hash: the content hash of the scenario being run, or None to open read-only
            whatever it holds (``navsim report``).
        scenario_text: the scenario file's text, recorded in the manifest of a new store.
        scenario_name: the scenario's name.

    Raises:
        StoreMismatch: when the folder holds results of another scenario.
    """

    def __init__(
        self,
        folder: str | Path,
        *,
        scenario_hash: str | None = None,
        scenario_text: str = "",
        scenario_name: str = "",
    ) -> None:
        self.folder = Path(folder)
        self.path = self.folder / DB_NAME
        if scenario_hash is None and not self.path.exists():
            raise FileNotFoundError(f"{self.path}: no results store here")
        if scenario_hash is not None:
            check_folder(self.folder, scenario_hash)
        self.folder.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(self.path)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=NORMAL")
        columns = ", ".join(f"{name} {kind}" for name, kind in RECORD_COLUMNS + EXTRA_COLUMNS)
        self._db.execute(
            f"CREATE TABLE IF NOT EXISTS episodes (scenario_hash TEXT NOT NULL, {columns}, "
            f"PRIMARY KEY ({', '.join(KEY)}))"
        )
        self._db.execute("CREATE TABLE IF NOT EXISTS manifest (key TEXT PRIMARY KEY, value TEXT)")
        self._db.commit()
        if scenario_hash is None:
            return  # read only: an older store is read as it is
        _add_missing_columns(self._db)
        if "scenario_hash" not in self.manifest():
            self._set_manifest(
                scenario_hash=scenario_hash,
                scenario_text=scenario_text,
                scenario_name=scenario_name,
                versions=json.dumps(package_versions()),
                created_at=_now(),
            )

    def manifest(self) -> dict[str, str]:
        """The manifest as a dict of strings."""
        return dict(self._db.execute("SELECT key, value FROM manifest").fetchall())

    def _set_manifest(self, **values: str) -> None:
        self._db.executemany(
            "INSERT OR REPLACE INTO manifest (key, value) VALUES (?, ?)", list(values.items())
        )
        self._db.commit()

    def mark_started(self, command: str) -> None:
        """Record the start of a (re)run."""
        self._set_manifest(started_at=_now(), command=command, finished_at="")

    def mark_finished(self) -> None:
        """Record the end of a run."""
        self._set_manifest(finished_at=_now())

    def done_keys(self, scenario_hash: str) -> set[tuple[str, int, int]]:
        """(agent, N, seed) of every stored episode that finished without an error."""
        rows = self._db.execute(
            "SELECT agent, n_objects, seed FROM episodes WHERE scenario_hash = ? AND status = 'ok'",
            (scenario_hash,),
        )
        return {(a, int(n), int(s)) for a, n, s in rows}

    def put(self, row: dict) -> None:
        """Insert or replace one episode row and commit it at once."""
        row = {**row, "finished_at": _now()}
        names = ["scenario_hash"] + [c for c, _ in RECORD_COLUMNS + EXTRA_COLUMNS]
        values = [row.get(name) for name in names]
        self._db.execute(
            f"INSERT OR REPLACE INTO episodes ({', '.join(names)}) "
            f"VALUES ({', '.join('?' * len(names))})",
            values,
        )
        self._db.commit()

    def episodes(self) -> pd.DataFrame:
        """Every stored row, sorted by (agent, N, seed); booleans as bool."""
        frame = pd.read_sql_query("SELECT * FROM episodes", self._db)
        for name, kind in RECORD_COLUMNS:
            if kind == "INTEGER" and name in _bool_columns():
                frame[name] = frame[name].astype("boolean")
        return frame.sort_values(["agent", "n_objects", "seed"], kind="stable").reset_index(
            drop=True
        )

    def close(self) -> None:
        """Close the connection."""
        self._db.close()


def _bool_columns() -> set[str]:
    hints = typing.get_type_hints(EpisodeResult)
    return {name for name, hint in hints.items() if hint is bool}


def _add_missing_columns(db: sqlite3.Connection) -> None:
    """Give a store written before a column existed that column (NULL in its old rows)."""
    present = {row[1] for row in db.execute("PRAGMA table_info(episodes)")}
    for name, kind in RECORD_COLUMNS + EXTRA_COLUMNS:
        if name not in present:
            db.execute(f"ALTER TABLE episodes ADD COLUMN {name} {kind}")
    db.commit()
