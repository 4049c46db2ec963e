"""The perception model: a label set, a confusion matrix over true classes and a label policy."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from navsim.config import TRUE_CLASSES

THREE_WAY_LABELS: tuple[str, ...] = ("id", "ood", "bg")
TWO_CLASS_LABELS: tuple[str, ...] = ("object", "none")

THREE_WAY_POLICY_M: dict[str, float | None] = {"id": 3.0, "ood": 12.0, "bg": None}
"""Paper: approach believed knowns to 3 m, keep 12 m from believed unknowns, fly through bg."""

TWO_CLASS_POLICY_M: dict[str, float | None] = {"object": 12.0, "none": None}
"""Paper: a detector without a background label applies one class-agnostic 12 m standoff."""

ROW_SUM_TOLERANCE = 1e-9

SAMPLING_RULES: tuple[str, ...] = ("fixed", "dirichlet")
"""How an episode gets its matrix: the point estimate, or a draw from the counts' posterior."""

DEFAULT_DIRICHLET_PRIOR = 1.0
"""Concentration added to every count of a row: 1 is the uniform prior over the row simplex."""


@dataclass(frozen=True, eq=False)
class PerceptionModel:
    """How an agent sees: P[true class, label] and what each label makes the planner do.

    Attributes:
        name: the model's name, also the agent's default name.
        labels: the labels the detector can output, in column order.
        matrix: (3, L) row-stochastic matrix; rows are the true classes id, ood, bg.
        clearance_m: per label, the clearance kept from the object's surface in metres, or None
            where the label is traversable (the planner ignores the object).
        description: one line on what the model is.
        provenance: where the numbers come from (a citation with its table, or "assumption: ...").
        counts: optional (3, L) raw counts (detections) the matrix was estimated from.
        sample: "fixed" (every episode uses ``matrix``) or "dirichlet" (each episode draws
            every row from Dirichlet(counts + prior); needs ``counts``).
        prior: the Dirichlet concentration added to every count, > 0; read only when
            ``sample == "dirichlet"``.
        detection: optional (3, K) probability that an object of each true class is detected
            at a draw, per range bin; None: always detected (the paper).
        detection_bins_m: the K + 1 range-bin edges of ``detection`` in metres (centre to
            centre), or None when K = 1 (one probability per class at every range).
        range_matrices: optional (K, 3, L) row-stochastic matrices, one per range bin, that
            the sampler uses instead of ``matrix``; ``matrix`` stays the model's summary over
            all ranges (what recall and macro-F1 report). Not with ``sample = "dirichlet"``.
        range_bins_m: the K + 1 range-bin edges of ``range_matrices`` in metres.
        range_counts: optional (K, 3, L) raw counts ``range_matrices`` was estimated from.

    Range bins are [e0, e1), [e1, e2), ..., [e(K-1), eK] with e0 = 0 and strictly increasing
    edges; the last one must reach the sensing range (``range_coverage_problem``).
    """

    name: str
    labels: tuple[str, ...]
    matrix: np.ndarray
    clearance_m: tuple[float | None, ...]
    description: str = ""
    provenance: str = ""
    counts: np.ndarray | None = field(default=None, repr=False)
    sample: str = "fixed"
    prior: float = DEFAULT_DIRICHLET_PRIOR
    detection: np.ndarray | None = field(default=None, repr=False)
    detection_bins_m: tuple[float, ...] | None = None
    range_matrices: np.ndarray | None = field(default=None, repr=False)
    range_bins_m: tuple[float, ...] | None = None
    range_counts: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        matrix = np.array(self.matrix, dtype=float)
        n_labels = len(self.labels)
        if n_labels < 1 or len(set(self.labels)) != n_labels:
            raise ValueError(f"model {self.name!r}: labels must be distinct, got {self.labels}")
        if matrix.shape != (len(TRUE_CLASSES), n_labels):
            raise ValueError(
                f"model {self.name!r}: matrix must be {len(TRUE_CLASSES)} x {n_labels} "
                f"(true classes x labels), got {matrix.shape}"
            )
        if not np.all(np.isfinite(matrix)) or np.any(matrix < 0):
            raise ValueError(f"model {self.name!r}: matrix entries must be finite and >= 0")
        sums = matrix.sum(axis=1)
        if np.any(np.abs(sums - 1.0) > ROW_SUM_TOLERANCE):
            raise ValueError(f"model {self.name!r}: rows must sum to 1, got {sums.tolist()}")
        if len(self.clearance_m) != n_labels:
            raise ValueError(f"model {self.name!r}: one clearance per label is needed")
        for label, clearance in zip(self.labels, self.clearance_m, strict=True):
            if clearance is not None and not (math.isfinite(clearance) and clearance >= 0):
                raise ValueError(
                    f"model {self.name!r}: clearance of {label!r} must be >= 0 metres or "
                    f"traversable, got {clearance}"
                )
        if self.sample not in SAMPLING_RULES:
            raise ValueError(
                f"model {self.name!r}: sample must be one of {SAMPLING_RULES}, got {self.sample!r}"
            )
        if not (math.isfinite(self.prior) and self.prior > 0):
            raise ValueError(f"model {self.name!r}: prior must be > 0, got {self.prior}")
        if self.counts is not None:
            counts = np.array(self.counts, dtype=float)
            if counts.shape != matrix.shape:
                raise ValueError(
                    f"model {self.name!r}: counts must have the matrix's shape {matrix.shape}, "
                    f"got {counts.shape}"
                )
            if not np.all(np.isfinite(counts)) or np.any(counts < 0):
                raise ValueError(f"model {self.name!r}: counts must be finite and >= 0")
            counts.setflags(write=False)
            object.__setattr__(self, "counts", counts)
        elif self.sample == "dirichlet":
            raise ValueError(f"model {self.name!r}: sample = 'dirichlet' needs counts")
        matrix.setflags(write=False)
        object.__setattr__(self, "matrix", matrix)
        self._check_detection()
        self._check_range_matrices(n_labels)

    def _check_detection(self) -> None:
        if self.detection is None:
            if self.detection_bins_m is not None:
                raise ValueError(f"model {self.name!r}: detection_bins_m without detection")
            return
        bins = self._bins("detection_bins_m", self.detection_bins_m)
        detection = np.array(self.detection, dtype=float)
        if detection.ndim == 1:
            detection = detection[:, None]
        n_bins = 1 if bins is None else len(bins) - 1
        if detection.shape != (len(TRUE_CLASSES), n_bins):
            raise ValueError(
                f"model {self.name!r}: detection must be {len(TRUE_CLASSES)} x {n_bins} "
                f"(true classes x range bins), got {detection.shape}"
            )
        if not np.all((detection >= 0) & (detection <= 1)):
            raise ValueError(f"model {self.name!r}: detection probabilities must be in [0, 1]")
        detection.setflags(write=False)
        object.__setattr__(self, "detection", detection)
        object.__setattr__(self, "detection_bins_m", bins)

    def _check_range_matrices(self, n_labels: int) -> None:
        if self.range_matrices is None:
            if self.range_bins_m is not None or self.range_counts is not None:
                raise ValueError(
                    f"model {self.name!r}: range_bins_m or range_counts without range_matrices"
                )
            return
        if self.sample != "fixed":
            raise ValueError(
                f"model {self.name!r}: range-binned matrices need sample = 'fixed', "
                f"got {self.sample!r}"
            )
        bins = self._bins("range_bins_m", self.range_bins_m)
        if bins is None:
            raise ValueError(f"model {self.name!r}: range_matrices need range_bins_m")
        shape = (len(bins) - 1, len(TRUE_CLASSES), n_labels)
        matrices = np.array(self.range_matrices, dtype=float)
        if matrices.shape != shape:
            raise ValueError(
                f"model {self.name!r}: range_matrices must be {shape} (bins x true classes x "
                f"labels), got {matrices.shape}"
            )
        if not np.all(np.isfinite(matrices)) or np.any(matrices < 0):
            raise ValueError(f"model {self.name!r}: range_matrices must be finite and >= 0")
        sums = matrices.sum(axis=2)
        if np.any(np.abs(sums - 1.0) > ROW_SUM_TOLERANCE):
            raise ValueError(f"model {self.name!r}: every range-binned row must sum to 1")
        matrices.setflags(write=False)
        object.__setattr__(self, "range_matrices", matrices)
        object.__setattr__(self, "range_bins_m", bins)
        if self.range_counts is not None:
            counts = np.array(self.range_counts, dtype=float)
            if counts.shape != shape or not np.all(np.isfinite(counts)) or np.any(counts < 0):
                raise ValueError(
                    f"model {self.name!r}: range_counts must be finite, >= 0 and {shape}"
                )
            counts.setflags(write=False)
            object.__setattr__(self, "range_counts", counts)

    def _bins(self, what: str, bins: object) -> tuple[float, ...] | None:
        if bins is None:
            return None
        edges = tuple(float(e) for e in bins)
        problem = bin_edges_problem(edges)
        if problem is not None:
            raise ValueError(f"model {self.name!r}: {what}: {problem}")
        return edges

    @property
    def clearance_array(self) -> np.ndarray:
        """(L,) clearances in metres, NaN for traversable labels."""
        return np.array([np.nan if c is None else c for c in self.clearance_m], dtype=float)

    def row(self, true_class: str) -> np.ndarray:
        """The label distribution of objects of one true class."""
        return self.matrix[TRUE_CLASSES.index(true_class)]


