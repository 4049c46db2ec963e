"""Output paths checked before any work starts: one line naming the flag, nothing written.

Every command that writes a file or a folder checks it here first, so that an episode or a
sweep never runs only to fail at the end on a missing folder, a wrong suffix, a file where a
folder belongs or a place it may not write. Writability is probed for real (a temporary entry
created and removed at once), which also holds for root and for read-only mounts.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from pathlib import Path


class OutputError(ValueError):
    """An output path that cannot be used; the message is one line, starting with the flag."""


def _probe(folder: Path, flag: str, path: str | Path) -> None:
    """Raise OutputError unless a new entry can be created in the existing ``folder``."""
    try:
        os.rmdir(tempfile.mkdtemp(dir=folder, prefix=".navsim-probe-"))
    except OSError as exc:
        raise OutputError(
            f"{flag}: {path}: cannot write in {folder} ({exc.strerror or exc})"
        ) from None


def check_output_file(flag: str, path: str | Path, suffixes: Sequence[str] = ()) -> Path:
    """Check a file the command will write, before it does any work.

    Args:
        flag: the option naming the file, e.g. ``--trace``.
        path: the file.
        suffixes: the accepted suffixes (lower case, with the dot); empty for any.

    Returns:
        The path.

    Raises:
        OutputError: a folder at ``path``, a suffix not in ``suffixes``, a parent folder that
            is missing, is a file or cannot be written in.
    """
    target = Path(path)
    if target.is_dir():
        raise OutputError(f"{flag}: {path} is a folder, expected a file")
    if suffixes and target.suffix.lower() not in suffixes:
        raise OutputError(f"{flag}: {path}: expected a file ending in {', '.join(suffixes)}")
    parent = target.parent
    if not parent.exists():
        raise OutputError(f"{flag}: {path}: folder {parent} does not exist")
    if not parent.is_dir():
        raise OutputError(f"{flag}: {path}: {parent} is a file, expected a folder")
    _probe(parent, flag, path)
    return target


def check_output_folder(flag: str, path: str | Path) -> Path:
    """Check a folder the command will create or write into, before it does any work.

    Args:
        flag: the option naming the folder, e.g. ``--out``.
        path: the folder; it and any missing parents are created later, by the command.

    Returns:
        The path.

    Raises:
        OutputError: a file at ``path`` or at one of its parents, or a nearest existing folder
            that cannot be written in.
    """
    target = Path(path)
    existing = target
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if existing == target and not target.is_dir():
        raise OutputError(f"{flag}: {path} is a file, expected a folder")
    if not existing.is_dir():
        raise OutputError(f"{flag}: {path}: {existing} is a file, expected a folder")
    _probe(existing, flag, path)
    return target
