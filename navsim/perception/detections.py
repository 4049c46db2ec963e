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
resampled within each true class, the rule refitted in every resample). Where rows are not
independent (the detections and missed objects of one image), ``estimate(groups=...)``
resamples whole groups instead (``navsim.perception.coco``).

Beyond the paper, two optional inputs:

- **Missed objects** (rule (a)): a row whose predicted label is ``missed`` is a ground-truth
  object the detector did not find. Such rows do not enter the confusion matrix; they give the
  probability of detection per true class, detected / (detected + missed).
- **Range** (any rule): a column of distances in metres and bin edges. The counts, and the
  detection probabilities, are then also taken per range bin (the rule is fitted once on the
  whole table: a detector has one operating point), each bin and class needing at least one
  detection. The pooled counts and their intervals are exactly those of the table without
  the range column; the bootstrap of the binned entries (resampled within each true class and
  bin) and of the detection probabilities (binomial) comes after, from the same generator.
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

MAX_GROUP_REDRAWS = 100
"""Group bootstrap: resamples lacking a true class (or bin) redrawn, at most this many times
the resamples asked for; beyond, the groups are too few to bootstrap and estimate says so."""

_OOD = THREE_WAY_LABELS.index("ood")
_RECALL_SLACK = 1e-9

MISSED = "missed"
"""Rule (a): the predicted label of a ground-truth object the detector did not find."""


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
        range_bins_m: the range-bin edges, or None without a range column.
        range_counts: (K, 3, L) detections per bin, true class and label, or None.
        range_intervals: (K, 3, L, 2) bootstrap 95% intervals of the binned rows, or None.
        detection: (3, K) detected / all rows per true class (and bin; K = 1 without bins),
            or None when the table has no missed rows.
        objects: (3, K) rows (detected and missed) per true class and bin.
        detection_intervals: (3, K, 2) bootstrap 95% intervals of ``detection``, or None.
        missed: rows labelled ``missed``.
    """

    labels: tuple[str, ...]
    counts: np.ndarray
    intervals: np.ndarray | None
    rule: str
    rows_used: int
    offset: float | None = None
    novelty_recall: float | None = None
    bootstrap: str = ""
    range_bins_m: tuple[float, ...] | None = None
    range_counts: np.ndarray | None = None
    range_intervals: np.ndarray | None = None
    detection: np.ndarray | None = None
    objects: np.ndarray | None = None
    detection_intervals: np.ndarray | None = None
    missed: int = 0

    @property
    def matrix(self) -> np.ndarray:
        """(3, L) counts / row totals."""
        return self.counts / self.counts.sum(axis=1, keepdims=True)

    @property
    def range_matrices(self) -> np.ndarray | None:
        """(K, 3, L) binned counts / their row totals, or None."""
        if self.range_counts is None:
            return None
        return self.range_counts / self.range_counts.sum(axis=2, keepdims=True)


@dataclass(frozen=True)
class DetectionTable:
    """The rows of a detection table, as a rule reads them.

    Attributes:
        true: (n,) true-class indices (TRUE_CLASSES order), every row.
        features: per row, what the rule reads: label indices (a; -1 on missed rows), (n, 3)
            scores (b) or (n,) objectness (c).
        labels: the label set.
        missed: (n,) True where the row is a ground-truth object the detector did not find.
        ranges_m: (n,) distances in metres from the range column, or None.
        range_bins_m: the bin edges the ranges were checked against, or None.
    """

    true: np.ndarray
    features: np.ndarray
    labels: tuple[str, ...]
    missed: np.ndarray
    ranges_m: np.ndarray | None = None
    range_bins_m: tuple[float, ...] | None = None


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
    missed: np.ndarray | None = None,
    ranges_m: np.ndarray | None = None,
    range_bins_m: tuple[float, ...] | None = None,
    groups: np.ndarray | None = None,
    group_noun: str = "group",
) -> Estimate:
    """Count (true class, predicted label) pairs and bootstrap the row-normalized matrix.

    Args:
        true: (n,) true-class indices (TRUE_CLASSES order); every class must occur among the
            detected rows (and, with bins, in every bin).
        features: per row, what ``rule`` reads: label indices (a), (n, 3) scores (b) or
            objectness (c); ignored on missed rows.
        rule: how a detection's label is obtained.
        labels: the label set of the result.
        n_bootstrap: resamples for the 95% intervals (0: none).
        rng: seed or generator of the bootstrap; the default makes the result deterministic.
        missed: (n,) True for ground-truth objects the detector did not find (rule (a)).
        ranges_m: (n,) distances in metres, binned by ``range_bins_m`` (both or neither).
        range_bins_m: range-bin edges from 0 (``navsim.perception.model.bin_edges_problem``).
        groups: (n,) a group key per row (e.g. its image), or None. With groups, every
            interval (pooled, binned, detection) comes from one cluster bootstrap that draws
            whole groups with replacement (``_group_bootstrap``), instead of rows within each
            true class; the point estimates are the same either way.
        group_noun: what a group is, for the bootstrap's description ("image").

    Returns:
        The counts, the intervals, the binned counts and detection probabilities where asked
        for, and a description of the rule as applied.
    """
    true_all, features_all = np.asarray(true, dtype=np.int64), features
    missed = np.zeros(true_all.size, dtype=bool) if missed is None else np.asarray(missed)
    if (ranges_m is None) != (range_bins_m is None):
        raise ValueError("ranges_m and range_bins_m go together")
    true, features = true_all[~missed], np.asarray(features)[~missed]
    n_labels = len(labels)
    predicted, offset = _fit_predict(rule, true, features)
    counts = _count(true, predicted, n_labels)
    rule_text, recall = _describe(rule, offset, counts)
    intervals, bootstrap = None, ""
    rng_arg, rng = rng, as_generator(rng)
    grouped = groups is not None and n_bootstrap > 0
    if n_bootstrap > 0 and not grouped:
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
        intervals = _percentiles(shares)
        seed = f", seed {rng_arg}" if isinstance(rng_arg, int) else ""
        bootstrap = (
            f"95% percentile intervals from {n_bootstrap} bootstrap resamples of the rows within "
            f"each true class{seed}" + ("; the offset refitted in each" if refit else "")
        )
    bins_all = None
    if range_bins_m is not None:
        bins_all = range_bins(range_bins_m, np.asarray(ranges_m, dtype=float))
    binned = {}
    if bins_all is not None:
        binned = _binned(
            rule, true, features, predicted, bins_all[~missed], len(range_bins_m) - 1,
            n_labels, 0 if grouped else n_bootstrap, rng,
        )  # fmt: skip
        rule_text += f"; range bins {list(range_bins_m)} m"
    detection = {}
    if missed.any():
        bins = np.zeros(true_all.size, dtype=np.int64) if bins_all is None else bins_all
        n_bins = 1 if range_bins_m is None else len(range_bins_m) - 1
        detection = _detection(true_all, missed, bins, n_bins, 0 if grouped else n_bootstrap, rng)
        per = " and range bin" if range_bins_m is not None else ""
        rule_text += (
            f"; P(detected) per true class{per} = detected / all rows, "
            f"{int(missed.sum())} rows labelled {MISSED!r}"
        )
        if n_bootstrap > 0 and not grouped:
            bootstrap += "; detection intervals from binomial resamples"
    if grouped:
        resampled = _group_bootstrap(
            rule, true_all, np.asarray(features_all), missed, np.asarray(groups), bins_all,
            1 if range_bins_m is None else len(range_bins_m) - 1, n_labels, n_bootstrap, rng,
            group_noun,
        )  # fmt: skip
        intervals = resampled.intervals
        if bins_all is not None:
            binned["range_intervals"] = resampled.range_intervals
        if missed.any():
            detection["detection_intervals"] = resampled.detection_intervals
        seed = f", seed {rng_arg}" if isinstance(rng_arg, int) else ""
        within = " in every range bin" if bins_all is not None else ""
        bootstrap = (
            f"95% percentile intervals from {n_bootstrap} bootstrap resamples of the "
            f"{resampled.groups} {group_noun}s with rows, each drawn {group_noun} with all its "
            f"rows{seed}; a resample without a detection of every true class{within} is drawn "
            f"again ({resampled.redrawn} were)"
            + ("; the offset refitted in each" if isinstance(rule, NoveltyRecall) else "")
            + ("; detection intervals from the same resamples" if missed.any() else "")
        )
    return Estimate(
        labels=labels,
        counts=counts,
        intervals=intervals,
        rule=rule_text,
        rows_used=int(true_all.size),
        offset=None if math.isnan(offset) else offset,
        novelty_recall=recall,
        bootstrap=bootstrap,
        range_bins_m=None if range_bins_m is None else tuple(float(e) for e in range_bins_m),
        missed=int(missed.sum()),
        **binned,
        **detection,
    )


def range_bins(edges: Sequence[float], ranges_m: np.ndarray) -> np.ndarray:
    """Per distance, its bin among ``edges`` (as ``navsim.perception.model.range_bin``)."""
    edges = np.asarray(edges, dtype=float)
    return np.clip(np.searchsorted(edges, ranges_m, side="right") - 1, 0, edges.size - 2)


def _percentiles(samples: np.ndarray) -> np.ndarray:
    """(..., 2) the 2.5 and 97.5 percentiles over the first axis."""
    return np.stack(
        [np.percentile(samples, 2.5, axis=0), np.percentile(samples, 97.5, axis=0)], axis=-1
    )


def _binned(
    rule: Rule,
    true: np.ndarray,
    features: np.ndarray,
    predicted: np.ndarray,
    bins: np.ndarray,
    n_bins: int,
    n_labels: int,
    n_bootstrap: int,
    rng: np.random.Generator,
) -> dict:
    """Counts per range bin of the detected rows, and their bootstrap intervals.

    Resamples stay within each (true class, bin) stratum, so every binned row keeps its
    total; rule (b) refits its offset on each whole resample, as the pooled bootstrap does.
    """

    def per_bin(true_b, pred_b, bins_b):
        return np.stack(
            [_count(true_b[bins_b == k], pred_b[bins_b == k], n_labels) for k in range(n_bins)]
        )

    counts = per_bin(true, predicted, bins)
    out = {"range_counts": counts}
    if n_bootstrap == 0:
        return out
    shares = np.empty((n_bootstrap, *counts.shape))
    if isinstance(rule, NoveltyRecall):
        strata = [
            np.flatnonzero((true == c) & (bins == k))
            for k in range(n_bins)
            for c in range(len(TRUE_CLASSES))
        ]
        for b in range(n_bootstrap):
            index = np.concatenate([rows[rng.integers(0, rows.size, rows.size)] for rows in strata])
            pred_b, _ = _fit_predict(rule, true[index], features[index])
            counts_b = per_bin(true[index], pred_b, bins[index])
            shares[b] = counts_b / counts_b.sum(axis=2, keepdims=True)
    else:
        totals = counts.sum(axis=2)
        for b in range(n_bootstrap):
            for k in range(n_bins):
                for c in range(len(TRUE_CLASSES)):
                    row = counts[k, c]
                    shares[b, k, c] = (
                        rng.multinomial(totals[k, c], row / totals[k, c]) / totals[k, c]
                    )
    out["range_intervals"] = _percentiles(shares)
    return out


@dataclass(frozen=True)
class _GroupResamples:
    """What ``_group_bootstrap`` returns: intervals (None where not asked for) and counts."""

    intervals: np.ndarray
    range_intervals: np.ndarray | None
    detection_intervals: np.ndarray | None
    groups: int
    redrawn: int


def _group_bootstrap(
    rule: Rule,
    true: np.ndarray,
    features: np.ndarray,
    missed: np.ndarray,
    groups: np.ndarray,
    bins: np.ndarray | None,
    n_bins: int,
    n_labels: int,
    n_bootstrap: int,
    rng: np.random.Generator,
    noun: str = "group",
) -> _GroupResamples:
    """Cluster bootstrap: draw the G groups with replacement, each with all its rows.

    A resample weighs every row by how often its group was drawn; the pooled rows, the binned
    rows and the detection probabilities of one resample all come from the same draw, so they
    stay consistent with each other (rule (b) refits its offset on each whole resample). A
    resample without a detection of some true class (in some bin, with bins) has an undefined
    row and is drawn again: the intervals are conditional on every row being estimable, and
    the redraws are counted. Per resample, the generator draws G integers, nothing else.

    Args:
        rule: the rule, as fitted on the whole table.
        true: (n,) true-class indices of every row, detected and missed.
        features: (n, ...) what the rule reads; missed rows are never read.
        missed: (n,) True for missed objects.
        groups: (n,) any hashable keys; rows with the same key are resampled together.
        bins: (n,) range-bin index of every row, or None.
        n_bins: the number of range bins (1 without bins).
        n_labels: the number of labels.
        n_bootstrap: the resamples to keep.
        rng: the generator of the draws.
        noun: what a group is, for the error message.

    Raises:
        DetectionTableError: when more than ``MAX_GROUP_REDRAWS`` times ``n_bootstrap``
            resamples had to be drawn again (too few groups hold some class or bin).
    """
    _, group = np.unique(groups, return_inverse=True)
    group = group.reshape(-1)
    n_groups, n_classes = int(group.max()) + 1, len(TRUE_CLASSES)
    kbin = np.zeros(true.size, dtype=np.int64) if bins is None else np.asarray(bins, np.int64)
    found = ~missed
    true_d, feat_d, group_d, kbin_d = true[found], features[found], group[found], kbin[found]
    stratum_d = kbin_d * n_classes + true_d
    refit = isinstance(rule, NoveltyRecall)
    predicted = None if refit else _fit_predict(rule, true_d, feat_d)[0]
    pooled = np.empty((n_bootstrap, n_classes, n_labels))
    binned = np.empty((n_bootstrap, n_bins, n_classes, n_labels)) if bins is not None else None
    detection = np.empty((n_bootstrap, n_classes, n_bins)) if missed.any() else None
    redrawn, b = 0, 0
    while b < n_bootstrap:
        weight = np.bincount(rng.integers(0, n_groups, n_groups), minlength=n_groups)
        weight_d = weight[group_d]
        if np.any(np.bincount(stratum_d, weight_d, n_bins * n_classes) == 0):
            redrawn += 1
            if redrawn > MAX_GROUP_REDRAWS * n_bootstrap:
                raise DetectionTableError(
                    [
                        f"bootstrap: {redrawn} resamples of the {n_groups} {noun}s lacked a "
                        "detection of some true class (or range bin), expected most to hold "
                        f"every one: too few {noun}s hold it (fewer --range-bins, or "
                        "--bootstrap 0)"
                    ]
                )
            continue
        if refit:
            index = np.repeat(np.arange(true_d.size), weight_d)
            pred_b, _ = _fit_predict(rule, true_d[index], feat_d[index])
            cells = (kbin_d[index] * n_classes + true_d[index]) * n_labels + pred_b
            counts = np.bincount(cells, minlength=n_bins * n_classes * n_labels)
        else:
            cells = stratum_d * n_labels + predicted
            counts = np.bincount(cells, weight_d, n_bins * n_classes * n_labels)
        counts = counts.reshape(n_bins, n_classes, n_labels)
        rows = counts.sum(axis=0)
        pooled[b] = rows / rows.sum(axis=1, keepdims=True)
        if binned is not None:
            binned[b] = counts / counts.sum(axis=2, keepdims=True)
        if detection is not None:
            cell = true * n_bins + kbin
            objects = np.bincount(cell, weight[group], n_classes * n_bins)
            detected = np.bincount(cell[found], weight_d, n_classes * n_bins)
            detection[b] = (detected / objects).reshape(n_classes, n_bins)
        b += 1
    return _GroupResamples(
        intervals=_percentiles(pooled),
        range_intervals=None if binned is None else _percentiles(binned),
        detection_intervals=None if detection is None else _percentiles(detection),
        groups=n_groups,
        redrawn=redrawn,
    )


def _detection(
    true: np.ndarray,
    missed: np.ndarray,
    bins: np.ndarray,
    n_bins: int,
    n_bootstrap: int,
    rng: np.random.Generator,
) -> dict:
    """Detected / all rows per true class and bin, and binomial bootstrap intervals."""
    shape = (len(TRUE_CLASSES), n_bins)
    objects = np.zeros(shape, dtype=np.int64)
    detected = np.zeros(shape, dtype=np.int64)
    np.add.at(objects, (true, bins), 1)
    np.add.at(detected, (true[~missed], bins[~missed]), 1)
    probability = detected / objects
    out = {"detection": probability, "objects": objects}
    if n_bootstrap > 0:
        draws = rng.binomial(objects, probability, size=(n_bootstrap, *shape)) / objects
        out["detection_intervals"] = _percentiles(draws)
    return out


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
    path: str | Path,
    rule: Rule,
    *,
    true_column: str = "true",
    range_column: str | None = None,
    range_bins_m: Sequence[float] | None = None,
) -> DetectionTable:
    """Read a detection table for ``rule``: true classes, the rule's features and the labels.

    Under rule (a) a predicted label ``missed`` marks a ground-truth object the detector did
    not find. With ``range_column`` (and its ``range_bins_m``), every row needs a distance in
    [0, last edge] metres, and every true class needs a detection in every bin.

    Raises:
        DetectionTableError: naming the file, and each bad row by number and line (up to
            ``MAX_ROW_ERRORS`` of them, then a count of the rest).
    """
    label = str(path)
    if (range_column is None) != (range_bins_m is None):
        raise ValueError("range_column and range_bins_m go together")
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
    if range_column is not None:
        needed.append(range_column)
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
    reach = None if range_bins_m is None else float(range_bins_m[-1])
    errors: list[str] = []
    bad_rows = 0
    true: list[int] = []
    values: list = []
    ranges: list[float] = []
    for row_number, cells in enumerate(reader, start=1):
        if not any(cell.strip() for cell in cells):
            continue
        problems = _row_problems(cells, where, rule, true_column, header, range_column, reach)
        if problems:
            bad_rows += 1
            if len(errors) < MAX_ROW_ERRORS:
                errors.append(
                    f"{label}: row {row_number} (line {reader.line_num}): " + "; ".join(problems)
                )
            continue
        true.append(TRUE_CLASSES.index(cells[where[true_column]].strip().lower()))
        if range_column is not None:
            ranges.append(float(cells[where[range_column]]))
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
    missed = np.zeros(true_array.size, dtype=bool)
    if isinstance(rule, PredictedLabels):
        missed = np.array([v == MISSED for v in values], dtype=bool)
        labels = _predicted_label_set([v for v in values if v != MISSED], label, rule.column)
        features = np.array([-1 if v == MISSED else labels.index(v) for v in values], np.int64)
    else:
        features = np.array(values, dtype=float)
    found = true_array[~missed]
    absent = [c for i, c in enumerate(TRUE_CLASSES) if not np.any(found == i)]
    if absent:
        raise DetectionTableError(
            [
                f"{label}: column {true_column!r}: no detections of true class {c!r} "
                f"({true_array.size} rows, {int(missed.sum())} missed), expected at least one "
                "per true class (id, ood, bg)"
                for c in absent
            ]
        )
    ranges_m = None
    if range_column is not None:
        ranges_m = np.array(ranges, dtype=float)
        bins = range_bins(range_bins_m, ranges_m)[~missed]
        empty = [
            (k, c)
            for k in range(len(range_bins_m) - 1)
            for i, c in enumerate(TRUE_CLASSES)
            if not np.any((found == i) & (bins == k))
        ]
        if empty:
            raise DetectionTableError(
                [
                    f"{label}: column {range_column!r}: no detections of true class {c!r} in "
                    f"the bin [{range_bins_m[k]:g}, {range_bins_m[k + 1]:g}] m, expected at "
                    "least one per true class and bin (wider --range-bins)"
                    for k, c in empty
                ]
            )
    return DetectionTable(
        true=true_array,
        features=features,
        labels=labels,
        missed=missed,
        ranges_m=ranges_m,
        range_bins_m=None if range_bins_m is None else tuple(float(e) for e in range_bins_m),
    )


def _row_problems(
    cells: list[str],
    where: dict[str, int],
    rule: Rule,
    true_column: str,
    header: list[str],
    range_column: str | None = None,
    reach_m: float | None = None,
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
        elif column == range_column:
            try:
                distance = float(value)
            except ValueError:
                distance = math.nan
            if not 0 <= distance <= reach_m:
                problems.append(
                    f"{column}: {value!r}, expected a distance in [0, {reach_m:g}] m "
                    "(the span of --range-bins)"
                )
        elif isinstance(rule, PredictedLabels):
            if value.lower() not in THREE_WAY_LABELS + TWO_CLASS_LABELS + (MISSED,):
                problems.append(
                    f"{column}: unknown label {value!r}, expected id, ood, bg (three-way) or "
                    f"object, none (two-class), or {MISSED} (an object not detected)"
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
    """The perception model of an estimate, under the paper's policy for its label set.

    Binned counts become range-binned matrices and missed rows a detection table, both over
    the estimate's range bins.
    """
    policy = THREE_WAY_POLICY_M if result.labels == THREE_WAY_LABELS else TWO_CLASS_POLICY_M
    binned = result.range_counts is not None
    return PerceptionModel(
        name=name,
        labels=result.labels,
        matrix=result.matrix,
        clearance_m=tuple(policy[label] for label in result.labels),
        description=description,
        counts=result.counts,
        sample=sample,
        prior=prior,
        detection=result.detection,
        detection_bins_m=result.range_bins_m if result.detection is not None else None,
        range_matrices=result.range_matrices,
        range_bins_m=result.range_bins_m if binned else None,
        range_counts=result.range_counts,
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