def three_way(
    name: str,
    matrix: np.ndarray,
    *,
    description: str = "",
    provenance: str = "",
    counts: np.ndarray | None = None,
    sample: str = "fixed",
    prior: float = DEFAULT_DIRICHLET_PRIOR,
) -> PerceptionModel:
    """A three-way (id/ood/bg) model under the paper's policy."""
    return PerceptionModel(
        name=name,
        labels=THREE_WAY_LABELS,
        matrix=matrix,
        clearance_m=tuple(THREE_WAY_POLICY_M[label] for label in THREE_WAY_LABELS),
        description=description,
        provenance=provenance,
        counts=counts,
        sample=sample,
        prior=prior,
    )


def two_class(
    name: str,
    matrix: np.ndarray,
    *,
    description: str = "",
    provenance: str = "",
    counts: np.ndarray | None = None,
    sample: str = "fixed",
    prior: float = DEFAULT_DIRICHLET_PRIOR,
) -> PerceptionModel:
    """A two-class (object/none) model under the paper's class-agnostic 12 m policy."""
    return PerceptionModel(
        name=name,
        labels=TWO_CLASS_LABELS,
        matrix=matrix,
        clearance_m=tuple(TWO_CLASS_POLICY_M[label] for label in TWO_CLASS_LABELS),
        description=description,
        provenance=provenance,
        counts=counts,
        sample=sample,
        prior=prior,
    )


