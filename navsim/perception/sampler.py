"""Label sampling with viewpoint persistence: what the drone believes about each object.

An object within range gets a label drawn from its true class's row of the confusion matrix.
The label is redrawn only once the drone has moved at least ``redraw_distance_m`` from, or the
bearing from the object to the drone has turned at least ``redraw_angle_deg`` since, the
position of the last draw. Each object draws from its own stream keyed by (seed, N, agent,
object index), so a label sequence depends on nothing but the drone's own trajectory.

Beyond the paper, each opt-in and off by default:

- **Field of view and occlusion** (``perception.fov_deg``, ``perception.occlusion``; geometry
  in ``navsim.perception.sight``). An object whose draw is due but which is out of view or
  hidden is not observed: nothing is drawn, nothing changes, and it stays due, so it is drawn
  at the first control step it comes into sight.
- **Detection probability** (the model's [detection] table, per true class and range bin).
  At a due draw the object is first detected with that probability; a missed object yields no
  observation, and the belief keeps what it had (its remembered label, or unseen). A miss
  counts as a draw for persistence: the object is due again only after the viewpoint has
  changed by the same 5 m / 25 degrees. That is what a real detector does under the paper's
  own argument for persistence: frames from nearly the same viewpoint are nearly the same
  image, so a detector that misses an object in one misses it in the next; redrawing the
  detection every 0.2 s from a standing drone would instead make any detection rate above
  zero look like certain detection within a second, and would let a hovering drone see
  without moving.
- **Range-binned matrices** (the model's [rows_by_range]): the label is drawn from the row of
  the bin the object's distance falls in at the draw.
- **Correlated errors** (``perception.redraw_keep_probability`` k): at a due draw of an
  object that has a label, the label is kept with probability k, otherwise drawn afresh.

The random numbers of one draw come from the object's own stream in a fixed order: the
detection (only when P(detected) < 1 in that class and bin), the keep decision (only when
0 < k < 1 and the object has a label), then the label (unless kept). With every option at its
default no extra number is drawn, so episodes are bit-identical to the paper's sampler; a
detection table of ones is the same as none.

An object's numbers are taken from its stream ``UNIFORMS_AHEAD`` at a time (the same sequence
as one call each), so that the sensor perceives in one compiled call (``_perceive``), with
every option above, from the model or from a proposal; ``compiled=False`` draws the same
numbers in Python.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from navsim.config import PerceptionConfig
from navsim.perception.model import PerceptionModel, range_bin, range_coverage_problem
from navsim.perception.proposal import NO_TILT, Tilt, TiltedDraws, right_of
from navsim.perception.sight import SightTest, _in_sight, occluders
from navsim.perception.split import NO_SPLIT, Split, SplitDraws
from navsim.seeding import object_rng
from navsim.spatial import near_point
from navsim.world import World

UNSEEN = -1
"""Belief label of an object that has never been in range."""

UNIFORMS_AHEAD = 16
"""Numbers taken from an object's stream at a time (a speed choice: the sequence is the same)."""

_PER_DRAW = 3
"""The most numbers one due draw takes: the detection, the keep decision, the label."""

_NONE = np.empty(0, dtype=np.int64)
_NONE.setflags(write=False)


