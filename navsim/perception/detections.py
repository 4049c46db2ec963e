"""Perception models from a detector's own detections: a per-detection table in, counts out.

The table is a CSV file with a header and one row per detection the user exported from their
own detector, with a column of true classes (id, ood, bg) and one of three inputs:

(a) a column of predicted labels (id/ood/bg, or object/none for a two-class detector);
(b) one score column per three-way label and a novelty recall R: the paper's operating point
    adds the smallest constant offset tau to the ood score at which ood recall reaches R, then
    takes the argmax (``novelty_offset``, ``predict_three_way``);
(c) an objectness column and a threshold T: a two-class model, object where objectness >= T.

A row with an unknown label or a missing value is an error naming the row: nothing is dropped
silently. The result holds the counts, and stratified bootstrap 95% intervals per entry (rows
resampled within each true class, the rule refitted in every resample).
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from navsim.config import TRUE_CLASSES
from navsim.perception.model import (
    THREE_WAY_LABELS,
    THREE_WAY_POLICY_M,
    TWO_CLASS_LABELS,
    TWO_CLASS_POLICY_M,
    PerceptionModel,
)
from navsim.seeding import as_generator

MAX_ROW_ERRORS = 20
"""Bad rows reported one line each; beyond this, one line counts the rest."""

DEFAULT_BOOTSTRAP = 1000
"""Bootstrap resamples behind the 95% intervals."""

_OOD = THREE_WAY_LABELS.index("ood")
_RECALL_SLACK = 1e-9


class DetectionTableError(ValueError):
    """A detection table that cannot be used; ``messages`` holds one line per problem."""

    def __init__(self, messages: Sequence[str]) -> None:
        self.messages = tuple(messages)
        super().__init__("\n".join(self.messages))


@dataclass(frozen=True)
class PredictedLabels:
    """Rule (a): the table already holds each detection's predicted label."""

    column: str = "predicted"


@dataclass(frozen=True)
class NoveltyRecall:
    """Rule (b): three scores per detection, argmax after the ood offset reaching ``recall``."""

    recall: float
    columns: tuple[str, str, str] = ("score_id", "score_ood", "score_bg")

    def __post_init__(self) -> None:
        if not 0 < self.recall <= 1:
            raise ValueError(f"novelty recall must be in (0, 1], got {self.recall}")


@dataclass(frozen=True)
class ObjectnessThreshold:
    """Rule (c): a two-class detector, object where objectness >= ``threshold``."""

    threshold: float
    column: str = "objectness"

    def __post_init__(self) -> None:
        if not math.isfinite(self.threshold):
            raise ValueError(f"threshold must be a finite number, got {self.threshold}")


Rule = PredictedLabels | NoveltyRecall | ObjectnessThreshold


@dataclass(frozen=True)
class Estimate:
    """A confusion matrix estimated from a detection table.

    Attributes:
        labels: the label columns.
        counts: (3, L) detections per (true class, predicted label).
        intervals: (3, L, 2) stratified-bootstrap 95% percentile intervals of each entry of the
            row-normalized matrix, or None when no bootstrap was asked for.
        rule: one line saying how labels were obtained.
        rows_used: rows of the table counted (all of them).
        offset: the ood score offset tau of rule (b), else None.
        novelty_recall: the ood recall reached on the table under rule (b), else None.
        bootstrap: one line describing the bootstrap, or "" when none.
    """

    labels: tuple[str, ...]
    counts: np.ndarray
    intervals: np.ndarray | None
    rule: str
    rows_used: int
    offset: float | None = None
    novelty_recall: float | None = None
    bootstrap: str = ""

    @property
    def matrix(self) -> np.ndarray:
        """(3, L) counts / row totals."""
        return self.counts / self.counts.sum(axis=1, keepdims=True)


def margins(scores: np.ndarray) -> np.ndarray:
    """Per detection, how far the ood score trails the best other score: max(id, bg) - ood.

    Args:
        scores: (n, 3) scores in THREE_WAY_LABELS order (id, ood, bg).
    """
    scores = np.asarray(scores, dtype=float)
    return np.maximum(scores[:, 0], scores[:, 2]) - scores[:, 1]


