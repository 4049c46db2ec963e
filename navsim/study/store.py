"""The results store: one SQLite file per output folder, one row per finished episode.

Rows are keyed by (scenario hash, agent, N, seed) and committed one by one as episodes finish,
in WAL mode, so a sweep killed at any point keeps every episode that had finished and a rerun
computes only what is missing. A manifest table records the scenario text, the navsim version
that wrote the rows (``code_version``: the package version, and the git commit when navsim runs
from a checkout), package versions and start/end times. A folder holding another scenario's
results is refused, and so is one written by another navsim version, unless every row is
recomputed (``recompute``): results of two code versions never mix in one folder.
"""

from __future__ import annotations

import dataclasses
import json
import sqlite3
import subprocess
import typing
from datetime import UTC, datetime
from functools import lru_cache
from importlib import metadata
from pathlib import Path

import pandas as pd

import navsim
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
_BOOL_COLUMNS = frozenset(
    name
    for name, hint in typing.get_type_hints(EpisodeResult).items()
    if hint is bool or hint == bool | None
)
EXTRA_COLUMNS = [
    ("status", "TEXT"),
    ("error", "TEXT"),
    ("finished_at", "TEXT"),
]


UNKNOWN_VERSION = "unknown (a store from before navsim recorded its version)"
"""What a store without a ``code_version`` in its manifest is taken to hold."""


class StoreMismatch(ValueError):
    """The output folder holds results of another scenario or another navsim version."""


class VersionMismatch(StoreMismatch):
    """The output folder's rows were written by another navsim version."""