class LabelSampler:
    """The belief of one agent in one episode: a label per object, or UNSEEN.

    Args:
        world: the ground truth; classes and centres are read (and radii, for occlusion).
        matrix: (3, L) row-stochastic confusion matrix for this episode.
        config: range, persistence, field of view, occlusion and keep probability.
        seed: the episode seed.
        agent: the agent's name (keys the per-object streams).
        model: the agent's model, for its detection table and range-binned matrices (None:
            neither, the paper's sensor).
        tilt: draw from this proposal instead and fill in its weight
            (``navsim.perception.proposal``); None (default) draws from the model.
        split: take the labels of this splitting flight instead of those drawn
            (``navsim.perception.split``); not with ``tilt``.
        compiled: perceive in one compiled call; False: in Python, the same draws.

    Attributes:
        labels: (n,) the believed label index per object, or UNSEEN.
        draws: labels drawn so far (detected observations, kept labels included).
        changes: belief changes so far.
        misses: (n,) per object, the draws at which it was not detected.
        drawn: objects whose label was drawn at the last ``perceive`` (detected).
        missed: objects due, in sight and not detected at the last ``perceive``.

    Raises:
        ValueError: when the model's range bins do not reach ``config.range_m``, or both
            ``tilt`` and ``split`` are given.
    """

    def __init__(
        self,
        world: World,
        matrix: np.ndarray,
        config: PerceptionConfig,
        *,
        seed: int,
        agent: str,
        model: PerceptionModel | None = None,
        tilt: Tilt | None = None,
        split: Split | None = None,
        compiled: bool = True,
    ) -> None:
        self._centres = np.ascontiguousarray(world.centres_m, dtype=np.float64).reshape(-1, 3)
        self._radii = np.asarray(world.radii_m, dtype=np.float64)
        surface = config.range_to == "surface"
        self._reach_m = self._radii.copy() if surface else np.zeros(len(self._radii))
        self._widest_m = config.range_m + (
            float(self._reach_m.max()) if surface and len(self._radii) else 0.0
        )
        self._index = world.index
        self._class_list = world.classes.tolist()
        self._cumulative = np.cumsum(np.asarray(matrix, dtype=float), axis=1)
        self._n_labels = self._cumulative.shape[1]
        self._rows = [row.tolist() for row in self._cumulative]
        self._config = config
        self._cos_redraw = math.cos(math.radians(config.redraw_angle_deg))
        self._in_sight = None
        if config.fov_deg < 360 or config.occlusion:
            self._in_sight = SightTest(
                self._centres,
                self._radii,
                occluders(world),
                fov_deg=config.fov_deg,
                occlusion=config.occlusion,
                index=world.index,
            )
        self._keep = config.redraw_keep_probability
        self._detection, self._detection_bins = None, None
        self._range_rows, self._range_bins = None, None
        if model is not None:
            problem = range_coverage_problem(model, config.range_m)
            if problem is not None:
                raise ValueError(problem)
            if model.detection is not None:
                self._detection = model.detection.tolist()
                self._detection_bins = model.detection_bins_m
            if model.range_matrices is not None:
                self._range_rows = [
                    [row.tolist() for row in np.cumsum(bin_matrix, axis=1)]
                    for bin_matrix in model.range_matrices
                ]
                self._range_bins = model.range_bins_m
        self._tilted = None if tilt is None else TiltedDraws(tilt, matrix, model)
        self._split = None
        if split is not None:
            if tilt is not None:
                raise ValueError("a splitting flight draws from the model: expected no tilt")
            n_labels = np.shape(matrix)[1]
            right = right_of(None if model is None else model.labels, matrix)
            offsets = self._radii + np.nan_to_num(np.asarray(world.zones_m, float), nan=0.0)
            self._split = SplitDraws(split, matrix, right, offsets)
            if not (-1 <= split.label < n_labels):
                raise ValueError(f"split.label: {split.label}, expected a label index")
        self._seed = seed
        self._agent = agent
        n = world.n_objects
        self.labels = np.full(n, UNSEEN, dtype=np.int64)
        self._last_draw_m = np.full((n, 3), np.nan)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._uniforms = np.empty((n, UNIFORMS_AHEAD))
        self._used = np.full(n, UNIFORMS_AHEAD, dtype=np.int64)  # numbers used of each row
        self._compiled = compiled
        self._heading: np.ndarray | None = None  # the last perceive's (Python draws)
        if self._compiled:
            self._tables = _kernel_tables(world, self._cumulative, model)
            self._tilt_tables = (
                *(NO_TILT if self._tilted is None else self._tilted.kernel),
                *(NO_SPLIT if self._split is None else self._split.kernel),
            )
            self._sight_tables = _sight_tables(self._in_sight, self._radii, world.index.arrays)
        self.draws = 0
        self.changes = 0
        self.misses = np.zeros(n, dtype=np.int64)
        self.drawn = np.empty(0, dtype=np.int64)
        self.missed = np.empty(0, dtype=np.int64)

    def perceive(self, position_m: np.ndarray, heading: np.ndarray | None = None) -> np.ndarray:
        """Observe from ``position_m``; return the indices of objects whose label changed.

        Args:
            position_m: (3,) the drone's centre.
            heading: (3,) the sensor's unit heading (``navsim.perception.sight.Heading``);
                needed only with a field of view below 360 degrees.
        """
        config = self._config
        position = np.asarray(position_m, dtype=np.float64)
        if self._compiled:
            return self._perceive_compiled(position, heading)
        self._heading = None if heading is None else np.asarray(heading, dtype=np.float64)
        near, in_range, due = _visibility(
            position,
            self._centres,
            self._reach_m,
            self._widest_m,
            self._last_draw_m,
            self._index.arrays,
            config.range_m,
            config.redraw_distance_m,
            self._cos_redraw,
        )
        forgotten = np.empty(0, dtype=np.int64)
        if not config.remember_out_of_range:
            labelled = np.flatnonzero(self.labels != UNSEEN)
            forgotten = labelled[~np.isin(labelled, near[in_range])]
            self.labels[forgotten] = UNSEEN
            self._last_draw_m[forgotten] = np.nan
        changed = forgotten.tolist()
        candidates = near[due]
        if self._in_sight is not None and candidates.size:
            candidates = candidates[self._in_sight(position, heading, candidates)]
        if not candidates.size and not changed:
            self.drawn = self.missed = _NONE
            return _NONE
        self._last_draw_m[candidates] = position
        drawn, missed = [], []
        labels = self.labels
        for i in candidates.tolist():
            label = self._draw(i, position)
            if label is None:
                missed.append(i)
                continue
            drawn.append(i)
            if label != labels[i]:
                labels[i] = label
                changed.append(i)
        if self._split is not None:
            self._split.push()
        self.drawn = np.array(drawn, dtype=np.int64)
        self.missed = np.array(missed, dtype=np.int64)
        self.changes += len(changed)
        return np.array(changed, dtype=np.int64)

    def follow(self, waypoints_m: np.ndarray) -> None:
        """Take the path now flown, (K, 3) (K = 1: a point).

        A splitting flight logs how close each drawn object's zone comes to it; any other
        sampler ignores it.
        """
        if self._split is not None:
            self._split.follow(self._centres, waypoints_m)

    def _perceive_compiled(self, position: np.ndarray, heading: np.ndarray | None) -> np.ndarray:
        """``perceive`` in one compiled call, its objects' numbers taken ahead where short."""
        config = self._config
        if heading is None:
            if config.fov_deg < 360.0:
                raise ValueError(
                    f"a field of view of {config.fov_deg:g} degrees needs the sensor's heading"
                )
            heading = _NO_HEADING
        while True:
            short, changed, drawn, missed, draws = _perceive(
                position, self._centres, self._reach_m, self._widest_m, self._last_draw_m,
                self._index.arrays, config.range_m, config.redraw_distance_m, self._cos_redraw,
                self._tables, self._keep, config.remember_out_of_range, self.labels,
                self._uniforms, self._used, self.misses, self._tilt_tables,
                self._sight_tables, np.asarray(heading, dtype=np.float64),
            )  # fmt: skip
            if not short.size:
                break
            for i in short.tolist():  # nothing was changed: take their numbers, then again
                self._take_ahead(i)
        if self._tilted is not None:
            self._tilted.push()
        if self._split is not None:
            self._split.push()
        self.draws += draws
        self.changes += changed.size
        self.drawn = drawn if drawn.size else _NONE
        self.missed = missed if missed.size else _NONE
        return changed if changed.size else _NONE

    def _take_ahead(self, i: int) -> None:
        """Refill object ``i``'s row: its unused numbers first, then the next from its stream."""
        used = int(self._used[i])
        row = self._uniforms[i]
        left = UNIFORMS_AHEAD - used
        row[:left] = row[used:]
        row[left:] = self._stream(i).random(used)
        self._used[i] = 0

    def _uniform(self, i: int) -> float:
        """Object ``i``'s next number in [0, 1), as its stream gives them."""
        used = int(self._used[i])
        if used == UNIFORMS_AHEAD:
            self._take_ahead(i)
            used = 0
        self._used[i] = used + 1
        u = float(self._uniforms[i, used])
        return u if self._split is None else self._split.continued(u)

    def _draw(self, i: int, position: np.ndarray) -> int | None:
        """One due draw of object ``i``: its new label, or None when it was not detected."""
        if self._tilted is not None and self._tilted.tilt.tilts(self._distance(i, position)):
            return self._draw_tilted(i, position)
        true_class = self._class_list[i]
        distance = None
        if self._detection is not None:
            k = 0
            if self._detection_bins is not None:
                distance = self._distance(i, position)
                k = range_bin(self._detection_bins, distance)
            detected = self._detection[true_class][k]
            if detected < 1.0 and not self._uniform(i) < detected:
                self.misses[i] += 1
                return None
        self.draws += 1
        if self._kept(i):
            return int(self.labels[i])
        if self._range_rows is None:
            row = self._rows[true_class]
        else:
            if distance is None:
                distance = self._distance(i, position)
            row = self._range_rows[range_bin(self._range_bins, distance)][true_class]
        u = self._uniform(i)
        label = self._n_labels - 1  # u at the rounding edge of the last cumulative sum
        for j, edge in enumerate(row):
            if u < edge:
                label = j
                break
        if self._split is not None:
            if distance is None:
                distance = self._distance(i, position)
            offset = self._centres[i] - position
            along = float(offset @ self._heading) if self._heading is not None else 0.0
            ahead = along / distance if distance > 0.0 else 0.0
            label = self._split.take(i, true_class, label, distance, ahead)
        return label

    def _draw_tilted(self, i: int, position: np.ndarray) -> int | None:
        """``_draw`` with the detection and the label from the proposal, their ratios kept.

        The same numbers of the object's stream in the same order, so Q = P draws as P does.
        """
        tilted = self._tilted
        true_class = self._class_list[i]
        if self._detection is not None:
            k = 0
            if self._detection_bins is not None:
                k = range_bin(self._detection_bins, self._distance(i, position))
            if self._detection[true_class][k] < 1.0 and not tilted.detected(
                true_class, k, self._uniform(i)
            ):
                self.misses[i] += 1
                return None
        self.draws += 1
        if self._kept(i):
            return int(self.labels[i])
        k = None
        if self._range_rows is not None:
            k = range_bin(self._range_bins, self._distance(i, position))
        return tilted.label(true_class, k, self._uniform(i))

    def _stream(self, i: int) -> np.random.Generator:
        """Object ``i``'s own stream, made at its first draw."""
        rng = self._rngs[i]
        if rng is None:
            rng = self._rngs[i] = object_rng(self._seed, len(self.labels), self._agent, int(i))
        return rng

    def _kept(self, i: int) -> bool:
        """Whether object ``i`` keeps its label at this draw (``redraw_keep_probability``).

        Draws a number only when 0 < k < 1 and the object has a label.
        """
        keep = self._keep
        if keep <= 0.0 or int(self.labels[i]) == UNSEEN:
            return False
        return keep >= 1.0 or self._uniform(i) < keep

    def _distance(self, i: int, position: np.ndarray) -> float:
        offset = self._centres[i] - position
        return math.sqrt(float(offset @ offset))


