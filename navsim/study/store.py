"""The results store: one SQLite file per output folder, one row per finished episode.

Rows are keyed by (scenario hash, agent, N, seed) and committed one by one as episodes finish,
in WAL mode, so a sweep killed at any point keeps every episode that had finished and a rerun
computes only what is missing. A manifest table records the scenario text, the navsim version
that wrote the rows (``code_version``: the package version, and the git commit when navsim runs
from a checkout), package versions and start/end times. A folder holding another scenario's
results is refused, and so is one written by another navsim version, unless every row is
recomputed (``recompute``): results of two code versions never mix in one folder.
A store that cannot be opened, lacks a table or a column, or holds a row that does not parse is
refused (``DamagedStore``) before anything reads its rows or writes to it, and left as it was.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sqlite3
import stat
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


class DamagedStore(StoreMismatch):
    """The folder's store cannot be opened, or lacks a table or column, or a row does not parse.

    Raised before anything is read from its rows or written to it; the message is one line
    naming the file and what is wrong.
    """


_NOT_NULL = frozenset(("agent", "model", "n_objects", "seed", "status"))
"""Columns every row fills, error rows included (``sweep._cell_key`` and the status)."""


def _column_checks() -> list[tuple[str, str, str]]:
    """(column, SQL condition that a bad value meets, what the column holds) per check.

    An error row holds only its key, status and error: the record columns may be NULL there.
    A ``float`` record column may be NULL in any row, as SQLite stores NaN as NULL.
    """
    hints = typing.get_type_hints(EpisodeResult)
    optional = {name for name, hint in hints.items() if type(None) in typing.get_args(hint)}
    kinds = {
        "INTEGER": ("'integer'", "an integer"),
        "REAL": ("'real', 'integer'", "a number"),
        "TEXT": ("'text'", "text"),
    }
    checks = [
        ("status", "status IS NULL OR status NOT IN ('ok', 'error')", "'ok' or 'error'"),
        ("scenario_hash", "typeof(scenario_hash) != 'text'", "text"),
    ]
    for name, sql_type in RECORD_COLUMNS + EXTRA_COLUMNS:
        what = "a boolean" if name in _BOOL_COLUMNS else kinds[sql_type][1]
        if name in _NOT_NULL:
            checks.append((name, f"{name} IS NULL", f"{what} in every row"))
        elif name in hints and name not in optional and hints[name] is not float:
            checks.append((name, f"{name} IS NULL AND status = 'ok'", f"{what} in an ok row"))
        if name in _BOOL_COLUMNS:
            condition = f"typeof({name}) NOT IN ('integer', 'null') OR {name} NOT IN (0, 1)"
            checks.append((name, condition, "0 or 1 (a boolean)"))
        else:
            types, what = kinds[sql_type]
            checks.append((name, f"typeof({name}) NOT IN ({types}, 'null')", what))
    checks += [(name, f"{name} < 0", "an integer >= 0") for name in ("n_objects", "seed")]
    return checks


_CHECKS = _column_checks()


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


def _store_file(folder: str | Path) -> Path | None:
    """``folder``'s ``results.sqlite``; None where there is none.

    Raises:
        DamagedStore: it is there but is no file that can be opened (a folder, a broken link,
            a folder that cannot be searched).
    """
    path = Path(folder) / DB_NAME
    try:
        mode = os.stat(path).st_mode
    except (FileNotFoundError, NotADirectoryError):
        if os.path.lexists(path):
            raise DamagedStore(f"{path}: cannot be opened (a link to nothing)") from None
        return None
    except OSError as exc:
        raise DamagedStore(f"{path}: cannot be opened ({exc.strerror})") from None
    if not stat.S_ISREG(mode):
        kind = "a folder" if stat.S_ISDIR(mode) else "not a regular file"
        raise DamagedStore(f"{path}: cannot be opened ({kind}, not a database file)")
    return path


def _sqlite_problem(path: Path, exc: sqlite3.Error) -> StoreMismatch:
    """The one-line refusal for a SQLite error met while reading ``path``."""
    if isinstance(exc, sqlite3.OperationalError):  # the file is fine, opening it failed
        return DamagedStore(f"{path}: cannot be read ({exc})")
    return StoreMismatch(f"{path}: not a navsim results store ({exc})")


def _manifest(db: sqlite3.Connection, path: Path) -> dict[str, str] | None:
    """The manifest of an open store, its tables and columns checked; None if not set up."""
    tables = {name for (name,) in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    if not tables & {"episodes", "manifest"}:
        return None  # a database navsim has not set up yet
    for table in ("episodes", "manifest"):
        if table not in tables:
            raise DamagedStore(f"{path}: damaged results store: it has no {table} table")
    wanted = {
        "episodes": ["scenario_hash"] + [name for name, _ in RECORD_COLUMNS + EXTRA_COLUMNS],
        "manifest": ["key", "value"],
    }
    for table, names in wanted.items():
        held = {row[1] for row in db.execute(f"PRAGMA table_info({table})")}
        missing = [name for name in names if name not in held]
        if missing:
            raise DamagedStore(
                f"{path}: damaged results store: its {table} table has no column "
                f"{', '.join(missing)} (edited, or written by a navsim of another schema)"
            )
    return dict(db.execute("SELECT key, value FROM manifest").fetchall())


def manifest_variants(manifest: dict[str, str]) -> dict[str, dict]:
    """The manifest's ``variants`` entry (row hash -> {"name", "values"}), the base's first.

    Empty for a sweep without variants, or an entry that does not parse.
    """
    try:
        found = json.loads(manifest.get("variants") or "{}")
    except json.JSONDecodeError:
        return {}
    if not isinstance(found, dict):
        return {}
    own = manifest.get("scenario_hash")
    return dict(sorted(found.items(), key=lambda item: item[0] != own))


def stored_hashes(manifest: dict[str, str]) -> list[str]:
    """The scenario hashes a store's rows may hold: its scenario's, then its variants'."""
    own = manifest.get("scenario_hash")
    found = [own] if own is not None else []
    return found + [h for h in manifest_variants(manifest) if h != own]


