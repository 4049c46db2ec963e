"""Perception models as TOML files: strict loading, one-line validation messages, writing.

One model per file. The format (every key at the top level or in the named table, no others)::

    name = "yolov8-aot-m1"              # equals the file's stem (and names an agent using it)
    description = "one line"
    labels = ["id", "ood", "bg"]        # three-way, or ["object", "none"] (two-class)
    sample = "fixed"                    # optional: "fixed" (default) or "dirichlet" (needs counts)
    prior = 1.0                         # optional, dirichlet only: concentration added per count

    [provenance]                        # kind = published | assumption | detections |
                                        #        definition | derived
    kind = "published"
    citation = "..."; table = "tab:conffull"; cell = "..."

    [rows]                              # P[true class, label], one list per true class,
    id = [0.323, 0.670, 0.007]          # columns in `labels` order; each row sums to 1
    ood = [0.104, 0.875, 0.020]         # (rounded tables within 0.005 are renormalized)
    bg = [0.000, 0.730, 0.270]

    [counts]                            # instead of, or as well as, [rows]: raw detection
    id = [...]                          # counts; then the matrix is counts / row total

    [interval95]                        # optional: per row, one [low, high] per label
    id = [[0.31, 0.34], ...]

    [clearance_m]                       # the policy: metres from the surface, or "traversable"
    id = 3.0
    ood = 12.0
    bg = "traversable"

Every problem found is reported as one line ``FILE: FIELD: what is wrong, expected what``; a
file with any problem raises ``ModelFileError`` carrying all of them.
"""

from __future__ import annotations

import math
import os
import tempfile
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from importlib import resources
from pathlib import Path

import numpy as np

from navsim import schema
from navsim.config import NAME_PATTERN, TRUE_CLASSES
from navsim.perception.model import (
    DEFAULT_DIRICHLET_PRIOR,
    SAMPLING_RULES,
    THREE_WAY_LABELS,
    TWO_CLASS_LABELS,
    PerceptionModel,
    bin_edges_problem,
)

MODEL_SCHEMA_FILE = Path(str(resources.files("navsim.scenarios"))) / "schemas" / "model.schema.json"
"""The shipped JSON Schema of model files (``model_schema()`` as text; ``navsim schema model``)."""

SCHEMA_DIRECTIVE = "#:schema "
"""How a TOML file names its JSON Schema for Taplo / Even Better TOML: a first-line comment."""

RENORMALIZE_TOLERANCE = 0.005
"""A probability row summing to 1 within this is rounding (published tables): renormalized."""

EXACT_SUM_TOLERANCE = 1e-9
"""Row sums closer to 1 than this are taken as exact (no renormalization note)."""

MAX_CLEARANCE_M = 10_000.0
"""Largest clearance a model file may give (an assumption, not a published number): ten
kilometres is far beyond any standoff policy (the paper's largest is 12 m), and keeping every
clearance this small keeps the squared distances the planner compares finite."""

MAX_COUNT = 2**53
"""Largest detection count: the whole numbers a double holds exactly (larger ones overflow)."""

TRAVERSABLE = "traversable"
"""The clearance value of a label the planner ignores (flies through)."""

LABEL_SETS: dict[str, tuple[str, ...]] = {
    "three-way": THREE_WAY_LABELS,
    "two-class": TWO_CLASS_LABELS,
}
"""The label sets a model may use (docs/design.md, section 5), by kind."""

TOP_LEVEL_KEYS: tuple[str, ...] = (
    "name",
    "description",
    "labels",
    "sample",
    "prior",
    "provenance",
    "rows",
    "counts",
    "interval95",
    "clearance_m",
    "detection",
    "rows_by_range",
    "counts_by_range",
)

PROVENANCE_KEYS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "published": (("citation", "table", "cell"), ("note",)),
    "assumption": (("reasoning",), ("note",)),
    "detections": (("source", "rows_used", "rule"), ("sha256", "bootstrap", "note")),
    "definition": (("text",), ("note",)),
    "derived": (("source_model", "rule"), ("source_sha256", "source_provenance", "note")),
}
"""Per provenance kind: (required keys, optional keys) besides ``kind``."""


INTERVAL_SLACK = 1e-9
"""How far outside its interval a probability may lie and still count as inside (rounding)."""


def _outside_intervals(matrix: np.ndarray, intervals: np.ndarray, labels: list[str]) -> str:
    """The cells whose probability lies outside its [low, high] (``true->label p [lo, hi]``).

    A note, not an error: a percentile bootstrap of a rule refitted in each resample (the
    novelty-recall operating point) need not bracket the point estimate, so such a file is
    valid; one typed by hand that excludes its own numbers is more likely a typo.
    """
    cells = []
    for i, true_class in enumerate(TRUE_CLASSES):
        for j, label in enumerate(labels):
            low, high = intervals[i, j]
            p = matrix[i, j]
            if p < low - INTERVAL_SLACK or p > high + INTERVAL_SLACK:
                cells.append(f"{true_class}->{label} {p:.3g} outside [{low:g}, {high:g}]")
    return ", ".join(cells)


