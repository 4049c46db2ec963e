"""Label sampling with viewpoint persistence: what the drone believes about each object.

An object within range gets a label drawn from its true class's row of the confusion matrix.
The label is redrawn only once the drone has moved at least ``redraw_distance_m`` from, or the
bearing from the object to the drone has turned at least ``redraw_angle_deg`` since, the
position of the last draw. Each object draws from its own stream keyed by (seed, N, agent,
object index), so a label sequence depends on nothing but the drone's own trajectory.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from navsim.config import PerceptionConfig
from navsim.seeding import object_rng
from navsim.world import World

UNSEEN = -1
"""Belief label of an object that has never been in range."""


class LabelSampler:
    """The belief of one agent in one episode: a label per object, or UNSEEN.

    Args:
        world: the ground truth; only classes and centres are read.
        matrix: (3, L) row-stochastic confusion matrix for this episode.
        config: range and persistence thresholds.
        seed: the episode seed.
        agent: the agent's name (keys the per-object streams).
    """

    def __init__(
        self,
        world: World,
        matrix: np.ndarray,
        config: PerceptionConfig,
        *,
        seed: int,
        agent: str,
    ) -> None:
        self._centres = np.ascontiguousarray(world.centres_m, dtype=np.float64).reshape(-1, 3)
        self._classes = world.classes
        self._cumulative = np.cumsum(np.asarray(matrix, dtype=float), axis=1)
        self._n_labels = self._cumulative.shape[1]
        self._rows = [row.tolist() for row in self._cumulative]
        self._config = config
        self._cos_redraw = math.cos(math.radians(config.redraw_angle_deg))
        self._seed = seed
        self._agent = agent
        n = world.n_objects
        self.labels = np.full(n, UNSEEN, dtype=np.int64)
        self._last_draw_m = np.full((n, 3), np.nan)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self.draws = 0
        self.changes = 0

    def perceive(self, position_m: np.ndarray) -> np.ndarray:
        """Observe from ``position_m``; return the indices of objects whose label changed."""
        config = self._config
        in_range, due = _visibility(
            np.asarray(position_m, dtype=np.float64),
            self._centres,
            self._last_draw_m,
            config.range_m,
            config.redraw_distance_m,
            self._cos_redraw,
        )
        forgotten = np.empty(0, dtype=np.int64)
        if not config.remember_out_of_range:
            forgotten = np.flatnonzero(~in_range & (self.labels != UNSEEN))
            self.labels[forgotten] = UNSEEN
            self._last_draw_m[forgotten] = np.nan
        changed = list(forgotten)
        for i in np.flatnonzero(due):
            label = self._draw(i)
            self._last_draw_m[i] = position_m
            if label != self.labels[i]:
                self.labels[i] = label
                changed.append(i)
        self.changes += len(changed)
        return np.asarray(changed, dtype=np.int64)

    def _draw(self, i: int) -> int:
        rng = self._rngs[i]
        if rng is None:
            rng = self._rngs[i] = object_rng(self._seed, len(self.labels), self._agent, int(i))
        self.draws += 1
        u = rng.random()
        row = self._rows[self._classes[i]]
        for label, edge in enumerate(row):
            if u < edge:
                return label
        return self._n_labels - 1  # u at the rounding edge of the last cumulative sum


@numba.njit(cache=True)
def _visibility(position, centres, last_draw, range_m, redraw_m, cos_redraw):
    """Per object: in range, and in range with a draw due (never drawn, moved, or turned).

    The bearing test compares the object->drone directions now and at the last draw; a zero
    vector (drone at the centre) counts as no turn.
    """
    n = centres.shape[0]
    in_range = np.zeros(n, dtype=np.bool_)
    due = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        o0 = position[0] - centres[i, 0]
        o1 = position[1] - centres[i, 1]
        o2 = position[2] - centres[i, 2]
        d2 = o0 * o0 + o1 * o1 + o2 * o2
        if d2 > range_m * range_m:
            continue
        in_range[i] = True
        if last_draw[i, 0] != last_draw[i, 0]:
            due[i] = True
            continue
        m0 = position[0] - last_draw[i, 0]
        m1 = position[1] - last_draw[i, 1]
        m2 = position[2] - last_draw[i, 2]
        if math.sqrt(m0 * m0 + m1 * m1 + m2 * m2) >= redraw_m:
            due[i] = True
            continue
        b0 = last_draw[i, 0] - centres[i, 0]
        b1 = last_draw[i, 1] - centres[i, 1]
        b2 = last_draw[i, 2] - centres[i, 2]
        norms = math.sqrt(d2) * math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
        if norms > 0.0 and (o0 * b0 + o1 * b1 + o2 * b2) / norms <= cos_redraw:
            due[i] = True
    return in_range, due