def _check_rows(db: sqlite3.Connection, path: Path, manifest: dict[str, str]) -> None:
    """Refuse the first row a typed column of which does not parse; one query, one pass."""
    checks = list(_CHECKS)
    scenario_hash = manifest.get("scenario_hash")
    allowed = stored_hashes(manifest)
    if scenario_hash is not None:
        marks = ", ".join("?" * len(allowed))
        checks.append(
            ("scenario_hash", f"scenario_hash NOT IN ({marks})", f"{scenario_hash[:12]}...")
        )
    held = () if scenario_hash is None else tuple(allowed)
    where = " OR ".join(f"({condition})" for _, condition, _ in checks)
    found = db.execute(f"SELECT rowid FROM episodes WHERE {where} LIMIT 1", held).fetchone()
    if found is None:
        return
    cases = " ".join(f"WHEN {condition} THEN {i}" for i, (_, condition, _) in enumerate(checks))
    rowid, agent, n_objects, seed, bad = db.execute(
        f"SELECT rowid, agent, n_objects, seed, CASE {cases} END FROM episodes WHERE rowid = ?",
        (*held, *found),
    ).fetchone()
    column, _, expected = checks[bad]
    (value,) = db.execute(f"SELECT {column} FROM episodes WHERE rowid = ?", (rowid,)).fetchone()
    shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:37] + "..."
    if column == "scenario_hash" and scenario_hash is not None and isinstance(value, str):
        raise DamagedStore(
            f"{path}: damaged results store: row {rowid} (agent {agent!r}, N {n_objects}, "
            f"seed {seed}) holds results of scenario hash {value[:12]!r}, its manifest's is "
            f"{scenario_hash[:12]}"
        )
    raise DamagedStore(
        f"{path}: damaged results store: row {rowid} (agent {agent!r}, N {n_objects}, seed "
        f"{seed}): {column} holds {shown}, expected {expected}"
    )