class ModelFileError(ValueError):
    """A perception-model file that cannot be used; ``messages`` holds one line per problem."""

    def __init__(self, messages: Sequence[str]) -> None:
        self.messages = tuple(messages)
        super().__init__("\n".join(self.messages))


@dataclass(frozen=True)
class ModelFile:
    """A loaded, validated perception model and what its file says beyond the matrix.

    Attributes:
        model: the model agents fly with (rows renormalized, counts normalized).
        path: the file it came from; None for a built-in model without a file.
        kind: "three-way" or "two-class".
        provenance: the [provenance] table as written.
        written_sums: (3,) row sums as written in [rows], or the row totals of [counts].
        intervals: (3, L, 2) 95% intervals per entry, or None.
        notes: one-line remarks worth telling once (e.g. that rows were renormalized).
        detection_intervals: (3, K, 2) 95% intervals of the detection probabilities, or None.
        range_intervals: (K, 3, L, 2) 95% intervals of the range-binned rows, or None.
    """

    model: PerceptionModel
    path: Path | None
    kind: str
    provenance: dict
    written_sums: np.ndarray
    intervals: np.ndarray | None = None
    notes: tuple[str, ...] = field(default=())
    detection_intervals: np.ndarray | None = None
    range_intervals: np.ndarray | None = None


def label_kind(labels: Sequence[str]) -> str | None:
    """The kind ("three-way" / "two-class") of a label set in any order, or None."""
    for kind, label_set in LABEL_SETS.items():
        if len(labels) == len(label_set) and set(labels) == set(label_set):
            return kind
    return None


def format_provenance(provenance: Mapping) -> str:
    """The one-string provenance a ``PerceptionModel`` carries, from a [provenance] table."""
    kind = provenance.get("kind", "")

    def squash(text: object) -> str:
        return " ".join(str(text).split())

    if kind == "published":
        text = f"{squash(provenance['citation'])}, {provenance['table']}: {provenance['cell']}"
    elif kind == "assumption":
        text = f"assumption: {squash(provenance['reasoning'])}"
    elif kind == "detections":
        text = (
            f"detections: {provenance['source']} ({provenance['rows_used']} rows), "
            f"rule: {squash(provenance['rule'])}"
        )
    elif kind == "derived":
        text = f"derived from {provenance['source_model']}: {squash(provenance['rule'])}"
        if "source_provenance" in provenance:
            text += f"; source: {squash(provenance['source_provenance'])}"
    else:
        text = f"{kind}: {squash(provenance.get('text', ''))}"
    if "note" in provenance:
        text += f" ({squash(provenance['note'])})"
    return text


def read_model_file(path: str | Path) -> ModelFile:
    """Load and validate one perception-model file.

    Raises:
        ModelFileError: listing every problem, one line each, naming the file and the field.
    """
    label = str(path)
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise ModelFileError([f"{label}: file: cannot read ({exc.strerror or exc})"]) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ModelFileError(
            [f"{label}: file: not UTF-8 text (byte {exc.start}), expected a TOML file"]
        ) from None
    return parse_model_text(text, path=Path(path), label=label)


def load_model(path: str | Path) -> PerceptionModel:
    """The perception model of one file (see ``read_model_file``)."""
    return read_model_file(path).model


def parse_model_text(text: str, *, path: Path, label: str | None = None) -> ModelFile:
    """Validate the TOML ``text`` of the model file at ``path`` (its stem is the model's name).

    Args:
        text: the file's contents.
        path: where the file is (or will be); its stem must equal ``name``.
        label: how messages name the file (default ``str(path)``).

    Raises:
        ModelFileError: listing every problem found.
    """
    label = str(path) if label is None else label
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ModelFileError([f"{label}: TOML syntax: {exc}, expected a valid TOML file"]) from None
    if not data:
        raise ModelFileError(
            [
                f"{label}: file: empty, expected a perception model (name, description, labels, "
                "provenance, rows or counts, clearance_m)"
            ]
        )
    return _Validator(label, path).validate(data)


def parse_detection_table(
    table: object, *, label: str, prefix: str = ""
) -> tuple[np.ndarray, tuple[float, ...] | None]:
    """Validate a [detection] table found outside a model file (a scenario's agent entry).

    Args:
        table: the parsed table, as in a model file's [detection].
        label: how messages name the file.
        prefix: prepended to the field names, e.g. ``"agents.m0."``.

    Returns:
        (3, K) detection probabilities and the bin edges (None: K = 1).

    Raises:
        ModelFileError: one line per problem, ``LABEL: PREFIXdetection.FIELD: ...``.
    """
    problems = schema_problems(
        {"detection": table}, {"properties": {"detection": detection_schema()}}
    )
    if problems:
        raise ModelFileError([f"{label}: {prefix}{line}" for line in problems])
    validator = _Validator(label, Path(label), prefix)
    detection, edges, _ = validator._detection({"detection": table})
    if validator.errors:
        raise ModelFileError(validator.errors)
    return detection, edges