def predict_three_way(scores: np.ndarray, offset: float) -> np.ndarray:
    """Argmax of (id, ood + offset, bg): label indices in THREE_WAY_LABELS order.

    Ties go to the more cautious label (ood, then id), so that the decision is exactly
    ``margin <= offset`` for ood and no rounding of ``ood + offset`` can flip it.
    """
    scores = np.asarray(scores, dtype=float)
    other = np.where(scores[:, 0] >= scores[:, 2], 0, 2)
    return np.where(margins(scores) <= offset, _OOD, other)


def novelty_offset(scores: np.ndarray, true: np.ndarray, recall: float) -> float:
    """The smallest offset tau on the ood score at which ood recall reaches ``recall``.

    With ties to ood, a true-ood detection is labelled ood exactly when its margin
    (``margins``) is <= tau, so recall(tau) is the empirical CDF of the true-ood margins and
    its smallest tau reaching R is the k-th smallest margin, k = ceil(R * n_ood). tau may be
    negative (recall already above R without an offset).

    Args:
        scores: (n, 3) scores in (id, ood, bg) order.
        true: (n,) true-class indices in TRUE_CLASSES order.
        recall: the novelty recall R to reach, in (0, 1].

    Raises:
        ValueError: without true-ood detections, or for R outside (0, 1].
    """
    if not 0 < recall <= 1:
        raise ValueError(f"novelty recall must be in (0, 1], got {recall}")
    ood = np.sort(margins(np.asarray(scores)[np.asarray(true) == TRUE_CLASSES.index("ood")]))
    if ood.size == 0:
        raise ValueError("the novelty-recall rule needs detections whose true class is ood")
    k = max(1, math.ceil(recall * ood.size - _RECALL_SLACK))
    return float(ood[k - 1])


def _fit_predict(rule: Rule, true: np.ndarray, features: np.ndarray) -> tuple[np.ndarray, float]:
    """Labels of one (re)sample under ``rule``; the fitted offset (NaN for fixed rules)."""
    if isinstance(rule, NoveltyRecall):
        offset = novelty_offset(features, true, rule.recall)
        return predict_three_way(features, offset), offset
    if isinstance(rule, ObjectnessThreshold):
        return np.where(features >= rule.threshold, 0, 1), math.nan
    return features, math.nan


def _count(true: np.ndarray, predicted: np.ndarray, n_labels: int) -> np.ndarray:
    flat = np.bincount(true * n_labels + predicted, minlength=len(TRUE_CLASSES) * n_labels)
    return flat.reshape(len(TRUE_CLASSES), n_labels)