def oracle() -> PerceptionModel:
    """The perfect three-way detector: every object gets its true label."""
    return three_way(
        "oracle",
        np.eye(3),
        description="perfect three-way perception (identity matrix), the upper bound",
        provenance="definition: identity confusion matrix",
    )


def bin_edges_problem(edges: tuple[float, ...] | list) -> str | None:
    """What is wrong with a list of range-bin edges in metres, or None when it is usable.

    Usable edges are at least two finite numbers, the first 0, strictly increasing.
    """
    if len(edges) < 2:
        return f"{len(edges)} edges, expected at least 2 (bins [e0, e1), ..., [e(K-1), eK])"
    if not all(math.isfinite(e) for e in edges):
        return "expected finite edges in metres"
    if edges[0] != 0:
        return f"first edge {edges[0]:g}, expected 0 (bins start at the drone)"
    for lower, upper in zip(edges, edges[1:]):
        if not upper > lower:
            return f"edge {upper:g} follows {lower:g}, expected strictly increasing edges"
    return None


def range_bin(edges: tuple[float, ...], distance_m: float) -> int:
    """The bin of ``distance_m`` among ``edges``: k where e_k <= d < e_(k+1), the last closed.

    A distance beyond the last edge (which ``range_coverage_problem`` rules out within the
    sensing range) falls in the last bin.
    """
    k = 0
    last = len(edges) - 2
    while k < last and distance_m >= edges[k + 1]:
        k += 1
    return k