PROBABILITY_WORDS = "a probability in [0, 1]"
PAIR_WORDS = "[low, high] with 0 <= low <= high <= 1"
EDGES_WORDS = "range-bin edges in metres from 0 up, e.g. [0, 10, 20, 30]"
CLEARANCE_WORDS = f'a clearance in metres in [0, {MAX_CLEARANCE_M:g}] or "{TRAVERSABLE}"'
ROW_TABLES = ("rows", "counts", "interval95")
BINNED_TABLES = ("rows_by_range", "counts_by_range")


def _probability(description: str = PROBABILITY_WORDS, *, slack: float = 0.0) -> dict:
    """A probability; ``slack`` above 1 for the rounding of published tables."""
    return {"type": "number", "minimum": 0, "maximum": 1 + slack, "description": description}


def _pair() -> dict:
    return {
        "type": "array",
        "items": _probability(PAIR_WORDS),
        "minItems": 2,
        "maxItems": 2,
        "description": PAIR_WORDS,
    }


def _list(items: dict, description: str, length: int | None = None) -> dict:
    node = {"type": "array", "items": items, "description": description}
    if length is not None:
        node.update(minItems=length, maxItems=length)
    return node


def _per_class(node: dict, description: str) -> dict:
    """A table with one ``node`` per true class (id, ood, bg), each required."""
    return schema.table({c: node for c in TRUE_CLASSES}, description, required=TRUE_CLASSES)


def _edges() -> dict:
    return _list({"type": "number", "minimum": 0, "maximum": schema.FLOAT_MAX}, EDGES_WORDS)


def _rows_of(labels: tuple[str, ...], *, counts: bool) -> dict:
    """One row of ``labels``: probabilities, or raw counts with at least one above 0."""
    names = ", ".join(labels)
    if counts:
        entry = {
            "type": "number",
            "minimum": 0,
            "maximum": MAX_COUNT,
            "multipleOf": 1,
            "description": "a whole number of detections in [0, 2**53]",
        }
        row = _list(entry, f"one raw count per label ({names}), at least one above 0", len(labels))
        row["contains"] = {"exclusiveMinimum": 0}
        return row
    entry = _probability(slack=RENORMALIZE_TOLERANCE)
    return _list(entry, f"one probability per label ({names}), summing to 1", len(labels))


def _kind_properties(labels: tuple[str, ...]) -> dict:
    """The tables whose shape follows the label set: rows, counts, intervals, clearances."""
    rows, counts = _rows_of(labels, counts=False), _rows_of(labels, counts=True)
    pairs = _list(_pair(), f"one [low, high] per label ({', '.join(labels)})", len(labels))
    clearance = {
        "if": {"type": "string"},
        "then": {"const": TRAVERSABLE, "description": CLEARANCE_WORDS},
        "else": {
            "type": "number",
            "minimum": 0,
            "maximum": MAX_CLEARANCE_M,
            "description": CLEARANCE_WORDS,
        },
        "description": CLEARANCE_WORDS,
    }
    per_bin = "one row per range bin (the nearest first)"

    def binned(row: dict, what: str, *, intervals: bool) -> dict:
        properties = {"range_bins_m": _edges(), **{c: _list(row, per_bin) for c in TRUE_CLASSES}}
        if intervals:
            properties["interval95"] = _per_class(
                _list(pairs, "one list of [low, high] per label for each range bin"),
                "per true class, one list of [low, high] pairs per range bin",
            )
        return schema.table(
            properties,
            f"a table with range_bins_m and, per true class, one row of {what} per range bin",
            required=("range_bins_m", *TRUE_CLASSES),
        )

    return {
        "rows": _per_class(rows, "P[true class, label]: one row of probabilities per true class"),
        "counts": _per_class(counts, "raw detection counts: one row per true class"),
        "interval95": _per_class(pairs, "per true class, one [low, high] per label"),
        "clearance_m": schema.table(
            {label: clearance for label in labels},
            f"a table with, per label ({', '.join(labels)}), {CLEARANCE_WORDS}",
            required=labels,
        ),
        "rows_by_range": binned(rows, "probabilities", intervals=True),
        "counts_by_range": binned(counts, "raw counts", intervals=False),
    }


def detection_schema() -> dict:
    """The schema of a [detection] table (a model file's, or a scenario agent's)."""
    one = "a probability in [0, 1] (a list of them, one per bin, with range_bins_m)"
    binned = _per_class(
        _list(_probability(), "one probability in [0, 1] per range bin"),
        "per true class, one probability per range bin",
    )
    binned["properties"]["interval95"] = _per_class(
        _list(_pair(), "one [low, high] per range bin"),
        "per true class, one [low, high] per range bin",
    )
    single = _per_class(_probability(one), "per true class, the probability of being detected")
    single["properties"]["interval95"] = _per_class(_pair(), "per true class, one [low, high]")
    described = (
        "a table with, per true class, the probability of being detected (one per range bin "
        "with range_bins_m)"
    )
    properties = {"range_bins_m": _edges(), **{c: {"description": one} for c in TRUE_CLASSES}}
    properties["interval95"] = {"description": "per true class, the 95% interval"}
    node = schema.table(properties, described, required=TRUE_CLASSES)
    node["if"] = {"required": ["range_bins_m"]}
    node["then"] = {"properties": binned["properties"]}
    node["else"] = {"properties": single["properties"]}
    return node


