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
        counts: optional (3, L) raw counts the matrix was estimated from.
    """

    name: str
    labels: tuple[str, ...]
    matrix: np.ndarray
    clearance_m: tuple[float | None, ...]
    description: str = ""
    provenance: str = ""
    counts: np.ndarray | None = field(default=None, repr=False)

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
        for label, clearance in zip(self.labels, self.clearance_m):
            if clearance is not None and not (math.isfinite(clearance) and clearance >= 0):
                raise ValueError(
                    f"model {self.name!r}: clearance of {label!r} must be >= 0 metres or "
                    f"traversable, got {clearance}"
                )
        matrix.setflags(write=False)
        object.__setattr__(self, "matrix", matrix)

    @property
    def clearance_array(self) -> np.ndarray:
        """(L,) clearances in metres, NaN for traversable labels."""
        return np.array([np.nan if c is None else c for c in self.clearance_m], dtype=float)

    def row(self, true_class: str) -> np.ndarray:
        """The label distribution of objects of one true class."""
        return self.matrix[TRUE_CLASSES.index(true_class)]


def three_way(
    name: str, matrix: np.ndarray, *, description: str = "", provenance: str = ""
) -> PerceptionModel:
    """A three-way (id/ood/bg) model under the paper's policy."""
    return PerceptionModel(
        name=name,
        labels=THREE_WAY_LABELS,
        matrix=matrix,
        clearance_m=tuple(THREE_WAY_POLICY_M[label] for label in THREE_WAY_LABELS),
        description=description,
        provenance=provenance,
    )


def two_class(
    name: str, matrix: np.ndarray, *, description: str = "", provenance: str = ""
) -> PerceptionModel:
    """A two-class (object/none) model under the paper's class-agnostic 12 m policy."""
    return PerceptionModel(
        name=name,
        labels=TWO_CLASS_LABELS,
        matrix=matrix,
        clearance_m=tuple(TWO_CLASS_POLICY_M[label] for label in TWO_CLASS_LABELS),
        description=description,
        provenance=provenance,
    )


def oracle() -> PerceptionModel:
    """The perfect three-way detector: every object gets its true label."""
    return three_way(
        "oracle",
        np.eye(3),
        description="perfect three-way perception (identity matrix), the upper bound",
        provenance="definition: identity confusion matrix",
    )


BUILTIN_MODELS = {"oracle": oracle}
"""Models available by name without a file."""


def episode_matrix(model: PerceptionModel, rng: np.random.Generator) -> np.ndarray:
    """The confusion matrix one episode samples labels from.

    A fixed model returns its matrix; ``rng`` is the episode's own stream, reserved for models
    whose matrix is itself uncertain.
    """
    del rng
    return model.matrix