@numba.njit(cache=True)
def _visibility(position, centres, reach, widest, last_draw, index, range_m, redraw_m, cos_redraw):
    """Which objects are in range, and which of them have a draw due.

    Object i is in range while its centre is within ``range_m + reach[i]`` (``reach`` is 0
    for the range to the centre, the object's radius for the range to its surface);
    ``widest`` is ``range_m`` + the largest reach.

    Returns (near, in range, due): the objects the spatial index finds within range
    (ascending), and per object of them whether it is in range and whether a draw is due
    (never drawn, moved, or turned). Every other object is out of range.

    The bearing test compares the object->drone directions now and at the last draw; a zero
    vector (drone at the centre) counts as no turn.
    """
    starts, order, dims, cell, indexed = index
    among = near_point(starts, order, dims, cell, indexed, position, widest)
    n = among.shape[0]
    in_range = np.zeros(n, dtype=np.bool_)
    due = np.zeros(n, dtype=np.bool_)
    for k in range(n):
        i = among[k]
        o0 = position[0] - centres[i, 0]
        o1 = position[1] - centres[i, 1]
        o2 = position[2] - centres[i, 2]
        d2 = o0 * o0 + o1 * o1 + o2 * o2
        if d2 > (range_m + reach[i]) * (range_m + reach[i]):
            continue
        in_range[k] = True
        if last_draw[i, 0] != last_draw[i, 0]:
            due[k] = True
            continue
        m0 = position[0] - last_draw[i, 0]
        m1 = position[1] - last_draw[i, 1]
        m2 = position[2] - last_draw[i, 2]
        if math.sqrt(m0 * m0 + m1 * m1 + m2 * m2) >= redraw_m:
            due[k] = True
            continue
        b0 = last_draw[i, 0] - centres[i, 0]
        b1 = last_draw[i, 1] - centres[i, 1]
        b2 = last_draw[i, 2] - centres[i, 2]
        norms = math.sqrt(d2) * math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
        if norms > 0.0 and (o0 * b0 + o1 * b1 + o2 * b2) / norms <= cos_redraw:
            due[k] = True
    return among, in_range, due