@cache
def model_schema() -> dict:
    """The JSON Schema (draft 7) of a perception-model file.

    It states every key, type and range, the label sets and the shapes that follow them, and
    which tables go together (counts for ``sample = "dirichlet"``, no prior without it). The
    rest is ``parse_model_text``'s code: the name equals the file's stem, rows sum to 1, rows
    and counts agree, intervals are ordered, range-bin edges increase from 0 and each row list
    has one row per bin.
    """
    sets = "the three-way labels [id, ood, bg] or the two-class labels [object, none] (any order)"
    label_sets = [
        {"items": {"enum": list(labels)}, "minItems": len(labels), "maxItems": len(labels)}
        for labels in LABEL_SETS.values()
    ]
    provenance_keys = sorted({k for req, opt in PROVENANCE_KEYS.values() for k in req + opt})
    provenance = schema.table(
        {
            "kind": {
                "enum": list(PROVENANCE_KEYS),
                "description": "one of " + ", ".join(f'"{kind}"' for kind in PROVENANCE_KEYS),
            },
            **{key: {"description": "see kind"} for key in provenance_keys},
        },
        "a [provenance] table with kind = " + " | ".join(f'"{k}"' for k in PROVENANCE_KEYS),
        required=["kind"],
        closed=False,
    )
    provenance["allOf"] = [
        {
            "if": {"properties": {"kind": {"const": kind}}, "required": ["kind"]},
            "then": schema.table(
                {
                    "kind": {"const": kind},
                    **{
                        key: (
                            {"type": "integer", "minimum": 0, "description": "an integer >= 0"}
                            if key == "rows_used"
                            else schema.string("a non-empty string")
                        )
                        for key in required + optional
                    },
                },
                f"a [provenance] table of kind {kind!r}",
                required=required,
            ),
        }
        for kind, (required, optional) in PROVENANCE_KEYS.items()
    ]
    three, two = _kind_properties(THREE_WAY_LABELS), _kind_properties(TWO_CLASS_LABELS)
    properties = {
        "name": schema.string(
            "the file's stem: letters, digits, '.', '_' or '-'", pattern=f"^{NAME_PATTERN.pattern}$"
        ),
        "description": schema.string("a non-empty string"),
        "labels": {
            "type": "array",
            "uniqueItems": True,
            "anyOf": label_sets,
            "description": sets,
        },
        "sample": {
            "enum": list(SAMPLING_RULES),
            "default": "fixed",
            "description": "one of " + ", ".join(SAMPLING_RULES),
        },
        "prior": {
            "type": "number",
            "exclusiveMinimum": 0,
            "maximum": schema.FLOAT_MAX,
            "default": DEFAULT_DIRICHLET_PRIOR,
            "description": "a Dirichlet concentration > 0 added to every count",
        },
        "provenance": provenance,
        **{key: {"description": node["description"]} for key, node in three.items()},
        "detection": detection_schema(),
    }
    node = schema.table(
        properties,
        "a navsim perception model",
        required=["name", "description", "labels", "provenance", "clearance_m"],
    )
    two_class = {"properties": {"labels": {"contains": {"const": "object"}}}}
    fixed_only = '"fixed"'
    node["allOf"] = [
        {"if": two_class, "then": {"properties": two}, "else": {"properties": three}},
        {"if": {"not": {"required": ["counts"]}}, "then": {"required": ["rows"]}},
        {
            "if": {"not": {"required": ["counts"]}},
            "then": {
                "properties": {
                    "sample": {
                        "const": "fixed",
                        "description": f'{fixed_only}: sample = "dirichlet" needs raw counts '
                        "in a [counts] table",
                    }
                }
            },
        },
        {
            "if": {"anyOf": [{"required": ["rows_by_range"]}, {"required": ["counts_by_range"]}]},
            "then": {
                "properties": {
                    "sample": {
                        "const": "fixed",
                        "description": f"{fixed_only}: range-binned rows are not sampled",
                    }
                }
            },
        },
        {
            "if": {
                "not": {"properties": {"sample": {"const": "dirichlet"}}, "required": ["sample"]}
            },
            "then": {
                "properties": {
                    "prior": {"not": {}, "description": 'no prior without sample = "dirichlet"'}
                }
            },
        },
    ]
    return {"$schema": schema.DRAFT, "title": "navsim perception model", **node}


def _columns(labels: tuple[str, ...] | None):
    """Names for the list indices of a model file's fields: label names where a row is."""

    def columns(path: list) -> tuple[str, ...] | None:
        if not path or labels is None:
            return None
        top = path[0]
        if top in ROW_TABLES and len(path) == 2:
            return labels
        if top in BINNED_TABLES and len(path) == 3:
            return labels
        if top == "rows_by_range" and len(path) == 4 and path[1] == "interval95":
            return labels
        return None

    return columns


