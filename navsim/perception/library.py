"""The perception-model library: shipped models, user models, and models given by path.

A reference to a model is either a path (it ends in ``.toml`` or contains a path separator) or
a name. A name is looked up, in order, among

1. the shipped models, ``perception/NAME.toml`` of the package data ``navsim.scenarios`` (the
   repository's ``scenarios/perception``, installed with navsim);
2. the built-in models that need no file (``oracle``), for an install without the scenarios;
3. the user models: ``NAME.toml`` in each folder of the ``NAVSIM_MODELS`` environment variable
   (``os.pathsep``-separated), or in ``./models`` when it is unset.

Shipped names always mean the shipped numbers: a user file with a shipped name is shadowed
(``navsim perception list`` says so) and is still usable by its path.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from navsim.perception.files import ModelFile, label_kind, read_model_file
from navsim.perception.model import BUILTIN_MODELS, PerceptionModel

SHIPPED_DIR = Path(str(resources.files("navsim.scenarios"))) / "perception"
"""Where the shipped model files live: ``perception/`` of the package data ``navsim.scenarios``
(the repository's ``scenarios/perception``)."""

USER_MODELS_ENV = "NAVSIM_MODELS"
"""Environment variable naming the user-model folders (``os.pathsep``-separated)."""

DEFAULT_USER_DIR = Path("models")
"""User-model folder, relative to the working directory, when NAVSIM_MODELS is unset."""


class UnknownModelError(ValueError):
    """A model name found nowhere; ``known`` lists the names that are."""

    def __init__(self, ref: str, known: list[str]) -> None:
        self.ref = ref
        self.known = known
        super().__init__(
            f"unknown perception model {ref!r} (known: {', '.join(known)}; "
            "or give a path to a .toml model file)"
        )


@dataclass(frozen=True)
class Entry:
    """One model the library can serve by name.

    Attributes:
        name: the model's name (the file's stem).
        origin: "shipped", "builtin" or "user".
        path: its file, None for a built-in model.
        shadowed_by: for a user file whose name a shipped or built-in model already has, that
            model's origin; None otherwise.
    """

    name: str
    origin: str
    path: Path | None
    shadowed_by: str | None = None


def is_path(ref: str) -> bool:
    """Whether a model reference is a file path rather than a name."""
    return ref.endswith(".toml") or "/" in ref or os.sep in ref


def user_dirs(environ: Mapping[str, str] | None = None) -> tuple[Path, ...]:
    """The user-model folders: NAVSIM_MODELS's entries, or ``./models`` when it is unset."""
    environ = os.environ if environ is None else environ
    value = environ.get(USER_MODELS_ENV)
    if value is None:
        return (DEFAULT_USER_DIR,)
    return tuple(Path(part) for part in value.split(os.pathsep) if part)


def catalogue(environ: Mapping[str, str] | None = None) -> list[Entry]:
    """Every model available by name: shipped, then built-in, then user models (by name)."""
    entries: list[Entry] = []
    taken: dict[str, str] = {}
    for path in sorted(SHIPPED_DIR.glob("*.toml")):
        entries.append(Entry(path.stem, "shipped", path))
        taken[path.stem] = "shipped"
    for name in sorted(BUILTIN_MODELS):
        if name not in taken:
            entries.append(Entry(name, "builtin", None))
            taken[name] = "builtin"
    for folder in user_dirs(environ):
        for path in sorted(folder.glob("*.toml")) if folder.is_dir() else ():
            entries.append(Entry(path.stem, "user", path, shadowed_by=taken.get(path.stem)))
            taken.setdefault(path.stem, "user")
    return entries


def known_names(environ: Mapping[str, str] | None = None) -> list[str]:
    """The names a model reference may use, sorted."""
    return sorted({e.name for e in catalogue(environ) if e.shadowed_by is None})


def read(ref: str, environ: Mapping[str, str] | None = None) -> ModelFile:
    """The model file a reference points to, loaded and validated.

    Args:
        ref: a model name or a path to a ``.toml`` model file.
        environ: the environment to read NAVSIM_MODELS from (default ``os.environ``).

    Raises:
        UnknownModelError: for a name found nowhere.
        ModelFileError: for a file that is missing or does not validate.
    """
    if is_path(ref):
        return read_model_file(ref)
    for entry in catalogue(environ):
        if entry.name == ref and entry.shadowed_by is None:
            if entry.path is None:
                return builtin_model_file(ref)
            return read_model_file(entry.path)
    raise UnknownModelError(ref, known_names(environ))


def resolve_model(ref: str, environ: Mapping[str, str] | None = None) -> PerceptionModel:
    """The perception model a name or path refers to (see ``read``)."""
    return read(ref, environ).model


def builtin_model_file(name: str) -> ModelFile:
    """A built-in model presented like a loaded file (no path, no notes)."""
    model = BUILTIN_MODELS[name]()
    kind, _, text = model.provenance.partition(": ")
    return ModelFile(
        model=model,
        path=None,
        kind=label_kind(model.labels) or "custom",
        provenance={"kind": kind, "text": text},
        written_sums=np.ones(model.matrix.shape[0]),
    )
