"""First-mistake splitting: flights that take the right label, or one mistake, for the drawn.

Every label draw of an episode (a detected object due a draw and not keeping its label) is
numbered in draw order. Decomposed by its first mistake among them, an event's probability is

    P(event) = W f(spine) + sum_b W_b sum_{l wrong for b} P_b(l) f(b, l),

where the *spine* is the flight in which every label draw takes the right label
(``right_labels``: the true class's own, or for a two-class model ``object`` / ``none``),
W = prod_b P_b(right) over its draws, W_b = prod_{b' < b} P_b'(right), and the *branch*
(b, l) follows the spine to its draw b (the same flight up to there: the same numbers from the
same streams, the same right labels), takes the mistake l there, and from then on draws every
label from the model. f is the event's indicator. ``navsim.study.estimate`` (method
``split``) flies the spine and a random share of the branches, chosen from what the spine
logged of each draw (its true class, and how close the object's true zone was to the drone and
to the path being flown), and weighs each branch by one over the chance it was chosen: an
unbiased estimate whose terms carry the model's small mistake probabilities as factors
instead of waiting for them to happen.

A ``Split`` makes one such flight. Each label is still drawn from the object's stream (the
same number is used whatever label is taken), so the streams stay aligned; detection draws
and keep decisions stay the model's. After its mistake a branch reads every number of every
stream shifted by its own ``shift`` (u + shift, modulo 1): still independent uniforms, so its
continuation is the model's, but not the same continuation in every branch of a seed (which
would let one later mistake of the streams decide all of them at once). ``log_weight`` sums
log P of the labels taken in place of the drawn ones: log W for the spine, log (W_b P_b(l))
for a branch.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SPLIT_LOG = 4096
"""The most label draws a spine logs (an episode with more is refused: ``Split.overflow``)."""


def plan_gaps(centres_m: np.ndarray, offsets_m: np.ndarray, waypoints_m: np.ndarray) -> np.ndarray:
    """(N,) how close the path comes to each object's zone, metres.

    The distance of each centre (N, 3) to the polyline ``waypoints_m`` (K, 3) (a point when
    K = 1), less ``offsets_m`` (N,): the object's radius and true zone. Negative where the
    path runs into the zone.
    """
    centres = np.asarray(centres_m, dtype=float).reshape(-1, 3)
    points = np.asarray(waypoints_m, dtype=float).reshape(-1, 3)
    a = points[:-1] if len(points) > 1 else points
    ab = (points[1:] if len(points) > 1 else points) - a
    length2 = np.einsum("kj,kj->k", ab, ab)
    offset = centres[:, None, :] - a[None, :, :]  # (N, K, 3)
    along = np.einsum("nkj,kj->nk", offset, ab) / np.where(length2 > 0, length2, 1.0)
    nearest = a[None] + np.clip(along, 0.0, 1.0)[..., None] * ab[None]
    distance = np.sqrt(((centres[:, None, :] - nearest) ** 2).sum(axis=2)).min(axis=1)
    return distance - np.asarray(offsets_m, dtype=float)


@dataclass
class Split:
    """One flight of the splitting estimator, and what it took and logged.

    Attributes:
        target: the label draw (in draw order, from 0) that takes the mistake ``label``;
            -1 for the spine (every label draw takes the right label).
        label: the mistake's label index (a branch), or -1.
        shift: in [0, 1), added (modulo 1) to every number drawn after the mistake.
        log_weight: sum of log P of the labels taken in place of the drawn ones (natural log).
        count: label draws made so far.
        overflow: more label draws than ``SPLIT_LOG`` were made before the target.
        classes: (SPLIT_LOG,) per label draw before the target, the object's true class.
        zone_gaps: (SPLIT_LOG,) the drone's distance to the object's true zone at the draw
            (centre to centre, less radius and zone; background: its surface), metres.
        plan_gaps: (SPLIT_LOG,) how close the path being flown came to that zone
            (``plan_gaps``; the straight line from start to goal before the first plan).
        aheads: (SPLIT_LOG,) the cosine between the sensor's heading and the direction to the
            object's centre (1: dead ahead; 0 where the sampler was given no heading).
    """

    target: int = -1
    label: int = -1
    shift: float = 0.0
    log_weight: float = 0.0
    count: int = 0
    overflow: bool = False
    classes: np.ndarray = field(default_factory=lambda: np.full(SPLIT_LOG, -1, np.int64))
    zone_gaps: np.ndarray = field(default_factory=lambda: np.full(SPLIT_LOG, np.nan))
    plan_gaps: np.ndarray = field(default_factory=lambda: np.full(SPLIT_LOG, np.nan))
    aheads: np.ndarray = field(default_factory=lambda: np.full(SPLIT_LOG, np.nan))

    @property
    def logged(self) -> int:
        """How many label draws were logged (those before the target)."""
        return min(self.count if self.target < 0 else self.target, SPLIT_LOG)


class SplitDraws:
    """The sampler's side of a ``Split``: the labels it takes, and its log.

    Args:
        split: the flight, whose outputs this fills.
        matrix: (3, L) P, the episode's matrix.
        right: per true class, the label that is right for it.
        offsets_m: (N,) each object's radius plus true zone (0 for background).
    """

    def __init__(
        self, split: Split, matrix: np.ndarray, right: tuple[int, ...], offsets_m: np.ndarray
    ) -> None:
        self.split = split
        with np.errstate(divide="ignore"):
            self.log_p = np.log(np.asarray(matrix, dtype=np.float64))
        self.right = np.asarray(right, dtype=np.int64)
        self.offsets_m = np.asarray(offsets_m, dtype=np.float64)
        self.object_plan_gaps = np.zeros(len(self.offsets_m))
        self.state = np.array([1, split.target, split.label, split.count, split.overflow],
                              dtype=np.int64)  # fmt: skip
        self.weight = np.array([split.log_weight, split.shift])
        self.kernel = (
            self.state, self.weight, self.log_p, self.right, split.classes, split.zone_gaps,
            split.plan_gaps, split.aheads, self.offsets_m, self.object_plan_gaps,
        )  # fmt: skip

    def follow(self, centres_m: np.ndarray, waypoints_m: np.ndarray) -> None:
        """Take each object's plan gap from the path now flown."""
        self.object_plan_gaps[:] = plan_gaps(centres_m, self.offsets_m, waypoints_m)

    def take(self, i: int, true_class: int, label: int, distance_m: float, ahead: float) -> int:
        """The label draw ``label`` of object ``i``, replaced.

        ``distance_m``: from the drone's centre to the object's; ``ahead``: the cosine between
        the heading and the direction to it.
        """
        state, split = self.state, self.split
        j, target = int(state[3]), int(state[1])
        if target < 0 or j < target:
            if j < SPLIT_LOG:
                split.classes[j] = true_class
                split.zone_gaps[j] = distance_m - self.offsets_m[i]
                split.plan_gaps[j] = self.object_plan_gaps[i]
                split.aheads[j] = ahead
            else:
                state[4] = 1
            label = int(self.right[true_class])
            self.weight[0] += self.log_p[true_class, label]
        elif j == target:
            label = int(state[2])
            self.weight[0] += self.log_p[true_class, label]
        state[3] = j + 1
        return label

    def continued(self, u: float) -> float:
        """A stream's number ``u`` as the flight reads it: shifted after the mistake."""
        state = self.state
        if 0 <= state[1] < state[3]:
            u += float(self.weight[1])
            if u >= 1.0:
                u -= 1.0
        return u

    def push(self) -> None:
        """Copy the count, the overflow and the weight into the ``Split``."""
        self.split.count, self.split.overflow = int(self.state[3]), bool(self.state[4])
        self.split.log_weight = float(self.weight[0])


NO_SPLIT = (
    np.zeros(5, dtype=np.int64), np.zeros(2), np.zeros((3, 0)), np.zeros(3, dtype=np.int64),
    np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0),
    np.zeros(0),
)  # fmt: skip
"""The compiled sampler's split argument when it makes no splitting flight (state[0] = 0)."""
