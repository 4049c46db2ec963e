"""Label sampling with viewpoint persistence: what the drone believes about each object.

An object within range gets a label drawn from its true class's row of the confusion matrix.
The label is redrawn only once the drone has moved at least ``redraw_distance_m`` from, or the
bearing from the object to the drone has turned at least ``redraw_angle_deg`` since, the
position of the last draw. Each object draws from its own stream keyed by (seed, N, agent,
object index), so a label sequence depends on nothing but the drone's own trajectory.
"""

from __future__ import annotations

import math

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
        self._centres = world.centres_m
        self._classes = world.classes
        self._cumulative = np.cumsum(np.asarray(matrix, dtype=float), axis=1)
        self._n_labels = self._cumulative.shape[1]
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
        offsets = position_m - self._centres
        in_range = np.einsum("ij,ij->i", offsets, offsets) <= self._config.range_m**2
        forgotten = np.empty(0, dtype=np.int64)
        if not self._config.remember_out_of_range:
            forgotten = np.flatnonzero(~in_range & (self.labels != UNSEEN))
            self.labels[forgotten] = UNSEEN
            self._last_draw_m[forgotten] = np.nan
        changed = list(forgotten)
        for i in np.flatnonzero(in_range & self._redraw_due(position_m, offsets)):
            label = self._draw(i)
            self._last_draw_m[i] = position_m
            if label != self.labels[i]:
                self.labels[i] = label
                changed.append(i)
        self.changes += len(changed)
        return np.asarray(changed, dtype=np.int64)

    def _redraw_due(self, position_m: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        never = np.isnan(self._last_draw_m[:, 0])
        last = np.where(never[:, None], position_m, self._last_draw_m)
        moved = np.linalg.norm(position_m - last, axis=1) >= self._config.redraw_distance_m
        before = last - self._centres
        norms = np.linalg.norm(offsets, axis=1) * np.linalg.norm(before, axis=1)
        dots = np.einsum("ij,ij->i", offsets, before)
        with np.errstate(invalid="ignore", divide="ignore"):
            cosine = np.where(norms > 0, dots / norms, 1.0)
        turned = cosine <= self._cos_redraw
        return never | moved | turned

    def _draw(self, i: int) -> int:
        rng = self._rngs[i]
        if rng is None:
            rng = self._rngs[i] = object_rng(self._seed, len(self.labels), self._agent, int(i))
        self.draws += 1
        row = self._cumulative[self._classes[i]]
        return min(int(np.searchsorted(row, rng.random(), side="right")), self._n_labels - 1)