def schema_problems(
    data: dict, node: dict, *, prefix: str = "", labels: tuple[str, ...] | None = None
) -> list[str]:
    """``FIELD: problem`` lines for what ``data`` breaks in the schema ``node``.

    ``labels`` name the columns of confusion-matrix rows (``rows.ood[ood]``).
    """
    return [
        f"{prefix}{field}: {problem}"
        for field, problem in schema.problems(data, node, columns=_columns(labels))
    ]


class _Validator:
    """The rules beyond the schema, on a file the schema passed; one message per problem."""

    def __init__(self, label: str, path: Path, prefix: str = "") -> None:
        self.label = label
        self.path = path
        self.prefix = prefix
        self.errors: list[str] = []

    def fail(self, field_name: str, message: str) -> None:
        self.errors.append(f"{self.label}: {self.prefix}{field_name}: {message}")

    def validate(self, data: dict) -> ModelFile:
        labels = data.get("labels")
        labels = tuple(labels) if isinstance(labels, list) and label_kind(labels) else None
        problems = schema_problems(data, model_schema(), labels=labels)
        if problems:
            raise ModelFileError([f"{self.label}: {line}" for line in problems])
        name = data["name"]
        if name != self.path.stem:
            self.fail(
                "name",
                f"{name!r} differs from the file name {self.path.name!r}, expected the name "
                f"to equal the file's stem ({self.path.stem!r})",
            )
        sample = data.get("sample", "fixed")
        prior = float(data.get("prior", DEFAULT_DIRICHLET_PRIOR))
        provenance = dict(data["provenance"])
        rows = self._matrix(data.get("rows"))
        counts = self._matrix(data.get("counts"))
        intervals = self._intervals(data.get("interval95"), "interval95", labels)
        detection, detection_bins, detection_intervals = self._detection(data)
        row_edges, row_values, range_intervals = self._binned_table(data, "rows_by_range", labels)
        count_edges, count_values, _ = self._binned_table(data, "counts_by_range", labels)
        range_matrices, range_bins, range_note = self._range_matrices(
            (row_edges, row_values), (count_edges, count_values), labels
        )
        clearance = {
            label: None if value == TRAVERSABLE else float(value)
            for label, value in data["clearance_m"].items()
        }

        matrix, written_sums, notes = None, None, []
        if counts is not None:
            totals = counts.sum(axis=1)
            matrix, written_sums = counts / totals[:, None], totals
            if rows is not None:
                self._rows_agree_with_counts(rows, matrix, labels)
        else:
            matrix, written_sums, note = self._normalized_rows(rows)
            if note:
                notes.append(note)

        if range_note:
            notes.append(range_note)
        if matrix is not None and intervals is not None:
            outside = _outside_intervals(matrix, intervals, labels)
            if outside:
                notes.append(f"interval95 excludes the probability it is given for: {outside}")
        if self.errors:
            raise ModelFileError(self.errors)
        model = PerceptionModel(
            name=name,
            labels=labels,
            matrix=matrix,
            clearance_m=tuple(clearance[label] for label in labels),
            description=data["description"],
            provenance=format_provenance(provenance),
            counts=counts,
            sample=sample,
            prior=prior,
            detection=detection,
            detection_bins_m=detection_bins,
            range_matrices=range_matrices,
            range_bins_m=range_bins,
            range_counts=count_values,
        )
        return ModelFile(
            model=model,
            path=self.path,
            kind=label_kind(labels),
            provenance=provenance,
            written_sums=written_sums,
            intervals=intervals,
            notes=tuple(notes),
            detection_intervals=detection_intervals,
            range_intervals=range_intervals,
        )

    @staticmethod
    def _matrix(table: dict | None) -> np.ndarray | None:
        """(3, L) of a [rows] or [counts] table, in true-class order."""
        if table is None:
            return None
        return np.array([table[c] for c in TRUE_CLASSES], dtype=float)

    def _pairs_ordered(self, field_name: str, pairs: np.ndarray, names) -> bool:
        """Whether each [low, high] of ``pairs`` (..., 2) has low <= high; one message per other."""
        if pairs.ndim == 1:
            if pairs[0] > pairs[1]:
                self.fail(field_name, f"{[float(x) for x in pairs]!r}, expected {PAIR_WORDS}")
                return False
            return True
        ok = True
        for index in zip(*np.nonzero(pairs[..., 0] > pairs[..., 1]), strict=True):
            where = "".join(f"[{name(i)}]" for name, i in zip(names, index, strict=True))
            shown = [float(x) for x in pairs[index]]
            self.fail(f"{field_name}{where}", f"{shown!r}, expected {PAIR_WORDS}")
            ok = False
        return ok

    def _intervals(
        self, table: dict | None, key: str, labels: tuple[str, ...]
    ) -> np.ndarray | None:
        if table is None:
            return None
        out = np.array([table[c] for c in TRUE_CLASSES], dtype=float)
        ok = True
        for i, true_class in enumerate(TRUE_CLASSES):
            ok &= self._pairs_ordered(f"{key}.{true_class}", out[i], [labels.__getitem__])
        return out if ok else None

    def _normalized_rows(self, rows: np.ndarray) -> tuple[np.ndarray | None, np.ndarray, str]:
        sums = rows.sum(axis=1)
        bad = False
        for true_class, total in zip(TRUE_CLASSES, sums, strict=True):
            if abs(total - 1.0) > RENORMALIZE_TOLERANCE + EXACT_SUM_TOLERANCE:
                self.fail(
                    f"rows.{true_class}",
                    f"row sums to {total:.6g}, expected 1 (within {RENORMALIZE_TOLERANCE}) "
                    "or raw counts in a [counts] table",
                )
                bad = True
        if bad:
            return None, sums, ""
        off = [
            f"{true_class} summed to {total:.6g}"
            for true_class, total in zip(TRUE_CLASSES, sums, strict=True)
            if abs(total - 1.0) > EXACT_SUM_TOLERANCE
        ]
        note = ""
        if off:
            note = f"rows renormalized to sum to 1 ({', '.join(off)} as written)"
        return rows / sums[:, None], sums, note

    def _rows_agree_with_counts(
        self, rows: np.ndarray, matrix: np.ndarray, labels: tuple[str, ...]
    ) -> None:
        for i, true_class in enumerate(TRUE_CLASSES):
            for j, label in enumerate(labels):
                if abs(rows[i, j] - matrix[i, j]) > RENORMALIZE_TOLERANCE + EXACT_SUM_TOLERANCE:
                    self.fail(
                        f"rows.{true_class}[{label}]",
                        f"{rows[i, j]:.6g} disagrees with counts ({matrix[i, j]:.6g}), expected "
                        f"counts / row total within {RENORMALIZE_TOLERANCE}",
                    )

    def _edges(self, table: dict, key: str) -> tuple[float, ...] | None:
        """The ``range_bins_m`` of table ``key``, or None (absent, or a problem reported)."""
        if "range_bins_m" not in table:
            return None
        edges = table["range_bins_m"]
        problem = bin_edges_problem(edges)
        if problem is not None:
            self.fail(f"{key}.range_bins_m", f"{edges!r}: {problem}")
            return None
        return tuple(float(e) for e in edges)

    def _bin_count(self, field_name: str, values: list, n_bins: int | None, what: str) -> bool:
        if n_bins is None or len(values) == n_bins:
            return n_bins is not None
        self.fail(
            field_name,
            f"{len(values)} {what}, expected {n_bins} (one per range bin of range_bins_m)",
        )
        return False

    def _detection(
        self, data: dict
    ) -> tuple[np.ndarray | None, tuple[float, ...] | None, np.ndarray | None]:
        """[detection]: (3, K) P(detected), the bin edges (None: K = 1), (3, K, 2) intervals."""
        table = data.get("detection")
        if table is None:
            return None, None, None
        binned = "range_bins_m" in table
        edges = self._edges(table, "detection")
        n_bins = (None if edges is None else len(edges) - 1) if binned else 1
        ok = n_bins is not None
        for c in TRUE_CLASSES:
            if binned:
                ok &= self._bin_count(f"detection.{c}", table[c], n_bins, "entries")
        intervals = None
        if "interval95" in table:
            given = table["interval95"]
            for c in TRUE_CLASSES:
                if binned:
                    ok &= self._bin_count(f"detection.interval95.{c}", given[c], n_bins, "pairs")
            if ok:
                intervals = np.array(
                    [given[c] if binned else [given[c]] for c in TRUE_CLASSES], dtype=float
                )
                for i, c in enumerate(TRUE_CLASSES):
                    names = [str] if binned else []
                    pairs = intervals[i] if binned else intervals[i, 0]
                    ok &= self._pairs_ordered(f"detection.interval95.{c}", pairs, names)
        if not ok:
            return None, edges, None
        out = np.array([table[c] if binned else [table[c]] for c in TRUE_CLASSES], dtype=float)
        return out, edges, intervals

    def _binned_table(
        self, data: dict, key: str, labels: tuple[str, ...]
    ) -> tuple[tuple[float, ...] | None, np.ndarray | None, np.ndarray | None]:
        """[rows_by_range] / [counts_by_range]: edges, (K, 3, L) values, (K, 3, L, 2) intervals.

        Per true class, one row per range bin (bin 0 the nearest), each as in [rows]/[counts].
        """
        table = data.get(key)
        if table is None:
            return None, None, None
        edges = self._edges(table, key)
        n_bins = None if edges is None else len(edges) - 1
        ok = n_bins is not None
        for c in TRUE_CLASSES:
            ok &= self._bin_count(f"{key}.{c}", table[c], n_bins, "rows")
        intervals = None
        if "interval95" in table and ok:
            given = table["interval95"]
            for c in TRUE_CLASSES:
                ok &= self._bin_count(f"{key}.interval95.{c}", given[c], n_bins, "lists")
            if ok:
                intervals = np.array([given[c] for c in TRUE_CLASSES], dtype=float)
                for i, c in enumerate(TRUE_CLASSES):
                    names = [str, labels.__getitem__]
                    ok &= self._pairs_ordered(f"{key}.interval95.{c}", intervals[i], names)
                intervals = np.moveaxis(intervals, 0, 1)  # (K, 3, L, 2)
        if not ok:
            return edges, None, None
        values = np.array([table[c] for c in TRUE_CLASSES], dtype=float)
        return edges, np.moveaxis(values, 0, 1), intervals

    def _range_matrices(
        self,
        rows: tuple[tuple[float, ...] | None, np.ndarray | None],
        counts: tuple[tuple[float, ...] | None, np.ndarray | None],
        labels: tuple[str, ...] | None,
    ) -> tuple[np.ndarray | None, tuple[float, ...] | None, str]:
        """The (K, 3, L) matrices of [counts_by_range] or [rows_by_range], their edges, a note."""
        (row_edges, row_values), (count_edges, count_values) = rows, counts
        if count_values is not None:
            totals = count_values.sum(axis=2)
            bad = False
            for k, i in zip(*np.nonzero(totals <= 0), strict=True):
                self.fail(
                    f"counts_by_range.{TRUE_CLASSES[i]}[{k}]",
                    "row total is 0, expected at least one detection per true class and bin",
                )
                bad = True
            if bad:
                return None, count_edges, ""
            matrices = count_values / totals[:, :, None]
            if row_values is not None and row_edges is not None:
                if row_edges != count_edges:
                    self.fail(
                        "rows_by_range.range_bins_m",
                        f"{list(row_edges)} differs from counts_by_range.range_bins_m "
                        f"{list(count_edges)}, expected the same edges",
                    )
                    return None, count_edges, ""
                for k, i, j in zip(
                    *np.nonzero(
                        np.abs(row_values - matrices) > RENORMALIZE_TOLERANCE + EXACT_SUM_TOLERANCE
                    ),
                    strict=True,
                ):
                    self.fail(
                        f"rows_by_range.{TRUE_CLASSES[i]}[{k}][{labels[j]}]",
                        f"{row_values[k, i, j]:.6g} disagrees with counts_by_range "
                        f"({matrices[k, i, j]:.6g}), expected counts / row total within "
                        f"{RENORMALIZE_TOLERANCE}",
                    )
            return matrices, count_edges, ""
        if row_values is None:
            return None, row_edges, ""
        sums = row_values.sum(axis=2)
        off = np.abs(sums - 1.0)
        bad = False
        far = off > RENORMALIZE_TOLERANCE + EXACT_SUM_TOLERANCE
        for k, i in zip(*np.nonzero(far), strict=True):
            self.fail(
                f"rows_by_range.{TRUE_CLASSES[i]}[{k}]",
                f"row sums to {sums[k, i]:.6g}, expected 1 (within {RENORMALIZE_TOLERANCE}) "
                "or raw counts in a [counts_by_range] table",
            )
            bad = True
        if bad:
            return None, row_edges, ""
        note = ""
        if np.any(off > EXACT_SUM_TOLERANCE):
            note = "rows_by_range renormalized to sum to 1 (rounded as written)"
        return row_values / sums[:, :, None], row_edges, note


