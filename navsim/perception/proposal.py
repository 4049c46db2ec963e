"""Importance sampling of perception: draw an episode's mistakes from a proposal, and weigh it.

An episode's perception is a sequence of random draws from known distributions: per due draw
of an object, whether it is detected (P(detected) by true class and range bin), and which label
it gets (the confusion-matrix row of its true class, or of its range bin). A ``Tilt`` replaces
those distributions by a proposal Q (another model of the same labels) and accumulates, over
every draw it tilts, ``log P(outcome) - log Q(outcome)``: the episode's log likelihood ratio.
An estimate that weighs each episode's event indicator by ``exp(log_weight)`` is unbiased for
the nominal probability (``navsim.study.estimate``). Worlds and keep decisions
(``perception.redraw_keep_probability``) stay nominal.

A draw is tilted only where Q differs from P, and optionally only for objects within
``within_m`` of the drone (a state-dependent proposal: the draws far away seldom decide the
event, and each tilted draw adds variance to the weight). Q must be positive wherever P is (an
outcome P allows must stay possible), and P(detected) = 1 or 0 must stay so, which keeps the
random streams aligned: Q = P draws exactly the labels P does, with a weight of exactly 1.
A ``nominal`` tilt draws from P but still adds up log P - log Q over the draws Q would have
tilted, which a defensive mixture of P and Q needs for the episodes it draws from P.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from navsim.config import TRUE_CLASSES
from navsim.perception.model import PerceptionModel


class ProposalError(ValueError):
    """A proposal that cannot tilt this model; the message is one line naming the field."""


@dataclass
class Tilt:
    """A proposal for one episode's draws, and what they weigh (filled as the episode flies).

    Attributes:
        matrix: (3, L) Q's rows, or None to draw labels from P.
        range_matrices: (K, 3, L) Q's range-binned rows (the model's bins), or None.
        detection: (3, K) Q's detection probabilities (the model's bins), or None.
        within_m: tilt only the draws of objects at most this far from the drone (metres).
        once: stop tilting after the first tilted draw that errs (a miss, or a label other
            than the true class's own: ``right_labels``): from then on every draw is P's.
            The proposal still depends only on what was drawn before, so the weight stays
            exact; it spends the tilt on the one mistake an event usually needs.
        nominal: draw from P after all, still adding log P - log Q of the draws Q would have
            tilted (the model's component of a defensive mixture, ``navsim.study.estimate``).
        log_weight: sum over tilted draws of log P - log Q (natural log).
        tilted: the number of draws made from Q where Q differs from P.
        counts: (3, L) label draws made from Q, by true class and label.
    """

    matrix: np.ndarray | None
    range_matrices: np.ndarray | None = None
    detection: np.ndarray | None = None
    within_m: float = math.inf
    once: bool = False
    nominal: bool = False
    log_weight: float = 0.0
    tilted: int = 0
    counts: np.ndarray | None = field(default=None, repr=False)
    stopped: bool = False

    def fresh(self) -> Tilt:
        """The same proposal with nothing drawn yet (one per episode)."""
        return Tilt(self.matrix, self.range_matrices, self.detection, self.within_m, self.once)

    def drawing(self, *, nominal: bool) -> Tilt:
        """A fresh copy that draws from P (``nominal``) or from Q."""
        out = self.fresh()
        out.nominal = nominal
        return out

    def tilts(self, distance_m: float) -> bool:
        """Whether the next draw of an object ``distance_m`` from the drone is tilted."""
        return not self.stopped and distance_m <= self.within_m


def proposal_problem(nominal: PerceptionModel, proposal: PerceptionModel) -> str | None:
    """Why ``proposal`` cannot tilt ``nominal`` (``FIELD: what, expected what``), or None."""
    if tuple(proposal.labels) != tuple(nominal.labels):
        return (
            f"labels: {list(proposal.labels)}, expected the model's labels "
            f"{list(nominal.labels)} in the same order"
        )
    if nominal.sample != "fixed":
        return (
            f"sample: the model {nominal.name!r} draws its matrix per episode "
            '(sample = "dirichlet"), expected a fixed model to tilt'
        )
    pairs = [("rows", nominal.matrix, proposal.matrix)]
    if nominal.range_matrices is not None:
        if proposal.range_matrices is None or proposal.range_bins_m != nominal.range_bins_m:
            return (
                "rows_by_range: expected the model's range bins "
                f"{list(nominal.range_bins_m)} with one row per bin"
            )
        for k in range(len(nominal.range_matrices)):
            pairs.append(
                (f"rows_by_range[{k}]", nominal.range_matrices[k], proposal.range_matrices[k])
            )
    for where, p, q in pairs:
        for i, j in zip(*np.nonzero((p > 0) & (q <= 0)), strict=True):
            return (
                f"{where}.{TRUE_CLASSES[i]}[{nominal.labels[j]}]: 0, expected a probability "
                f"> 0 where the model's is {p[i, j]:.6g} (an outcome the model allows must stay "
                "possible)"
            )
    if proposal.detection is not None:
        if nominal.detection is None or proposal.detection_bins_m != nominal.detection_bins_m:
            return "detection: expected the model's [detection] table's range bins, or none"
        p, q = nominal.detection, proposal.detection
        bad = (
            ((p > 0) & (p < 1) & ((q <= 0) | (q >= 1)))
            | ((p == 1) & (q != 1))
            | ((p == 0) & (q != 0))
        )
        for i, k in zip(*np.nonzero(bad), strict=True):
            return (
                f"detection.{TRUE_CLASSES[i]}[{k}]: {q[i, k]:.6g}, expected a probability in "
                f"(0, 1) where the model's is {p[i, k]:.6g} in (0, 1), and equal to it where "
                "that is 0 or 1"
            )
    return None


def tilt_for(
    nominal: PerceptionModel,
    proposal: PerceptionModel,
    *,
    within_m: float = math.inf,
    once: bool = False,
) -> Tilt:
    """The ``Tilt`` that draws ``nominal``'s perception from ``proposal``.

    Raises:
        ProposalError: ``proposal_problem`` found one.
    """
    problem = proposal_problem(nominal, proposal)
    if problem is not None:
        raise ProposalError(problem)
    detection = None if proposal.detection is None else np.asarray(proposal.detection, float)
    return Tilt(
        matrix=np.asarray(proposal.matrix, dtype=float),
        range_matrices=None
        if nominal.range_matrices is None
        else np.asarray(proposal.range_matrices, dtype=float),
        detection=detection,
        within_m=within_m,
        once=once,
    )


class TiltedDraws:
    """The sampler's side of a ``Tilt``: Q's rows ready to draw from, and the log ratios.

    Args:
        tilt: the proposal, whose outputs this fills.
        matrix: (3, L) P, the episode's matrix.
        model: the nominal model (its range-binned rows and detection table).
    """

    def __init__(self, tilt: Tilt, matrix: np.ndarray, model: PerceptionModel | None) -> None:
        self.tilt = tilt
        p_rows = np.asarray(matrix, dtype=float)
        q_rows = p_rows if tilt.matrix is None else tilt.matrix
        tilt.counts = np.zeros(p_rows.shape, dtype=np.int64)
        self.rows = _cumulative(p_rows if tilt.nominal else q_rows)
        self.log_ratio = _log_ratio(p_rows, q_rows)
        self.right = list(right_of(None if model is None else model.labels, p_rows))
        self.range_rows = self.range_log_ratio = None
        if model is not None and model.range_matrices is not None:
            q = model.range_matrices if tilt.range_matrices is None else tilt.range_matrices
            self.range_rows = [
                _cumulative(m) for m in (model.range_matrices if tilt.nominal else q)
            ]
            self.range_log_ratio = [
                _log_ratio(p, qk) for p, qk in zip(model.range_matrices, q, strict=True)
            ]
        self.detection = None
        self.hit_log_ratio = self.miss_log_ratio = None
        if model is not None and model.detection is not None:
            p = np.asarray(model.detection, dtype=float)
            q = p if tilt.detection is None else tilt.detection
            self.detection = (p if tilt.nominal else q).tolist()
            with np.errstate(divide="ignore", invalid="ignore"):
                self.hit_log_ratio = np.where(p == q, 0.0, np.log(p) - np.log(q)).tolist()
                self.miss_log_ratio = np.where(p == q, 0.0, np.log1p(-p) - np.log1p(-q)).tolist()
        self.kernel = self._kernel_tables(p_rows.shape)

    def _kernel_tables(self, shape: tuple[int, int]) -> tuple:
        """The tables and state a compiled sampler draws with (``kernel_tables``' layout)."""
        tilt = self.tilt
        state = np.array([tilt.log_weight])
        counts = np.array([tilt.tilted, tilt.stopped], dtype=np.int64)
        tables = kernel_tables(
            self.rows, self.log_ratio, self.range_rows, self.range_log_ratio, self.detection,
            self.hit_log_ratio, self.miss_log_ratio, shape,
        )  # fmt: skip
        flags = np.array([1, tilt.once], dtype=np.int64)
        return (flags, tilt.within_m, state, counts, tilt.counts, np.asarray(self.right), *tables)

    def push(self) -> None:
        """Copy what compiled draws added (weight, tilted count, stop) into the ``Tilt``."""
        _, _, state, counts, *_ = self.kernel
        self.tilt.log_weight = float(state[0])
        self.tilt.tilted, self.tilt.stopped = int(counts[0]), bool(counts[1])

    def detected(self, true_class: int, k: int, u: float) -> bool:
        """Whether the draw ``u`` is a detection under Q; its log ratio added."""
        hit = u < self.detection[true_class][k]
        ratio = (self.hit_log_ratio if hit else self.miss_log_ratio)[true_class][k]
        if ratio != 0.0:
            self.tilt.log_weight += ratio
            self.tilt.tilted += 1
        if not hit and self.tilt.once:
            self.tilt.stopped = True
        return hit

    def label(self, true_class: int, k: int | None, u: float) -> int:
        """The label the draw ``u`` gives under Q (bin ``k``, or None: no bins); ratio added."""
        if k is None:
            row, ratios = self.rows[true_class], self.log_ratio[true_class]
        else:
            row, ratios = self.range_rows[k][true_class], self.range_log_ratio[k][true_class]
        label = len(row) - 1
        for j, edge in enumerate(row):
            if u < edge:
                label = j
                break
        if ratios[label] != 0.0:
            self.tilt.log_weight += ratios[label]
            self.tilt.tilted += 1
        self.tilt.counts[true_class, label] += 1
        if self.tilt.once and label != self.right[true_class]:
            self.tilt.stopped = True
        return label


def kernel_tables(rows, log_ratio, range_rows, range_log_ratio, detection, hit, miss,
                  shape) -> tuple:  # fmt: skip
    """A proposal's tables as the compiled sampler takes them (empty where it has none).

    (cumulative rows drawn from (3, L), their log ratios, per range bin both (B, 3, L),
    detection probabilities drawn from (3, K), log ratios of a hit and of a miss (3, K)).
    """
    three, labels = shape
    ranged = range_rows is not None
    return (
        np.asarray(rows, dtype=np.float64),
        np.asarray(log_ratio, dtype=np.float64),
        np.asarray(range_rows if ranged else np.zeros((0, three, labels)), dtype=np.float64),
        np.asarray(range_log_ratio if ranged else np.zeros((0, three, labels)), np.float64),
        np.asarray(detection if detection is not None else np.zeros((three, 0)), np.float64),
        np.asarray(hit if hit is not None else np.zeros((three, 0)), dtype=np.float64),
        np.asarray(miss if miss is not None else np.zeros((three, 0)), dtype=np.float64),
    )


NO_TILT = (
    np.zeros(2, dtype=np.int64), math.inf, np.zeros(1), np.zeros(2, dtype=np.int64),
    np.zeros((3, 0), dtype=np.int64), np.zeros(3, dtype=np.int64),
    *kernel_tables(np.zeros((3, 0)), np.zeros((3, 0)), None, None, None, None, None, (3, 0)),
)  # fmt: skip
"""The compiled sampler's proposal argument when it draws from the model (flags[0] = 0)."""


def right_labels(labels: tuple[str, ...]) -> tuple[int, ...] | None:
    """Per true class (id, ood, bg), the index of the label that is right for it.

    Three-way: the label of the same name; two-class: ``object`` for id and ood, ``none`` for
    bg. None for another label set.
    """
    names = {"object": ("id", "ood"), "none": ("bg",)} if "object" in labels else None
    out = []
    for true_class in TRUE_CLASSES:
        if names is None:
            if true_class not in labels:
                return None
            out.append(labels.index(true_class))
        else:
            out.append(next(labels.index(k) for k, v in names.items() if true_class in v))
    return tuple(out)


def right_of(labels: tuple[str, ...] | None, matrix: np.ndarray) -> tuple[int, ...]:
    """Per true class, its right label: ``right_labels``, else each row's likeliest label."""
    right = None if labels is None else right_labels(labels)
    return right if right else tuple(np.argmax(np.asarray(matrix), axis=1).tolist())


def _cumulative(rows: np.ndarray) -> list[list[float]]:
    return [row.tolist() for row in np.cumsum(np.asarray(rows, dtype=float), axis=1)]


def _log_ratio(p: np.ndarray, q: np.ndarray) -> list[list[float]]:
    """Log P - log Q per cell: 0 where they are equal, -inf where P is 0 and Q is not."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(p == q, 0.0, np.log(p) - np.log(q))
    return ratio.tolist()