def estimate(
    true: np.ndarray,
    features: np.ndarray,
    rule: Rule,
    *,
    labels: tuple[str, ...],
    n_bootstrap: int = DEFAULT_BOOTSTRAP,
    rng: int | np.random.Generator = 0,
) -> Estimate:
    """Count (true class, predicted label) pairs and bootstrap the row-normalized matrix.

    Args:
        true: (n,) true-class indices (TRUE_CLASSES order); every class must occur.
        features: per detection, what ``rule`` reads: label indices (a), (n, 3) scores (b) or
            objectness (c).
        rule: how a detection's label is obtained.
        labels: the label set of the result.
        n_bootstrap: resamples for the 95% intervals (0: none).
        rng: seed or generator of the bootstrap; the default makes the result deterministic.

    Returns:
        The counts, the intervals and a description of the rule as applied.
    """
    true = np.asarray(true, dtype=np.int64)
    n_labels = len(labels)
    predicted, offset = _fit_predict(rule, true, features)
    counts = _count(true, predicted, n_labels)
    rule_text, recall = _describe(rule, offset, counts)
    intervals, bootstrap = None, ""
    if n_bootstrap > 0:
        rng_arg, rng = rng, as_generator(rng)
        by_class = [np.flatnonzero(true == c) for c in range(len(TRUE_CLASSES))]
        shares = np.empty((n_bootstrap, len(TRUE_CLASSES), n_labels))
        refit = isinstance(rule, NoveltyRecall)
        for b in range(n_bootstrap):
            if refit:
                index = np.concatenate(
                    [rows[rng.integers(0, rows.size, rows.size)] for rows in by_class]
                )
                pred_b, _ = _fit_predict(rule, true[index], features[index])
                counts_b = _count(true[index], pred_b, n_labels)
            else:
                counts_b = np.vstack(
                    [rng.multinomial(row.sum(), row / row.sum()) for row in counts]
                )
            shares[b] = counts_b / counts_b.sum(axis=1, keepdims=True)
        intervals = np.stack(
            [np.percentile(shares, 2.5, axis=0), np.percentile(shares, 97.5, axis=0)], axis=-1
        )
        seed = f", seed {rng_arg}" if isinstance(rng_arg, int) else ""
        bootstrap = (
            f"95% percentile intervals from {n_bootstrap} bootstrap resamples of the rows within "
            f"each true class{seed}" + ("; the offset refitted in each" if refit else "")
        )
    return Estimate(
        labels=labels,
        counts=counts,
        intervals=intervals,
        rule=rule_text,
        rows_used=int(true.size),
        offset=None if math.isnan(offset) else offset,
        novelty_recall=recall,
        bootstrap=bootstrap,
    )


def _describe(rule: Rule, offset: float, counts: np.ndarray) -> tuple[str, float | None]:
    if isinstance(rule, NoveltyRecall):
        ood_row = counts[TRUE_CLASSES.index("ood")]
        reached = float(ood_row[_OOD] / ood_row.sum())
        c_id, c_ood, c_bg = rule.columns
        text = (
            f"argmax of ({c_id}, {c_ood} + tau, {c_bg}) with tau = {offset!r}, the smallest "
            f"offset at which ood recall reaches {rule.recall:g} (reached: {reached:.6g}); "
            "ties to ood, then id"
        )
        return text, reached
    if isinstance(rule, ObjectnessThreshold):
        return f"object where {rule.column} >= {rule.threshold!r}, else none", None
    return f"predicted labels from column {rule.column!r}", None


def read_detections(
    path: str | Path, rule: Rule, *, true_column: str = "true"
) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """Read a detection table for ``rule``: true classes, the rule's features and the labels.

    Raises:
        DetectionTableError: naming the file, and each bad row by number and line (up to
            ``MAX_ROW_ERRORS`` of them, then a count of the rest).
    """
    label = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise DetectionTableError([f"{label}: file: cannot read ({exc})"]) from None
    reader = csv.reader(io.StringIO(text, newline=""))
    header = [cell.strip() for cell in next(reader, [])]
    if not any(header):
        raise DetectionTableError([f"{label}: header: empty file, expected a CSV header row"])
    if isinstance(rule, NoveltyRecall):
        needed = [true_column, *rule.columns]
    else:
        needed = [true_column, rule.column]
    missing = [c for c in needed if c not in header]
    if missing:
        raise DetectionTableError(
            [
                f"{label}: column {c!r}: missing, expected it in the header "
                f"(columns: {', '.join(header)})"
                for c in missing
            ]
        )
    where = {c: header.index(c) for c in needed}
    errors: list[str] = []
    bad_rows = 0
    true: list[int] = []
    values: list = []
    for row_number, cells in enumerate(reader, start=1):
        if not any(cell.strip() for cell in cells):
            continue
        problems = _row_problems(cells, where, rule, true_column, header)
        if problems:
            bad_rows += 1
            if len(errors) < MAX_ROW_ERRORS:
                errors.append(
                    f"{label}: row {row_number} (line {reader.line_num}): " + "; ".join(problems)
                )
            continue
        true.append(TRUE_CLASSES.index(cells[where[true_column]].strip().lower()))
        if isinstance(rule, NoveltyRecall):
            values.append([float(cells[where[c]]) for c in rule.columns])
        elif isinstance(rule, ObjectnessThreshold):
            values.append(float(cells[where[rule.column]]))
        else:
            values.append(cells[where[rule.column]].strip().lower())
    if bad_rows > len(errors):
        errors.append(f"{label}: {bad_rows - len(errors)} more rows with errors")
    if errors:
        raise DetectionTableError(errors)
    true_array = np.array(true, dtype=np.int64)
    labels = THREE_WAY_LABELS if not isinstance(rule, ObjectnessThreshold) else TWO_CLASS_LABELS
    if isinstance(rule, PredictedLabels):
        labels = _predicted_label_set(values, label, rule.column)
        features = np.array([labels.index(v) for v in values], dtype=np.int64)
    else:
        features = np.array(values, dtype=float)
    absent = [c for i, c in enumerate(TRUE_CLASSES) if not np.any(true_array == i)]
    if absent:
        raise DetectionTableError(
            [
                f"{label}: column {true_column!r}: no detections of true class {c!r} "
                f"({true_array.size} rows), expected at least one per true class (id, ood, bg)"
                for c in absent
            ]
        )
    return true_array, features, labels