def _toml_string(text: str) -> str:
    """A TOML basic string (quoted, escaped)."""
    escapes = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f"}
    escapes["\r"] = "\\r"
    out = []
    for char in text:
        if char in escapes:
            out.append(escapes[char])
        elif ord(char) < 0x20 or ord(char) == 0x7F:
            out.append(f"\\u{ord(char):04x}")
        else:
            out.append(char)
    return '"' + "".join(out) + '"'


def _toml_value(value: object) -> str:
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        if not math.isfinite(value):
            raise ValueError(f"cannot write {value} to a model file")
        return repr(float(value))
    if isinstance(value, list | tuple | np.ndarray):
        return "[" + ", ".join(_toml_value(x) for x in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} to a model file")


def format_model_file(
    model: PerceptionModel,
    *,
    provenance: Mapping[str, str | int],
    intervals: np.ndarray | None = None,
    detection_intervals: np.ndarray | None = None,
    range_intervals: np.ndarray | None = None,
    header: Sequence[str] = (),
    digits: int = 6,
) -> str:
    """The TOML text of a model file.

    A model with counts is written as [counts] (authoritative) plus [rows] rounded to ``digits``
    decimals for the reader; one without as [rows] at full precision. Range-binned matrices
    follow the same rule ([counts_by_range] plus a rounded [rows_by_range], or
    [rows_by_range] alone), and detection probabilities go to [detection].

    Args:
        model: the model to write; its name should equal the target file's stem.
        provenance: the [provenance] table (``kind`` first).
        intervals: optional (3, L, 2) 95% intervals per entry.
        detection_intervals: optional (3, K, 2) 95% intervals of the detection probabilities.
        range_intervals: optional (K, 3, L, 2) 95% intervals of the range-binned rows.
        header: comment lines for the top of the file (without ``#``).
        digits: decimals of the [rows] echo of counts and of the intervals.
    """
    lines = [f"# {line}".rstrip() for line in header]
    if lines:
        lines.append("")
    lines += [
        f"name = {_toml_string(model.name)}",
        f"description = {_toml_string(model.description)}",
        f"labels = {_toml_value(list(model.labels))}",
    ]
    if model.sample != "fixed":
        lines += [f"sample = {_toml_string(model.sample)}", f"prior = {model.prior!r}"]
    lines += ["", "[provenance]"]
    lines += [f"{key} = {_toml_value(value)}" for key, value in provenance.items()]
    if model.counts is not None:
        lines += ["", "[counts]"]
        lines += [
            f"{c} = {_toml_value([int(x) for x in row])}"
            for c, row in zip(TRUE_CLASSES, model.counts, strict=True)
        ]
        lines += ["", f"[rows]  # counts / row total, rounded to {digits} decimals"]
        matrix = np.round(model.matrix, digits)
    else:
        lines += ["", "[rows]"]
        matrix = model.matrix
    lines += [
        f"{c} = {_toml_value(list(row))}" for c, row in zip(TRUE_CLASSES, matrix, strict=True)
    ]
    if intervals is not None:
        lines += ["", "[interval95]"]
        for c, row in zip(TRUE_CLASSES, np.round(intervals, digits), strict=True):
            lines.append(f"{c} = {_toml_value([list(pair) for pair in row])}")
    lines += ["", "[clearance_m]"]
    for label, clearance in zip(model.labels, model.clearance_m, strict=True):
        value = TRAVERSABLE if clearance is None else float(clearance)
        lines.append(f"{label} = {_toml_value(value)}")
    lines += _detection_lines(model, detection_intervals, digits)
    lines += _range_lines(model, range_intervals, digits)
    return "\n".join(lines) + "\n"