_NO_HEADING = np.zeros(3)


def _sight_tables(test: SightTest | None, radii: np.ndarray, index: tuple) -> tuple:
    """What ``_perceive`` tests the field of view and occlusion with.

    ``SightTest.kernel_tables``; without a test the same layout, switched off.
    """
    if test is None:
        none = np.zeros(len(radii), dtype=np.bool_)
        return (np.zeros(3, dtype=np.int64), 1.0, radii, none, index, 0.0)
    return test.kernel_tables()


def _kernel_tables(world: World, cumulative: np.ndarray, model: PerceptionModel | None) -> tuple:
    """What ``_perceive`` draws from, as arrays.

    (true class per object, (3, L) cumulative rows, (3, K) detection probabilities or (3, 0)
    without a table, their K + 1 bin edges or none, (B, 3, L) cumulative rows per range bin or
    (0, 3, L), their B + 1 edges or none).
    """
    classes = np.ascontiguousarray(world.classes, dtype=np.int64)
    rows = np.ascontiguousarray(cumulative, dtype=np.float64)
    detection, detection_edges = np.zeros((3, 0)), np.zeros(0)
    range_rows, range_edges = np.zeros((0, *rows.shape)), np.zeros(0)
    if model is not None and model.detection is not None:
        detection = np.ascontiguousarray(model.detection, dtype=np.float64)
        if model.detection_bins_m is not None:
            detection_edges = np.asarray(model.detection_bins_m, dtype=np.float64)
    if model is not None and model.range_matrices is not None:
        range_rows = np.ascontiguousarray(
            np.cumsum(np.asarray(model.range_matrices, dtype=np.float64), axis=2)
        )
        range_edges = np.asarray(model.range_bins_m, dtype=np.float64)
    return classes, rows, detection, detection_edges, range_rows, range_edges