@lru_cache(maxsize=1)
def git_commit() -> str | None:
    """The commit of the git checkout navsim is imported from; None for an installed copy.

    Only a checkout whose top level holds this very ``navsim`` package counts, so a wheel
    installed into a virtual environment that lies inside some git repository has no commit.
    """
    package = Path(navsim.__file__).resolve().parent
    try:
        done = subprocess.run(
            ["git", "-C", str(package), "rev-parse", "--show-toplevel", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    words = done.stdout.split()
    if done.returncode != 0 or len(words) != 2 or Path(words[0]).resolve() != package.parent:
        return None
    return words[1]


def code_version() -> str:
    """The version of the code that computes episodes: ``0.1.0``, or ``0.1.0+git.<commit>``."""
    commit = git_commit()
    return navsim.__version__ if commit is None else f"{navsim.__version__}+git.{commit[:12]}"


def read_manifest(folder: str | Path) -> dict[str, str] | None:
    """The manifest of the store in ``folder``, read without changing anything.

    Returns None where there is no store, an empty dict for a store without a manifest.

    Raises:
        StoreMismatch: the folder's ``results.sqlite`` is not a navsim results store.
    """
    path = Path(folder) / DB_NAME
    if not path.is_file():
        return None
    try:
        # read-write, although it only reads: a read-only connection to a WAL store would leave
        # its -wal and -shm files behind, and a refusal must change nothing
        db = sqlite3.connect(path)
        try:
            tables = {name for (name,) in db.execute("SELECT name FROM sqlite_master")}
            if "manifest" not in tables:
                return {}
            return dict(db.execute("SELECT key, value FROM manifest").fetchall())
        finally:
            db.close()
    except sqlite3.Error as exc:
        raise StoreMismatch(f"{path}: not a navsim results store ({exc})") from None


def check_folder(
    folder: str | Path,
    scenario_hash: str,
    *,
    version: str | None = None,
    recompute: bool = False,
) -> None:
    """Refuse an output folder that holds another scenario's or version's results; writes nothing.

    A folder without a store, or whose store holds no scenario yet, is accepted. Call it before
    announcing a sweep, so that a refusal is the only thing the user sees.

    Args:
        folder: the output folder.
        scenario_hash: the content hash of the scenario to run.
        version: the navsim version that will write rows (default: ``code_version()``).
        recompute: every row will be recomputed, so rows of another version are accepted.

    Raises:
        StoreMismatch: the folder's store holds results of another scenario, or its
            ``results.sqlite`` is not a navsim results store.
        VersionMismatch: its rows were written by another navsim version (and not
            ``recompute``).
    """
    folder = Path(folder)
    try:
        manifest = read_manifest(folder)
    except StoreMismatch as exc:
        raise StoreMismatch(f"{exc}: choose another --out") from None
    held = None if manifest is None else manifest.get("scenario_hash")
    if held is None:
        return
    if held != scenario_hash:
        raise StoreMismatch(
            f"{folder}: holds results of scenario {manifest.get('scenario_name')!r} "
            f"(hash {held[:12]}); this scenario's parameters or agents differ (hash "
            f"{scenario_hash[:12]}): choose another --out"
        )
    version = code_version() if version is None else version
    written_by = manifest.get("code_version", UNKNOWN_VERSION)
    if written_by != version and not recompute:
        raise VersionMismatch(
            f"{folder}: its rows were written by navsim {written_by}, this is navsim {version}, "
            "and results of two versions do not mix: choose a new --out, or add --recompute "
            "to redo all its rows"
        )


def newest_store_folder(root: str | Path, scenario_hash: str) -> Path | None:
    """The folder under ``root`` holding ``scenario_hash``'s results, started last; or None.

    This is what ``navsim sweep --resume`` continues. Only folders directly under ``root`` are
    looked at; those without a store, or with a file that is not one, are passed over.
    """
    found: list[tuple[str, str, Path]] = []
    for folder in Path(root).iterdir() if Path(root).is_dir() else ():
        try:
            manifest = read_manifest(folder) if folder.is_dir() else None
        except StoreMismatch:
            continue
        if manifest and manifest.get("scenario_hash") == scenario_hash:
            started = manifest.get("started_at") or manifest.get("created_at", "")
            found.append((started, folder.name, folder))
    return max(found)[2] if found else None


def check_results_folder(folder: str | Path) -> None:
    """Refuse, in one line, a folder ``navsim report`` or ``plot`` cannot read; writes nothing.

    Raises:
        StoreMismatch: no ``results.sqlite`` in ``folder``, or one that is not a navsim store.
    """
    manifest = read_manifest(folder)
    if manifest is None:
        raise StoreMismatch(f"{folder}: no {DB_NAME} here (not a sweep folder)")
    if "scenario_hash" not in manifest:
        raise StoreMismatch(
            f"{Path(folder) / DB_NAME}: not a navsim results store (it has no manifest)"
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
        version: the navsim version writing rows (default: ``code_version()``).
        recompute: delete every stored row first (rows of another version are then accepted,
            and the manifest takes this version).
        extra: further manifest entries of a new store (e.g. agents added on the command line).

    Raises:
        StoreMismatch: when the folder holds results of another scenario, or (without
            ``recompute``) of another navsim version.
    """

    def __init__(
        self,
        folder: str | Path,
        *,
        scenario_hash: str | None = None,
        scenario_text: str = "",
        scenario_name: str = "",
        version: str | None = None,
        recompute: bool = False,
        extra: dict[str, str] | None = None,
    ) -> None:
        self.folder = Path(folder)
        self.path = self.folder / DB_NAME
        if scenario_hash is None and not self.path.exists():
            raise FileNotFoundError(f"{self.path}: no results store here")
        if scenario_hash is not None:
            version = code_version() if version is None else version
            check_folder(self.folder, scenario_hash, version=version, recompute=recompute)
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
            return
        if recompute:
            self._db.execute("DELETE FROM episodes")
            self._set_manifest(code_version=version, versions=json.dumps(package_versions()))
        if "scenario_hash" not in self.manifest():
            self._set_manifest(
                scenario_hash=scenario_hash,
                scenario_text=scenario_text,
                scenario_name=scenario_name,
                code_version=version,
                versions=json.dumps(package_versions()),
                created_at=_now(),
                **(extra or {}),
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
        for name, _ in RECORD_COLUMNS:
            if name in _BOOL_COLUMNS:
                frame[name] = frame[name].astype("boolean")
        return frame.sort_values(["agent", "n_objects", "seed"], kind="stable").reset_index(
            drop=True
        )

    def close(self) -> None:
        """Close the connection."""
        self._db.close()