def _row_problems(
    cells: list[str], where: dict[str, int], rule: Rule, true_column: str, header: list[str]
) -> list[str]:
    problems = []
    if len(cells) > len(header):
        problems.append(f"{len(cells)} cells, expected at most {len(header)} (the header's)")
    for column, index in where.items():
        value = cells[index].strip() if index < len(cells) else ""
        if not value:
            problems.append(f"{column}: missing value")
        elif column == true_column:
            if value.lower() not in TRUE_CLASSES:
                problems.append(f"{column}: unknown label {value!r}, expected id, ood or bg")
        elif isinstance(rule, PredictedLabels):
            if value.lower() not in THREE_WAY_LABELS + TWO_CLASS_LABELS:
                problems.append(
                    f"{column}: unknown label {value!r}, expected id, ood, bg (three-way) or "
                    "object, none (two-class)"
                )
        else:
            try:
                number = float(value)
            except ValueError:
                number = None
            if number is None or not math.isfinite(number):
                problems.append(f"{column}: {value!r}, expected a finite number")
    return problems


def _predicted_label_set(values: list[str], label: str, column: str) -> tuple[str, ...]:
    three = next((v for v in values if v in THREE_WAY_LABELS), None)
    two = next((v for v in values if v in TWO_CLASS_LABELS), None)
    if three is not None and two is not None:
        raise DetectionTableError(
            [
                f"{label}: column {column!r}: mixes three-way labels ({three!r}) and two-class "
                f"labels ({two!r}), expected one label set"
            ]
        )
    return TWO_CLASS_LABELS if two is not None else THREE_WAY_LABELS


def to_model(
    result: Estimate,
    *,
    name: str,
    description: str,
    sample: str = "fixed",
    prior: float = 1.0,
) -> PerceptionModel:
    """The perception model of an estimate, under the paper's policy for its label set."""
    policy = THREE_WAY_POLICY_M if result.labels == THREE_WAY_LABELS else TWO_CLASS_POLICY_M
    return PerceptionModel(
        name=name,
        labels=result.labels,
        matrix=result.matrix,
        clearance_m=tuple(policy[label] for label in result.labels),
        description=description,
        counts=result.counts,
        sample=sample,
        prior=prior,
    )


def provenance_table(result: Estimate, source: str | Path) -> dict[str, str | int]:
    """The [provenance] table of a model built from the detection table ``source``."""
    table: dict[str, str | int] = {
        "kind": "detections",
        "source": str(source),
        "sha256": hashlib.sha256(Path(source).read_bytes()).hexdigest(),
        "rows_used": result.rows_used,
        "rule": result.rule,
    }
    if result.bootstrap:
        table["bootstrap"] = result.bootstrap
    return table