@numba.njit(cache=True)
def _bin(edges, distance):
    """``navsim.perception.model.range_bin`` on an array of edges."""
    k = 0
    last = edges.shape[0] - 2
    while k < last and distance >= edges[k + 1]:
        k += 1
    return k


@numba.njit(cache=True, inline="always")
def _continued(u, split, split_weight):
    """``SplitDraws.continued``: a number shifted by the branch's shift after its mistake."""
    if split[0] and 0 <= split[1] < split[3]:
        u += split_weight[1]
        if u >= 1.0:
            u -= 1.0
    return u


@numba.njit(cache=True)
def _perceive(position, centres, reach, widest, last_draw, index, range_m, redraw_m, cos_redraw,
              tables, keep, remember, labels, uniforms, used, misses, tilt, sight,
              heading):  # fmt: skip
    """``LabelSampler.perceive`` in one call.

    Due objects out of the field of view about ``heading`` or hidden (``sight``: the
    ``SightTest``'s tables, ``_sight_tables``) are not observed and stay due.

    Each due object's numbers come from its row of ``uniforms`` (``used`` of them already
    taken), in the order and under the rules of ``LabelSampler._draw``, and, where ``tilt``
    (``navsim.perception.proposal``'s kernel tables) is on and tilts the draw, of
    ``LabelSampler._draw_tilted`` and ``TiltedDraws``: the detection and the label from the
    proposal's tables, their log ratios added to the weight in draw order. When a due object
    has fewer than ``_PER_DRAW`` numbers left, nothing is changed and those objects are
    returned first, for the caller to refill their rows and call again.

    Returns (objects short of numbers, objects whose label changed, objects drawn, objects
    missed, labels drawn).
    """
    classes, rows, detection, detection_edges, range_rows, range_edges = tables
    sight_flags, cos_half, radii, occluder, sight_index, sight_reach = sight
    (flags, within, weight, tilted_counts, label_counts, right, q_rows, q_ratio, q_range_rows,
     q_range_ratio, q_detection, hit_ratio, miss_ratio, split, split_weight, split_log_p,
     split_right, split_classes, split_zones, split_plans, split_aheads, split_offsets,
     split_object_plans) = tilt  # fmt: skip
    near, in_range, due = _visibility(position, centres, reach, widest, last_draw, index,
                                      range_m, redraw_m, cos_redraw)  # fmt: skip
    ahead = uniforms.shape[1]
    none = np.empty(0, dtype=np.int64)
    count = 0
    short = 0
    for k in range(near.shape[0]):
        if due[k]:
            count += 1
            if used[near[k]] + _PER_DRAW > ahead:
                short += 1
    if short:
        lacking = np.empty(short, dtype=np.int64)
        short = 0
        for k in range(near.shape[0]):
            if due[k] and used[near[k]] + _PER_DRAW > ahead:
                lacking[short] = near[k]
                short += 1
        return lacking, none, none, none, 0
    n = labels.shape[0]
    changed = np.empty(count + (0 if remember else n), dtype=np.int64)
    n_changed = 0
    if not remember:
        ranged = np.zeros(n, dtype=np.bool_)
        for k in range(near.shape[0]):
            if in_range[k]:
                ranged[near[k]] = True
        for i in range(n):
            if labels[i] != UNSEEN and not ranged[i]:
                labels[i] = UNSEEN
                last_draw[i, 0] = last_draw[i, 1] = last_draw[i, 2] = np.nan
                changed[n_changed] = i
                n_changed += 1
    candidates = np.empty(count, dtype=np.int64)
    count = 0
    for k in range(near.shape[0]):
        if due[k]:
            candidates[count] = near[k]
            count += 1
    on, fov, occlusion = sight_flags[0] != 0, sight_flags[1] != 0, sight_flags[2] != 0
    if on and count:  # out of view or hidden: not observed, still due
        candidates = candidates[_in_sight(position, heading, centres, radii, occluder,
                                          candidates, cos_half, fov, occlusion, sight_index,
                                          sight_reach)]  # fmt: skip
    drawn = np.empty(count, dtype=np.int64)
    missed = np.empty(count, dtype=np.int64)
    n_drawn = n_missed = draws = 0
    n_labels = rows.shape[1]
    for i in candidates:
        last_draw[i, 0], last_draw[i, 1], last_draw[i, 2] = position[0], position[1], position[2]
        c = classes[i]
        o0 = centres[i, 0] - position[0]
        o1 = centres[i, 1] - position[1]
        o2 = centres[i, 2] - position[2]
        distance = math.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
        tilted = flags[0] != 0 and tilted_counts[1] == 0 and distance <= within
        if detection.shape[1]:
            b = _bin(detection_edges, distance) if detection_edges.shape[0] else 0
            p = detection[c, b]
            if p < 1.0:
                u = _continued(uniforms[i, used[i]], split, split_weight)
                used[i] += 1
                hit = u < p
                if tilted:  # TiltedDraws.detected
                    hit = u < q_detection[c, b]
                    ratio = hit_ratio[c, b] if hit else miss_ratio[c, b]
                    if ratio != 0.0:
                        weight[0] += ratio
                        tilted_counts[0] += 1
                    if not hit and flags[1]:
                        tilted_counts[1] = 1
                if not hit:
                    misses[i] += 1
                    missed[n_missed] = i
                    n_missed += 1
                    continue
        draws += 1
        drawn[n_drawn] = i
        n_drawn += 1
        if keep > 0.0 and labels[i] != UNSEEN:
            if keep >= 1.0:
                continue
            u = _continued(uniforms[i, used[i]], split, split_weight)
            used[i] += 1
            if u < keep:
                continue
        ratios = q_ratio[c]
        if range_rows.shape[0]:
            kb = _bin(range_edges, distance)
            row = range_rows[kb, c]
            if tilted:
                row, ratios = q_range_rows[kb, c], q_range_ratio[kb, c]
        else:
            row = q_rows[c] if tilted else rows[c]
        u = _continued(uniforms[i, used[i]], split, split_weight)
        used[i] += 1
        label = n_labels - 1  # u at the rounding edge of the last cumulative sum
        for j in range(n_labels):
            if u < row[j]:
                label = j
                break
        if tilted:  # TiltedDraws.label
            if ratios[label] != 0.0:
                weight[0] += ratios[label]
                tilted_counts[0] += 1
            label_counts[c, label] += 1
            if flags[1] and label != right[c]:
                tilted_counts[1] = 1
        if split[0]:  # SplitDraws.take
            j, target = split[3], split[1]
            if target < 0 or j < target:
                if j < split_classes.shape[0]:
                    split_classes[j] = c
                    split_zones[j] = distance - split_offsets[i]
                    split_plans[j] = split_object_plans[i]
                    along = o0 * heading[0] + o1 * heading[1] + o2 * heading[2]
                    split_aheads[j] = along / distance if distance > 0.0 else 0.0
                else:
                    split[4] = 1
                label = split_right[c]
                split_weight[0] += split_log_p[c, label]
            elif j == target:
                label = split[2]
                split_weight[0] += split_log_p[c, label]
            split[3] = j + 1
        if label != labels[i]:
            labels[i] = label
            changed[n_changed] = i
            n_changed += 1
    return none, changed[:n_changed], drawn[:n_drawn], missed[:n_missed], draws