def _detection_lines(
    model: PerceptionModel, intervals: np.ndarray | None, digits: int
) -> list[str]:
    if model.detection is None:
        return []
    binned = model.detection_bins_m is not None
    per = "per true class and range bin" if binned else "per true class"
    lines = ["", f"[detection]  # P(detected) at a draw, {per}"]
    if binned:
        lines.append(f"range_bins_m = {_toml_value(list(model.detection_bins_m))}")
    for c, row in zip(TRUE_CLASSES, model.detection, strict=True):
        lines.append(f"{c} = {_toml_value(list(row) if binned else float(row[0]))}")
    if intervals is not None:
        lines += ["", "[detection.interval95]"]
        for c, pairs in zip(TRUE_CLASSES, np.round(intervals, digits), strict=True):
            value = [list(pair) for pair in pairs] if binned else list(pairs[0])
            lines.append(f"{c} = {_toml_value(value)}")
    return lines


def _range_lines(model: PerceptionModel, intervals: np.ndarray | None, digits: int) -> list[str]:
    if model.range_matrices is None:
        return []
    edges = f"range_bins_m = {_toml_value(list(model.range_bins_m))}"

    def per_class(values: np.ndarray, convert) -> list[str]:
        return [
            f"{c} = {_toml_value([convert(row) for row in values[:, i]])}"
            for i, c in enumerate(TRUE_CLASSES)
        ]

    lines = []
    matrices = model.range_matrices
    if model.range_counts is not None:
        lines += ["", "[counts_by_range]  # per true class, one row per range bin", edges]
        lines += per_class(model.range_counts, lambda row: [int(x) for x in row])
        lines += [
            "",
            f"[rows_by_range]  # counts / row total per bin, rounded to {digits} decimals",
        ]
        matrices = np.round(matrices, digits)
    else:
        lines += ["", "[rows_by_range]  # per true class, one row per range bin"]
    lines.append(edges)
    lines += per_class(matrices, list)
    if intervals is not None:
        lines += ["", "[rows_by_range.interval95]"]
        rounded = np.round(intervals, digits)
        lines += per_class(rounded, lambda row: [list(pair) for pair in row])
    return lines


