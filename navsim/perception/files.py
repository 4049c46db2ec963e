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
from pathlib import Path

import numpy as np

from navsim.config import NAME_PATTERN, TRUE_CLASSES
from navsim.perception.model import (
    DEFAULT_DIRICHLET_PRIOR,
    SAMPLING_RULES,
    THREE_WAY_LABELS,
    TWO_CLASS_LABELS,
    PerceptionModel,
    bin_edges_problem,
)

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
    validator = _Validator(label, Path(label), prefix)
    detection, edges, _ = validator._detection({"detection": table})
    if validator.errors:
        raise ModelFileError(validator.errors)
    return detection, edges


class _Validator:
    """Walks one parsed file, collecting one message per problem."""

    def __init__(self, label: str, path: Path, prefix: str = "") -> None:
        self.label = label
        self.path = path
        self.prefix = prefix
        self.errors: list[str] = []

    def fail(self, field_name: str, message: str) -> None:
        self.errors.append(f"{self.label}: {self.prefix}{field_name}: {message}")

    def validate(self, data: dict) -> ModelFile:
        for key in data:
            if key not in TOP_LEVEL_KEYS:
                self.fail(key, f"unknown key, expected one of {', '.join(TOP_LEVEL_KEYS)}")
        name = self._name(data)
        description = self._string(data, "description", required=True)
        labels = self._labels(data)
        n_labels = None if labels is None else len(labels)
        sample, prior = self._sampling(data)
        provenance = self._provenance(data)
        rows = self._matrix_table(data, "rows", n_labels, labels, counts=False)
        counts = self._matrix_table(data, "counts", n_labels, labels, counts=True)
        intervals = self._intervals(data, n_labels, labels)
        detection, detection_bins, detection_intervals = self._detection(data)
        row_edges, row_values, range_intervals = self._binned_table(
            data, "rows_by_range", n_labels, labels, counts=False
        )
        count_edges, count_values, _ = self._binned_table(
            data, "counts_by_range", n_labels, labels, counts=True
        )
        range_matrices, range_bins, range_note = self._range_matrices(
            (row_edges, row_values), (count_edges, count_values), labels
        )
        clearance = self._clearance(data, labels)
        if "rows" not in data and "counts" not in data:
            self.fail("rows", "missing, expected probabilities in [rows] or raw counts in [counts]")
        if sample == "dirichlet" and "counts" not in data:
            self.fail(
                "sample", "'dirichlet' without counts, expected raw counts in a [counts] table"
            )
        if sample == "dirichlet" and ("rows_by_range" in data or "counts_by_range" in data):
            self.fail(
                "sample",
                "'dirichlet' with range-binned rows, expected sample = \"fixed\" (binned rows "
                "are not sampled)",
            )

        matrix, written_sums, notes = None, None, []
        if counts is not None:
            totals = counts.sum(axis=1)
            for i, true_class in enumerate(TRUE_CLASSES):
                if totals[i] <= 0:
                    self.fail(
                        f"counts.{true_class}",
                        "row total is 0, expected at least one detection per true class",
                    )
            if np.all(totals > 0):
                matrix, written_sums = counts / totals[:, None], totals
                if rows is not None:
                    self._rows_agree_with_counts(rows, matrix, labels)
        elif rows is not None:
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
        kind = label_kind(labels)
        model = PerceptionModel(
            name=name,
            labels=tuple(labels),
            matrix=matrix,
            clearance_m=tuple(clearance[label] for label in labels),
            description=description,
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
            kind=kind,
            provenance=provenance,
            written_sums=written_sums,
            intervals=intervals,
            notes=tuple(notes),
            detection_intervals=detection_intervals,
            range_intervals=range_intervals,
        )

    def _string(self, data: Mapping, key: str, *, required: bool, prefix: str = "") -> str | None:
        field_name = f"{prefix}{key}"
        if key not in data:
            if required:
                self.fail(field_name, "missing, expected a non-empty string")
            return None
        value = data[key]
        if not isinstance(value, str) or not value.strip():
            self.fail(field_name, f"{value!r}, expected a non-empty string")
            return None
        return value

    def _name(self, data: Mapping) -> str | None:
        name = self._string(data, "name", required=True)
        if name is None:
            return None
        if not NAME_PATTERN.fullmatch(name):
            self.fail("name", f"{name!r}, expected letters, digits, '.', '_' or '-'")
            return None
        if name != self.path.stem:
            self.fail(
                "name",
                f"{name!r} differs from the file name {self.path.name!r}, expected the name "
                f"to equal the file's stem ({self.path.stem!r})",
            )
        return name

    def _labels(self, data: Mapping) -> tuple[str, ...] | None:
        sets = "the three-way labels [id, ood, bg] or the two-class labels [object, none]"
        expected = f"expected {sets}"
        if "labels" not in data:
            self.fail("labels", f"missing, {expected}")
            return None
        labels = data["labels"]
        if not isinstance(labels, list) or not all(isinstance(x, str) for x in labels):
            self.fail("labels", f"{labels!r}, expected a list of strings: {sets}")
            return None
        known = set(THREE_WAY_LABELS) | set(TWO_CLASS_LABELS)
        unknown = [x for x in labels if x not in known]
        if unknown:
            self.fail("labels", f"unknown label {unknown[0]!r}, {expected}")
            return None
        duplicates = sorted({x for x in labels if labels.count(x) > 1})
        if duplicates:
            self.fail("labels", f"label {duplicates[0]!r} appears twice, {expected}")
            return None
        if label_kind(labels) is None:
            self.fail("labels", f"{labels} is not a complete label set, {expected} (any order)")
            return None
        return tuple(labels)

    def _sampling(self, data: Mapping) -> tuple[str, float]:
        sample = data.get("sample", "fixed")
        if sample not in SAMPLING_RULES:
            self.fail("sample", f"{sample!r}, expected one of {', '.join(SAMPLING_RULES)}")
            sample = "fixed"
        prior = DEFAULT_DIRICHLET_PRIOR
        if "prior" in data:
            value = data["prior"]
            if sample != "dirichlet":
                self.fail("prior", 'given without sample = "dirichlet", expected no prior')
            elif not _is_number(value) or not (math.isfinite(value) and value > 0):
                self.fail(
                    "prior",
                    f"{value!r}, expected a Dirichlet concentration > 0 added to every count",
                )
            else:
                prior = float(value)
        return sample, prior

    def _provenance(self, data: Mapping) -> dict:
        if "provenance" not in data:
            self.fail(
                "provenance",
                "missing, expected a [provenance] table with kind = "
                + " | ".join(f'"{k}"' for k in PROVENANCE_KEYS),
            )
            return {}
        table = data["provenance"]
        if not isinstance(table, dict):
            self.fail("provenance", f"{table!r}, expected a table")
            return {}
        kind = table.get("kind")
        if kind not in PROVENANCE_KEYS:
            self.fail(
                "provenance.kind",
                f"{kind!r}, expected one of " + ", ".join(f'"{k}"' for k in PROVENANCE_KEYS),
            )
            return {}
        required, optional = PROVENANCE_KEYS[kind]
        for key in table:
            if key != "kind" and key not in required + optional:
                self.fail(
                    f"provenance.{key}",
                    f"unknown key for kind {kind!r}, expected one of "
                    + ", ".join(("kind",) + required + optional),
                )
        for key in required + optional:
            if key == "rows_used":
                if key not in table:
                    self.fail("provenance.rows_used", "missing, expected an integer >= 0")
                elif not (isinstance(table[key], int) and not isinstance(table[key], bool)) or (
                    table[key] < 0
                ):
                    self.fail("provenance.rows_used", f"{table[key]!r}, expected an integer >= 0")
            else:
                self._string(table, key, required=key in required, prefix="provenance.")
        return dict(table)

    def _matrix_table(
        self,
        data: Mapping,
        key: str,
        n_labels: int | None,
        labels: tuple[str, ...] | None,
        *,
        counts: bool,
    ) -> np.ndarray | None:
        if key not in data:
            return None
        table = data[key]
        what = "raw counts (whole numbers >= 0)" if counts else "probabilities"
        shape = f"one list of {n_labels} " if n_labels else "one list "
        if not isinstance(table, dict):
            self.fail(key, f"expected a table with {shape}{what} per true class (id, ood, bg)")
            return None
        for true_class in table:
            if true_class not in TRUE_CLASSES:
                self.fail(f"{key}.{true_class}", "unknown true class, expected id, ood, bg")
        matrix = np.full((len(TRUE_CLASSES), n_labels or 0), np.nan)
        ok = True
        for i, true_class in enumerate(TRUE_CLASSES):
            field_name = f"{key}.{true_class}"
            if true_class not in table:
                self.fail(
                    field_name, f"missing, expected {shape}{what} per true class (id, ood, bg)"
                )
                ok = False
                continue
            row = self._row(field_name, table[true_class], n_labels, labels, counts=counts)
            if row is None:
                ok = False
            else:
                matrix[i] = row
        return matrix if ok and n_labels is not None else None

    def _row(
        self,
        field_name: str,
        row: object,
        n_labels: int | None,
        labels: tuple[str, ...] | None,
        *,
        counts: bool,
    ) -> np.ndarray | None:
        """One row of probabilities or counts, or None (a problem, or the labels unknown)."""
        what = "raw counts (whole numbers >= 0)" if counts else "probabilities"
        if not isinstance(row, list):
            self.fail(field_name, f"{row!r}, expected a list of {what}")
            return None
        if n_labels is not None and len(row) != n_labels:
            self.fail(
                field_name,
                f"{len(row)} entries, expected {n_labels} (one per label: {', '.join(labels)})",
            )
            return None
        out = np.full(len(row), np.nan)
        ok = True
        for j, value in enumerate(row):
            column = labels[j] if labels else str(j)
            entry = f"{field_name}[{column}]"
            if not _is_number(value):
                self.fail(entry, f"{value!r}, expected a number")
                ok = False
            elif not math.isfinite(value) or value < 0:
                self.fail(entry, f"{value!r}, expected a finite number >= 0")
                ok = False
            elif counts and value != int(value):
                self.fail(entry, f"{value!r}, expected a whole number (a count of detections)")
                ok = False
            elif counts and value > MAX_COUNT:
                self.fail(entry, f"{value!r}, expected a count of at most 2**53")
                ok = False
            elif not counts and value > 1 + RENORMALIZE_TOLERANCE:
                self.fail(entry, f"{value!r}, expected a probability in [0, 1]")
                ok = False
            else:
                out[j] = float(value)
        return out if ok and n_labels is not None else None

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

    def _intervals(
        self, data: Mapping, n_labels: int | None, labels: tuple[str, ...] | None
    ) -> np.ndarray | None:
        if "interval95" not in data:
            return None
        table = data["interval95"]
        expected = "expected [low, high] with 0 <= low <= high <= 1"
        if not isinstance(table, dict):
            self.fail("interval95", "expected a table with one list of [low, high] per true class")
            return None
        for true_class in table:
            if true_class not in TRUE_CLASSES:
                self.fail(f"interval95.{true_class}", "unknown true class, expected id, ood, bg")
        out = np.full((len(TRUE_CLASSES), n_labels or 0, 2), np.nan)
        ok = True
        for i, true_class in enumerate(TRUE_CLASSES):
            field_name = f"interval95.{true_class}"
            row = table.get(true_class)
            if row is None:
                self.fail(field_name, "missing, expected one [low, high] per label")
                ok = False
                continue
            if not isinstance(row, list) or (n_labels is not None and len(row) != n_labels):
                self.fail(field_name, f"expected a list of {n_labels or 'L'} [low, high] pairs")
                ok = False
                continue
            for j, pair in enumerate(row):
                column = labels[j] if labels else str(j)
                if not _is_interval(pair):
                    self.fail(f"{field_name}[{column}]", f"{pair!r}, {expected}")
                    ok = False
                elif n_labels is not None:
                    out[i, j] = pair
        return out if ok and n_labels is not None else None

    def _edges(self, table: Mapping, key: str, *, required: bool) -> tuple[float, ...] | None:
        """The ``range_bins_m`` of table ``key``, or None (absent, or a problem reported)."""
        field_name = f"{key}.range_bins_m"
        example = "expected range-bin edges in metres from 0 up, e.g. [0, 10, 20, 30]"
        if "range_bins_m" not in table:
            if required:
                self.fail(field_name, f"missing, {example}")
            return None
        edges = table["range_bins_m"]
        if not isinstance(edges, list) or not all(_is_number(e) for e in edges):
            self.fail(field_name, f"{edges!r}, {example}")
            return None
        problem = bin_edges_problem(edges)
        if problem is not None:
            self.fail(field_name, f"{edges!r}: {problem}")
            return None
        return tuple(float(e) for e in edges)

    def _unknown_keys(self, table: Mapping, key: str, allowed: tuple[str, ...]) -> None:
        for name in table:
            if name not in allowed:
                self.fail(f"{key}.{name}", f"unknown key, expected one of {', '.join(allowed)}")

    def _detection(
        self, data: Mapping
    ) -> tuple[np.ndarray | None, tuple[float, ...] | None, np.ndarray | None]:
        """[detection]: (3, K) P(detected), the bin edges (None: K = 1), (3, K, 2) intervals."""
        if "detection" not in data:
            return None, None, None
        table = data["detection"]
        if not isinstance(table, dict):
            self.fail(
                "detection",
                f"{table!r}, expected a table with, per true class, the probability of being "
                "detected (one per range bin with range_bins_m)",
            )
            return None, None, None
        self._unknown_keys(table, "detection", ("range_bins_m", *TRUE_CLASSES, "interval95"))
        binned = "range_bins_m" in table
        edges = self._edges(table, "detection", required=False)
        n_bins = (len(edges) - 1 if edges is not None else None) if binned else 1
        ok = n_bins is not None
        out = np.full((len(TRUE_CLASSES), n_bins or 0), np.nan)
        one = "a probability in [0, 1]"
        per_class = "one probability in [0, 1] per range bin" if binned else one
        for i, true_class in enumerate(TRUE_CLASSES):
            field_name = f"detection.{true_class}"
            if true_class not in table:
                self.fail(field_name, f"missing, expected {per_class}")
                ok = False
                continue
            value = table[true_class]
            if not binned:
                if isinstance(value, list):
                    self.fail(
                        field_name,
                        f"{value!r} without detection.range_bins_m, expected {one} "
                        "(or range_bins_m and one probability per bin)",
                    )
                    ok = False
                elif not _is_probability(value):
                    self.fail(field_name, f"{value!r}, expected {one}")
                    ok = False
                elif ok:
                    out[i, 0] = float(value)
                continue
            if not isinstance(value, list):
                self.fail(field_name, f"{value!r}, expected a list of probabilities, one per bin")
                ok = False
                continue
            if n_bins is not None and len(value) != n_bins:
                self.fail(
                    field_name,
                    f"{len(value)} entries, expected {n_bins} (one per range bin of range_bins_m)",
                )
                ok = False
                continue
            for k, p in enumerate(value):
                if not _is_probability(p):
                    self.fail(f"{field_name}[{k}]", f"{p!r}, expected {one}")
                    ok = False
                elif ok:
                    out[i, k] = float(p)
        intervals = None
        if "interval95" in table:
            intervals = self._detection_intervals(table["interval95"], binned, n_bins)
        return (out if ok else None), edges, intervals

    def _detection_intervals(
        self, table: object, binned: bool, n_bins: int | None
    ) -> np.ndarray | None:
        key = "detection.interval95"
        expected = "expected [low, high] with 0 <= low <= high <= 1"
        shape = "one [low, high] per range bin" if binned else "one [low, high]"
        if not isinstance(table, dict):
            self.fail(key, f"expected a table with, per true class, {shape}")
            return None
        self._unknown_keys(table, key, TRUE_CLASSES)
        out = np.full((len(TRUE_CLASSES), n_bins or 0, 2), np.nan)
        ok = n_bins is not None
        for i, true_class in enumerate(TRUE_CLASSES):
            field_name = f"{key}.{true_class}"
            value = table.get(true_class)
            pairs = value if binned else [value]
            if value is None or not isinstance(pairs, list):
                self.fail(field_name, f"{value!r}, expected {shape}")
                ok = False
                continue
            if n_bins is not None and len(pairs) != n_bins:
                self.fail(field_name, f"{len(pairs)} pairs, expected {shape} ({n_bins})")
                ok = False
                continue
            for k, pair in enumerate(pairs):
                if not _is_interval(pair):
                    where = f"{field_name}[{k}]" if binned else field_name
                    self.fail(where, f"{pair!r}, {expected}")
                    ok = False
                elif ok:
                    out[i, k] = pair
        return out if ok else None

    def _binned_table(
        self,
        data: Mapping,
        key: str,
        n_labels: int | None,
        labels: tuple[str, ...] | None,
        *,
        counts: bool,
    ) -> tuple[tuple[float, ...] | None, np.ndarray | None, np.ndarray | None]:
        """[rows_by_range] / [counts_by_range]: edges, (K, 3, L) values, (K, 3, L, 2) intervals.

        Per true class, one row per range bin (bin 0 the nearest), each as in [rows]/[counts].
        """
        if key not in data:
            return None, None, None
        table = data[key]
        what = "raw counts" if counts else "probabilities"
        if not isinstance(table, dict):
            self.fail(
                key,
                f"{table!r}, expected a table with range_bins_m and, per true class, one row "
                f"of {what} per range bin",
            )
            return None, None, None
        allowed = ("range_bins_m", *TRUE_CLASSES) + (() if counts else ("interval95",))
        self._unknown_keys(table, key, allowed)
        edges = self._edges(table, key, required=True)
        n_bins = None if edges is None else len(edges) - 1
        ok = n_bins is not None and n_labels is not None
        out = np.full((n_bins or 0, len(TRUE_CLASSES), n_labels or 0), np.nan)
        for i, true_class in enumerate(TRUE_CLASSES):
            field_name = f"{key}.{true_class}"
            rows = table.get(true_class)
            if not isinstance(rows, list) or not all(isinstance(row, list) for row in rows):
                self.fail(
                    field_name,
                    f"{'missing' if rows is None else repr(rows)}, expected a list of rows of "
                    f"{what}, one row per range bin",
                )
                ok = False
                continue
            if n_bins is not None and len(rows) != n_bins:
                self.fail(
                    field_name,
                    f"{len(rows)} rows, expected {n_bins} (one per range bin of range_bins_m)",
                )
                ok = False
                continue
            for k, row in enumerate(rows):
                values = self._row(f"{field_name}[{k}]", row, n_labels, labels, counts=counts)
                if values is None:
                    ok = False
                elif ok:
                    out[k, i] = values
        intervals = None
        if not counts and "interval95" in table:
            intervals = self._binned_intervals(table["interval95"], key, n_bins, n_labels, labels)
        return edges, (out if ok else None), intervals

    def _binned_intervals(
        self,
        table: object,
        key: str,
        n_bins: int | None,
        n_labels: int | None,
        labels: tuple[str, ...] | None,
    ) -> np.ndarray | None:
        key = f"{key}.interval95"
        expected = "expected [low, high] with 0 <= low <= high <= 1"
        if not isinstance(table, dict):
            self.fail(key, "expected a table with, per true class, one list of pairs per bin")
            return None
        self._unknown_keys(table, key, TRUE_CLASSES)
        out = np.full((n_bins or 0, len(TRUE_CLASSES), n_labels or 0, 2), np.nan)
        ok = n_bins is not None and n_labels is not None
        for i, true_class in enumerate(TRUE_CLASSES):
            field_name = f"{key}.{true_class}"
            rows = table.get(true_class)
            if (
                not isinstance(rows, list)
                or (n_bins is not None and len(rows) != n_bins)
                or not all(
                    isinstance(row, list) and (n_labels is None or len(row) == n_labels)
                    for row in rows
                )
            ):
                self.fail(
                    field_name,
                    f"expected {n_bins or 'K'} lists (one per range bin) of "
                    f"{n_labels or 'L'} [low, high] pairs",
                )
                ok = False
                continue
            for k, row in enumerate(rows):
                for j, pair in enumerate(row):
                    column = labels[j] if labels else str(j)
                    if not _is_interval(pair):
                        self.fail(f"{field_name}[{k}][{column}]", f"{pair!r}, {expected}")
                        ok = False
                    elif ok:
                        out[k, i, j] = pair
        return out if ok else None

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

    def _clearance(self, data: Mapping, labels: tuple[str, ...] | None) -> dict:
        value_rule = f'a clearance in metres in [0, {MAX_CLEARANCE_M:g}] or "{TRAVERSABLE}"'
        expected = f"expected {value_rule}"
        if "clearance_m" not in data:
            self.fail("clearance_m", f"missing, expected a table with, per label, {value_rule}")
            return {}
        table = data["clearance_m"]
        if not isinstance(table, dict):
            self.fail("clearance_m", f"{table!r}, expected a table: label = clearance")
            return {}
        out: dict[str, float | None] = {}
        for key, value in table.items():
            field_name = f"clearance_m.{key}"
            if labels is not None and key not in labels:
                self.fail(field_name, f"unknown label, expected one of {', '.join(labels)}")
            elif value == TRAVERSABLE:
                out[key] = None
            elif _is_number(value) and 0 <= value <= MAX_CLEARANCE_M:
                out[key] = float(value)
            else:
                self.fail(field_name, f"{value!r}, {expected}")
        for label in labels or ():
            if label not in table:
                self.fail(f"clearance_m.{label}", f"missing, {expected}")
        return out


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _is_probability(value: object) -> bool:
    return _is_number(value) and 0 <= value <= 1


def _is_interval(pair: object) -> bool:
    """A [low, high] pair with 0 <= low <= high <= 1."""
    return (
        isinstance(pair, list)
        and len(pair) == 2
        and all(_is_number(x) and math.isfinite(x) for x in pair)
        and 0 <= pair[0] <= pair[1] <= 1
    )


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


def write_model_file(path: str | Path, text: str) -> ModelFile:
    """Validate ``text`` as the model file at ``path`` and write it atomically.

    The text is checked first and written to a temporary file in the target folder, then
    renamed over ``path``: a failure leaves no file, nor a half-written one.

    Raises:
        ModelFileError: if the text would not load back.
    """
    path = Path(path)
    loaded = parse_model_text(text, path=path)
    handle, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "w", encoding="utf-8") as stream:
            stream.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return loaded