def _inspect(folder: str | Path, *, rows: bool) -> dict[str, str] | None:
    """Open the store in ``folder``, check it and read its manifest, changing nothing.

    Returns None where there is no store, an empty dict for a database navsim has not set up
    yet. With ``rows``, every row is checked too (one pass over the table).
    """
    path = _store_file(folder)
    if path is None:
        return None
    try:
        # read-write, although it only reads: a read-only connection to a WAL store would leave
        # its -wal and -shm files behind, and a refusal must change nothing
        db = sqlite3.connect(path)
        try:
            manifest = _manifest(db, path)
            if manifest is None:
                return {}
            if rows:
                _check_rows(db, path, manifest)
            return manifest
        finally:
            db.close()
    except sqlite3.Error as exc:
        raise _sqlite_problem(path, exc) from None


def read_manifest(folder: str | Path) -> dict[str, str] | None:
    """The manifest of the store in ``folder``, read without changing anything.

    Returns None where there is no store, an empty dict for a database that holds no navsim
    tables yet. Its rows are not checked (``check_store`` does).

    Raises:
        StoreMismatch: the folder's ``results.sqlite`` is not a navsim results store.
        DamagedStore: it cannot be opened, or lacks a table or a column.
    """
    return _inspect(folder, rows=False)


def check_store(folder: str | Path) -> dict[str, str] | None:
    """Check every table, column and row of the store in ``folder``; returns its manifest.

    Reads only: a refused store is left byte for byte as it was. Returns None where there is
    no store, an empty dict for a database that holds no navsim tables yet.

    Raises:
        StoreMismatch: the folder's ``results.sqlite`` is not a navsim results store.
        DamagedStore: it cannot be opened, lacks a table or a column, or a row does not parse
            (text in a number or boolean column, NULL where a value is required, a row of
            another scenario than its manifest's).
    """
    return _inspect(folder, rows=True)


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
        DamagedStore: the store cannot be opened, or lacks a table, a column, or a row of it
            does not parse (``check_store``).
        VersionMismatch: its rows were written by another navsim version (and not
            ``recompute``).
    """
    folder = Path(folder)
    try:
        manifest = read_manifest(folder)
    except StoreMismatch as exc:
        raise type(exc)(f"{exc}: choose another --out") from None
    if manifest is None:
        return
    held = manifest.get("scenario_hash")
    if held is not None and held != scenario_hash:
        raise StoreMismatch(
            f"{folder}: holds results of scenario {manifest.get('scenario_name')!r} "
            f"(hash {held[:12]}); this scenario's parameters or agents differ (hash "
            f"{scenario_hash[:12]}): choose another --out"
        )
    try:  # then its rows, which not even ``recompute`` deletes unread
        check_store(folder)
    except StoreMismatch as exc:
        raise type(exc)(f"{exc}: choose another --out") from None
    version = code_version() if version is None else version
    written_by = manifest.get("code_version", UNKNOWN_VERSION)
    if held is not None and written_by != version and not recompute:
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
        DamagedStore: the store cannot be opened, or lacks a table, a column, or a row of it
            does not parse (``check_store``).
    """
    manifest = check_store(folder)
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
            ``recompute``) of another navsim version, or a file that is not a navsim store.
        DamagedStore: when its store cannot be opened, lacks a table or a column, or a row of
            it does not parse; opened read-only, a store is checked and never changed.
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
        if scenario_hash is None:
            if check_store(self.folder) is None:
                raise FileNotFoundError(f"{self.path}: no results store here")
            self._db = sqlite3.connect(self.path)  # read-write: see read_manifest
            if not self._db.execute(
                "SELECT 1 FROM sqlite_master WHERE name = 'episodes'"
            ).fetchone():
                self._db.close()
                raise StoreMismatch(f"{self.path}: not a navsim results store (it has no tables)")
            return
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
        elif extra and "variants" in extra:  # the union over runs (sweep.variants_manifest)
            self._set_manifest(variants=extra["variants"])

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