def schema_directive(schema_file: Path, toml_file: Path) -> str:
    """The ``#:schema`` line by which ``toml_file`` names ``schema_file`` (relative to it)."""
    relative = Path(os.path.relpath(schema_file.resolve(), toml_file.resolve().parent))
    return f"{SCHEMA_DIRECTIVE}{relative.as_posix()}"


def write_model_file(path: str | Path, text: str) -> ModelFile:
    """Validate ``text`` as the model file at ``path`` and write it atomically.

    The text is checked first and written to a temporary file in the target folder, then
    renamed over ``path``: a failure leaves no file, nor a half-written one. Unless the text
    names a schema already, its first line becomes a ``#:schema`` directive with the path of
    the installed model schema relative to the file, so that an editor checks it.

    Raises:
        ModelFileError: if the text would not load back.
    """
    path = Path(path)
    loaded = parse_model_text(text, path=path)
    if not text.startswith(SCHEMA_DIRECTIVE):
        text = f"{schema_directive(MODEL_SCHEMA_FILE, path)}\n{text}"
    write_atomically(path, text)
    return loaded


def write_atomically(path: Path, text: str) -> None:
    """Write ``text`` to a temporary file in ``path``'s folder, then rename it over ``path``.

    A failure (or an interruption) leaves ``path`` as it was: no file, nor a half-written one.
    """
    handle, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "w", encoding="utf-8") as stream:
            stream.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