def range_coverage_problem(model: PerceptionModel, range_m: float) -> str | None:
    """Why ``model``'s range bins do not cover a sensor of ``range_m`` metres, or None.

    Every object within range must fall into a bin: the last edge must be >= the range.
    """
    for what, edges in (
        ("[detection] range_bins_m", model.detection_bins_m),
        ("[rows_by_range] range_bins_m", model.range_bins_m),
    ):
        if edges is not None and edges[-1] < range_m:
            return (
                f"model {model.name!r}: {what} end at {edges[-1]:g} m, below the sensing range "
                f"perception.range_m = {range_m:g} m, expected the last edge >= the range"
            )
    return None


BUILTIN_MODELS = {"oracle": oracle}
"""Models available by name without a file."""


def episode_matrix(model: PerceptionModel, rng: np.random.Generator) -> np.ndarray:
    """The confusion matrix one episode samples labels from.

    A fixed model returns its matrix and leaves ``rng`` untouched. A ``"dirichlet"`` model draws
    each row, in true-class order, from Dirichlet(counts + prior), the posterior of a
    multinomial row under a symmetric Dirichlet(prior) prior; its mean is
    (counts + prior) / (row total + L * prior) and its spread shrinks as the counts grow, so a
    sweep shows how much of an outcome difference comes from too few labelled detections.

    Args:
        model: the agent's perception model.
        rng: the episode's own stream (``navsim.seeding.episode_rng``).

    Returns:
        (3, L) row-stochastic matrix, read-only.
    """
    if model.sample == "fixed":
        return model.matrix
    matrix = np.vstack([rng.dirichlet(row + model.prior) for row in model.counts])
    matrix /= matrix.sum(axis=1, keepdims=True)
    matrix.setflags(write=False)
    return matrix


CORRECT_LABEL: dict[tuple[str, ...], dict[str, str]] = {
    THREE_WAY_LABELS: {"id": "id", "ood": "ood", "bg": "bg"},
    TWO_CLASS_LABELS: {"id": "object", "ood": "object", "bg": "none"},
}
"""Per label set, the label a perfect detector gives each true class."""


def _correct_columns(model: PerceptionModel) -> list[int]:
    for labels, correct in CORRECT_LABEL.items():
        if set(model.labels) == set(labels):
            return [model.labels.index(correct[c]) for c in TRUE_CLASSES]
    raise ValueError(f"model {model.name!r}: no correct label is defined for {model.labels}")


def class_recall(model: PerceptionModel) -> np.ndarray:
    """(3,) per true class, the probability of its correct label (two-class: id, ood -> object)."""
    columns = _correct_columns(model)
    return np.array([model.matrix[i, j] for i, j in enumerate(columns)])


def macro_f1(model: PerceptionModel) -> float:
    """Macro-F1 over the labels when the true classes occur in equal shares.

    A published macro-F1 is computed over its benchmark's class shares and differs from this
    one; with equal shares the number depends on the matrix alone. For a two-class model the
    true classes are grouped by their correct label (id and ood are both "object").
    """
    columns = _correct_columns(model)
    joint = model.matrix / len(TRUE_CLASSES)
    scores = []
    for j in range(len(model.labels)):
        truly = [i for i, c in enumerate(columns) if c == j]
        hits = joint[truly, j].sum()
        precision = hits / joint[:, j].sum() if joint[:, j].sum() > 0 else 0.0
        recall = hits / joint[truly].sum()
        scores.append(0.0 if hits == 0 else 2 * precision * recall / (precision + recall))
    return float(np.mean(scores))
