"""A rare event's probability: plain Monte Carlo, importance sampling, the cross-entropy method.

An event (``EVENTS``) of one agent at one N, over worlds and perception drawn as a sweep draws
them. Worlds stay nominal (seed s flies the world of seed s); only perception is tilted
(``navsim.perception.proposal``): each episode carries its likelihood ratio w = P / Q over the
draws it tilted, and the event's probability is estimated by the weighted mean of its
indicator, unbiased for any proposal that keeps possible what the model allows.

- ``mc``: episodes from the model; the Wilson 95% interval (which also bounds a rate with no
  event at all: 0 of n gives an upper end near 3.84 / n).
- ``is``: episodes from a given proposal; the normal 95% interval of the weighted mean,
  p +- 1.96 sd(w f) / sqrt(n), its lower end clipped at 0.
- ``split``: first-mistake splitting (``navsim.perception.split``): per seed, the spine (every
  label right) and a random share of its branches (one mistake at one draw, then the model),
  each branch chosen with the probability ``branch_probability`` gives from what the spine
  logged of the draw and weighed by one over it; the seed's value Y = W f(spine) + sum over
  the branches flown of W_b P_b(l) f(b, l) / pi_b is unbiased for the event's probability
  given the world, and the estimate is the mean of Y over seeds with the normal 95% interval
  p +- 1.96 sd(Y) / sqrt(n). Its episodes are all the flights, spines and branches.
- ``ce``: the cross-entropy method learns the proposal first. Round k flies ``round_episodes``
  episodes under Q_k; they are ranked by how close they came to the event (``closeness``: 0
  for an episode with the event, else e.g. the smallest margin to a true zone); the elite are
  the ``elite`` fraction closest, and the rounds end once all of the elite had the event (an
  elite member no closer than the episodes left out tells nothing and is left out of the
  update: a round without an event and with a flat closeness keeps Q_k);
  Q_{k+1}[c, l] is the elite's weighted count of label l drawn for true class c, normalized
  per row, mixed with Q_k by ``smoothing`` and kept at least ``floor`` x the model's
  probability. Then an ``is`` run under the last Q. The rounds are not part of
  the estimate (their episodes chose the proposal).

The effective sample size n_eff = (sum w)^2 / sum w^2 shows when the weights degenerate (a
weight is a product over hundreds of draws); ``mc_equivalent_episodes`` = p (1 - p) / se^2 is
how many plain Monte Carlo episodes give the same standard error.
"""

from __future__ import annotations

import hashlib
import json
import math
import sqlite3
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from navsim.config import TRUE_CLASSES
from navsim.seeding import mixture_rng, split_rng, split_shift

BG_CLASS = TRUE_CLASSES.index("bg")
"""The index of background among the true classes (``navsim.world.BG``)."""

if TYPE_CHECKING:  # the episode's modules (MuJoCo among them) load only where one flies
    from navsim.agents import Agent
    from navsim.config import Scenario
    from navsim.perception.proposal import Tilt
    from navsim.scoring import EpisodeResult
    from navsim.world import World

EVENTS = ("unsafe", "collision", "not_completed")
METHODS = ("mc", "is", "ce", "split")
Z95 = 1.959963984540054
"""The two-sided 95% normal quantile."""

ELITE = 0.1
"""Default elite fraction of a cross-entropy round (the usual 0.01-0.1; 0.1 keeps 20 of 200)."""
SMOOTHING = 0.7
"""Default weight of the new proposal in Q_{k+1} = a Q_new + (1 - a) Q_k."""
DEGENERATE = 1.0
"""An importance-sampling estimate whose effective sample size is below this many times its
number of event episodes is flagged: its weights are so uneven that a few episodes decide it."""
BRANCHING = (
    (0.0, 12.0, 0.0, 1.0),
    (0.0, 20.0, 0.0, 0.3),
    (4.0, 8.0, 0.0, 0.3),
    (2.0, 4.0, -1.0, 0.1),
)
"""``split``'s branch probabilities, the first rule that holds: a draw of an object with a true
zone (id, ood) whose plan gap is below the first number, zone gap below the second (metres)
and heading cosine at least the third (``navsim.perception.split``) is branched with the
fourth; any other draw with ``COLD``. A branch chosen with probability pi weighs 1 / pi.
ASSUMPTION, chosen from measurements. ``benchmarks/split_branches.py`` (near-oracle-3e-3 at
N = 15, every branch of every known or unknown obstacle drawn with the path under 6 m and the
drone under 16 m from its zone, 12,246 branches of seeds 7,000,000-7,000,299) found an unsafe
episode after 90 of 184 branches of the first rule, 1 of 52 of the second (which reaches
16 m there), 559 of 3,422 of the third, 56 of 1,588 of the fourth and 36 of 7,000 of none.
The chances follow roughly the square root of those rates, which for a given number of
flights minimizes the variance the branches add; the second rule and the third's 4 m were
added after the branches that ended unsafe on seeds 5,000,000-5,000,999 with a chance of
``COLD``. (A branch's terms carry its mistake's small probability, so the rare ones cost
few flights and add little variance.)"""
COLD = 0.03
"""``split``'s branch probability of a draw no rule of ``BRANCHING`` holds for (a background
object's, which has no zone to enter, among them). ASSUMPTION, as ``BRANCHING``."""
CHUNK = 500
"""Progress is reported every this many episodes."""
FLOOR = 0.5
"""Default floor of the cross-entropy proposal, as a fraction of the model's probability: Q is
kept at least FLOOR x P in every cell, so no outcome the model allows becomes (nearly)
impossible and no draw weighs more than 1 / FLOOR (measured on near-oracle-3e-3: an absolute
floor of 1e-3 pushed the cells the elite never drew below P, for no gain)."""


def happened(record: EpisodeResult, event: str) -> bool:
    """Whether the episode had ``event`` (one of ``EVENTS``)."""
    if event == "unsafe":
        return bool(record.unsafe)
    if event == "collision":
        return bool(record.collided)
    return not record.completed


def closeness(record: EpisodeResult, event: str, scenario: Scenario) -> float:
    """How far the episode stayed from ``event``: 0 when it happened, positive otherwise.

    unsafe: the smallest margin to a true zone (m); collision: the smallest gap between the
    drone's and an object's surface (m); not_completed: the time left when it completed (s).
    """
    if happened(record, event):
        return 0.0
    if event == "unsafe":
        margin = record.min_zone_margin_m
        return math.inf if margin is None else max(float(margin), 1e-12)
    if event == "collision":
        found = (record.min_dist_id_m, record.min_dist_ood_m, record.min_dist_bg_m)
        gaps = [d - scenario.drone.radius_m for d in found if d is not None]
        return max(min(gaps), 1e-12) if gaps else math.inf
    return max(scenario.scoring.time_limit_s - float(record.time_s), 1e-12)


@dataclass(frozen=True)
class Flown:
    """One weighted episode: what an estimate keeps of it.

    Attributes:
        seed: the episode seed (and world).
        event: whether the event happened.
        closeness: ``closeness`` of its record.
        log_weight: log P - log Q over its tilted draws (0 for ``mc``).
        tilted: how many draws were tilted.
        counts: (3, L) label draws made from the proposal, by true class and label.
    """

    seed: int
    event: bool
    closeness: float
    log_weight: float
    tilted: int
    counts: tuple[tuple[int, ...], ...]


def fly(
    scenario: Scenario,
    agent: Agent,
    n_objects: int,
    seed: int,
    event: str,
    tilt: Tilt | None,
    world: World | None = None,
    defensive: float = 0.0,
) -> Flown:
    """Fly one episode (tilted when ``tilt`` is given) and keep what the estimate needs.

    ``world``: a prepared world instead of the generated one (a hand-built map).
    ``defensive``: draw the episode from the mixture ``defensive`` P + (1 - defensive) Q (the
    component picked from the episode's own stream), weighed P / mixture <= 1 / defensive.
    """
    from navsim.episode import run_episode

    own = None
    if tilt is not None:
        nominal = defensive > 0 and mixture_rng(seed, n_objects, agent.name).random() < defensive
        own = tilt.drawing(nominal=nominal)
    record = run_episode(scenario, agent, n_objects=n_objects, seed=seed, tilt=own, world=world)
    log_weight = 0.0
    if own is not None:
        log_weight = float(own.log_weight)
        if defensive > 0:  # log of P / (d P + (1 - d) Q) = -log(d + (1 - d) Q / P)
            log_weight = -float(
                np.logaddexp(math.log(defensive), math.log1p(-defensive) - log_weight)
            )
    counts = () if own is None else tuple(tuple(int(x) for x in row) for row in own.counts)
    return Flown(
        seed=seed,
        event=happened(record, event),
        closeness=closeness(record, event, scenario),
        log_weight=log_weight,
        tilted=0 if own is None else own.tilted,
        counts=counts,
    )


def branch_probability(
    true_class: int, zone_gap_m: float, plan_gap_m: float, ahead: float
) -> float:
    """The chance ``split`` flies the branches of a draw (``BRANCHING``, ``COLD``)."""
    if true_class != BG_CLASS:
        for plan_below, zone_below, ahead_at_least, probability in BRANCHING:
            if plan_gap_m < plan_below and zone_gap_m < zone_below and ahead >= ahead_at_least:
                return probability
    return COLD


@dataclass(frozen=True)
class SplitSeed:
    """One seed of a ``split`` estimate: its value and what it cost.

    Attributes:
        seed: the episode seed (and world).
        value: Y, the seed's unbiased estimate of the event's probability given its world.
        flights: the flights made (the spine and every branch flown).
        events: how many of them had the event.
        draws: the spine's label draws (the branches it could have flown).
    """

    seed: int
    value: float
    flights: int
    events: int
    draws: int


def split_problem(model) -> str | None:
    """Why ``split`` cannot weigh ``model``'s labels (``FIELD: what, expected what``), or None.

    Its weights are the fixed matrix's probabilities: a model that draws its matrix per
    episode, or whose rows depend on the range, is refused.
    """
    if model.sample != "fixed":
        return (
            f"sample: the model {model.name!r} draws its matrix per episode "
            '(sample = "dirichlet"), expected a fixed model to split'
        )
    if model.range_matrices is not None:
        return (
            f"rows_by_range: the model {model.name!r} has range-binned rows, which split does "
            "not weigh; expected a model without"
        )
    return None


def fly_split(
    scenario: Scenario,
    agent: Agent,
    n_objects: int,
    seed: int,
    event: str,
    world: World | None = None,
) -> SplitSeed:
    """Fly one seed's spine and the branches ``branch_probability`` picks; Y as ``split`` sums it.

    Which branches are flown is drawn from ``split_rng(seed, N, agent)``, one number per label
    draw of the spine, and each branch's shift from ``split_shift``, so the seed's flights and
    value are the same on any worker.

    Raises:
        ValueError: ``split_problem`` found one in the agent's model.
        RuntimeError: the spine made more label draws than ``navsim.perception.split`` logs.
    """
    from navsim.episode import run_episode

    problem = split_problem(agent.model)
    if problem is not None:
        raise ValueError(problem)
    from navsim.perception.proposal import right_of
    from navsim.perception.split import SPLIT_LOG, Split

    spine = Split()
    record = run_episode(scenario, agent, n_objects=n_objects, seed=seed, split=spine, world=world)
    if spine.overflow:
        raise RuntimeError(f"seed {seed}: more than {SPLIT_LOG} label draws to split")
    matrix = np.asarray(agent.model.matrix, dtype=float)
    right = right_of(agent.model.labels, matrix)
    hit = happened(record, event)
    value = math.exp(spine.log_weight) * hit
    flights, events = 1, int(hit)
    picks = split_rng(seed, n_objects, agent.name).random(spine.count)
    for b in range(spine.count):
        c = int(spine.classes[b])
        chance = branch_probability(
            c, float(spine.zone_gaps[b]), float(spine.plan_gaps[b]), float(spine.aheads[b])
        )
        if picks[b] >= chance:
            continue
        for label in range(matrix.shape[1]):
            if label == right[c] or matrix[c, label] <= 0:
                continue
            shift = split_shift(seed, n_objects, agent.name, b, label)
            branch = Split(target=b, label=label, shift=shift)
            record = run_episode(scenario, agent, n_objects=n_objects, seed=seed, split=branch,
                                 world=world)  # fmt: skip
            hit = happened(record, event)
            flights, events = flights + 1, events + int(hit)
            value += math.exp(branch.log_weight) / chance * hit
    return SplitSeed(seed=seed, value=value, flights=flights, events=events, draws=spine.count)


@dataclass
class Estimate:
    """A probability with its 95% interval and what it cost.

    Attributes:
        event, method: what was estimated, and how.
        probability: the estimate.
        ci95: its 95% interval (Wilson for mc, normal for is / ce).
        episodes: the episodes flown for it, the cross-entropy rounds included (split: every
            spine and branch).
        events: how many of the estimate's own episodes had the event.
        ess: the effective sample size of the estimate's episodes, (sum w)^2 / sum w^2
            (split: the seeds, each one independent value).
        mc_equivalent_episodes: plain Monte Carlo episodes for the same standard error, or
            None where the estimate has none (no event seen).
        rounds: per cross-entropy round, its level and elite (empty for mc / is).
        proposal: the final proposal's rows (ce), or None.
    """

    event: str
    method: str
    probability: float
    ci95: tuple[float, float]
    episodes: int
    events: int
    ess: float
    mc_equivalent_episodes: float | None
    rounds: list[dict] = field(default_factory=list)
    proposal: list[list[float]] | None = None

    def to_dict(self) -> dict:
        """Plain data for ``--json``."""
        out = asdict(self)
        out["ci95"] = list(self.ci95)
        return out


def mc_estimate(flags: Sequence[bool]) -> tuple[float, tuple[float, float], float]:
    """(rate, Wilson 95% interval, standard error) of plain Monte Carlo indicators."""
    from navsim.study.report import wilson_interval

    n, k = len(flags), int(sum(flags))
    p = k / n
    return p, wilson_interval(k, n), math.sqrt(p * (1 - p) / n)


def is_estimate(
    flags: Sequence[bool], log_weights: Sequence[float]
) -> tuple[float, tuple[float, float], float, float]:
    """(estimate, normal 95% interval, standard error, ESS) of weighted indicators.

    The estimate is the mean of w f with w = exp(log weight), its standard error
    sd(w f) / sqrt(n), the effective sample size (sum w)^2 / sum w^2.
    """
    weights = np.exp(np.asarray(log_weights, dtype=float))
    values = weights * np.asarray(flags, dtype=float)
    n = len(values)
    p = float(values.mean())
    se = float(values.std(ddof=1) / math.sqrt(n)) if n > 1 else math.inf
    ess = float(weights.sum() ** 2 / (weights**2).sum()) if weights.any() else 0.0
    return p, (max(0.0, p - Z95 * se), p + Z95 * se), se, ess


def mc_equivalent(p: float, se: float) -> float | None:
    """Plain Monte Carlo episodes whose standard error sqrt(p (1 - p) / n) equals ``se``."""
    if p <= 0 or not se > 0 or not math.isfinite(se):
        return None
    return p * (1 - p) / se**2


def summarize(event: str, method: str, flown: Sequence[Flown], *, spent: int) -> Estimate:
    """The estimate of ``flown`` (the estimate's own episodes); ``spent`` counts all flown."""
    flags = [f.event for f in flown]
    if method == "mc":
        p, ci, se = mc_estimate(flags)
        ess = float(len(flown))
    else:
        p, ci, se, ess = is_estimate(flags, [f.log_weight for f in flown])
    return Estimate(event, method, p, ci, spent, int(sum(flags)), ess, mc_equivalent(p, se))


def summarize_split(event: str, seeds: Sequence[SplitSeed]) -> Estimate:
    """The ``split`` estimate of ``seeds``: the mean of their values, the normal interval."""
    values = np.array([s.value for s in seeds], dtype=float)
    n = len(values)
    p = float(values.mean())
    se = float(values.std(ddof=1) / math.sqrt(n)) if n > 1 else math.inf
    flights = int(sum(s.flights for s in seeds))
    events = int(sum(s.events for s in seeds))
    ci = (max(0.0, p - Z95 * se), p + Z95 * se)
    return Estimate(event, "split", p, ci, flights, events, float(n), mc_equivalent(p, se))


def ce_update(
    q: np.ndarray,
    p: np.ndarray,
    elite: Sequence[Flown],
    *,
    smoothing: float = SMOOTHING,
    floor: float = FLOOR,
) -> np.ndarray:
    """Q_{k+1}: the elite's weighted label counts per true class, smoothed and floored.

    A true class the elite never drew keeps its row of Q_k. Every cell is kept at least
    ``floor`` x P (then rows renormalized); zero stays zero where P is zero.
    """
    weights = np.exp([f.log_weight for f in elite])
    counts = np.einsum("e,eij->ij", weights, np.array([f.counts for f in elite], dtype=float))
    new = q.copy()
    totals = counts.sum(axis=1)
    for i in np.flatnonzero(totals > 0):
        new[i] = smoothing * counts[i] / totals[i] + (1 - smoothing) * q[i]
    new = np.where(p > 0, np.maximum(new, floor * p), 0.0)
    return new / new.sum(axis=1, keepdims=True)


class EstimateStore:
    """The episodes of estimates, in ``estimate.sqlite`` of a folder: a rerun reads them back.

    A row is keyed by everything that decides the episode: navsim's code version, the
    scenario's content hash, the agent, N, the proposal (its rows, hashed; "" for none), the
    tilt radius and the seed. The event is not in the key: an episode is kept whole.
    """

    def __init__(self, folder: str | Path) -> None:
        self.path = Path(folder) / "estimate.sqlite"
        self.db = sqlite3.connect(self.path, timeout=60)  # several estimates may share it
        self.db.execute(
            "CREATE TABLE IF NOT EXISTS episodes (key TEXT PRIMARY KEY, record TEXT NOT NULL)"
        )
        self.db.commit()

    def get(self, key: str) -> dict | None:
        """The stored record of ``key``, or None."""
        row = self.db.execute("SELECT record FROM episodes WHERE key = ?", (key,)).fetchone()
        return None if row is None else json.loads(row[0])

    def put(self, key: str, record: dict) -> None:
        """Store one record (committed at once: an interruption loses only what is flying)."""
        self.db.execute("INSERT OR REPLACE INTO episodes VALUES (?, ?)", (key, json.dumps(record)))
        self.db.commit()

    def close(self) -> None:
        """Close the database."""
        self.db.close()


@dataclass
class Runner:
    """Flies batches of (tilted) episodes of one agent at one N, through a store if given.

    Attributes:
        scenario, agent, n_objects: what is flown.
        event: the event whose indicator and closeness are kept.
        identity: the scenario's content hash (keys the store).
        store: where finished episodes are kept, or None.
        jobs: worker processes (joblib); 1 flies in this process.
        within_m: the tilt radius of every proposal.
        once: every proposal tilts only until its first error (``Tilt.once``).
        defensive: the model's share of a defensive mixture with every proposal (0: none).
        on_batch: called with the number of episodes finished so far, after each batch.
        world: a prepared world flown at every seed instead of the generated ones.
    """

    scenario: Scenario
    agent: Agent
    n_objects: int
    event: str
    identity: str = ""
    store: EstimateStore | None = None
    jobs: int = 1
    within_m: float = math.inf
    once: bool = False
    defensive: float = 0.0
    on_batch: Callable[[int], None] | None = None
    world: World | None = None
    flown: int = 0  # episodes run so far (read back from the store or flown)

    def rows(self, q: np.ndarray) -> Tilt:
        """The tilt drawing labels from the rows ``q`` (3, L), within ``within_m``."""
        from navsim.perception.proposal import Tilt

        return Tilt(matrix=np.asarray(q, dtype=float), within_m=self.within_m, once=self.once)

    def _key(self, tilt: Tilt | None, seed: int) -> str:
        from navsim.study.store import code_version

        proposal = ""
        if tilt is not None:
            parts = (tilt.matrix, tilt.range_matrices, tilt.detection)
            proposal = "|".join(
                "" if a is None else np.asarray(a, float).tobytes().hex() for a in parts
            )
            proposal += f"|{tilt.within_m!r}|{tilt.once}|{self.defensive!r}"
        text = json.dumps(
            [code_version(), self.identity, self.agent.name, self.n_objects, proposal, seed]
        )
        return hashlib.sha256(text.encode()).hexdigest()

    def run(self, seeds: Sequence[int], tilt: Tilt | None) -> list[Flown]:
        """Fly ``seeds`` drawing from ``tilt`` (None: the model), reading stored ones back.

        Each finished episode is stored at once (an interruption loses only those in flight);
        ``on_batch`` hears of every ``CHUNK`` episodes done.
        """
        extra = (self.event, tilt, self.world, self.defensive)
        return self._fly_seeds(seeds, lambda seed: self._key(tilt, seed), fly, extra, _flown)

    def run_split(self, seeds: Sequence[int]) -> list[SplitSeed]:
        """Fly ``split``'s seeds (``fly_split``), reading stored ones back.

        ``flown`` grows by every flight made (or read back); ``on_batch`` hears of every
        ``CHUNK`` seeds done, with the flights so far.
        """
        return self._fly_seeds(
            seeds, self._split_key, fly_split, (self.event, self.world),
            lambda record: SplitSeed(**record), lambda seed: seed.flights,
        )  # fmt: skip

    def _split_key(self, seed: int) -> str:
        from navsim.study.store import code_version

        rule = f"split|{BRANCHING!r}|{COLD!r}"
        text = json.dumps(
            [code_version(), self.identity, self.agent.name, self.n_objects, rule, seed]
        )
        return hashlib.sha256(text.encode()).hexdigest()

    def _fly_seeds(
        self,
        seeds: Sequence[int],
        key: Callable[[int], str],
        function: Callable,
        extra: tuple,
        read_back: Callable[[dict], object],
        flights: Callable[[object], int] = lambda result: 1,
    ) -> list:
        """The results of ``seeds`` in order: stored ones read back, the rest flown.

        ``function(scenario, agent, N, seed, *extra)`` flies a seed the store lacks, in
        ``jobs`` workers; every result is stored at once under ``key(seed)``.

        ``flown`` grows by the ``flights`` of every result; ``on_batch`` hears the flights so
        far after every ``CHUNK`` seeds and at the end.
        """
        out: dict[int, object] = {}
        todo = []
        for seed in seeds:
            stored = None if self.store is None else self.store.get(key(seed))
            if stored is None:
                todo.append(seed)
            else:
                out[seed] = read_back(stored)
        args = (self.scenario, self.agent, self.n_objects)
        if self.jobs == 1:
            results = (function(*args, seed, *extra) for seed in todo)
        else:
            from joblib import Parallel, delayed

            results = Parallel(n_jobs=self.jobs, return_as="generator")(
                delayed(function)(*args, seed, *extra) for seed in todo
            )
        done, so_far = len(out), sum(map(flights, out.values()))
        for seed, result in zip(todo, results, strict=True):
            out[seed] = result
            if self.store is not None:
                self.store.put(key(seed), asdict(result))
            done += 1
            so_far += flights(result)
            if self.on_batch is not None and done % CHUNK == 0:
                self.on_batch(self.flown + so_far)
        self.flown += so_far
        if self.on_batch is not None and len(seeds) % CHUNK:
            self.on_batch(self.flown)
        return [out[seed] for seed in seeds]


def _flown(record: dict) -> Flown:
    return Flown(**{**record, "counts": tuple(tuple(row) for row in record["counts"])})


def estimate(
    runner: Runner,
    method: str,
    *,
    episodes: int | None = None,
    until_rel_halfwidth: float | None = None,
    max_episodes: int = 100_000,
    batch: int = 200,
    proposal: Tilt | None = None,
    rounds: int = 5,
    round_episodes: int = 200,
    elite: float = ELITE,
    smoothing: float = SMOOTHING,
    floor: float = FLOOR,
    first_seed: int = 0,
) -> Estimate:
    """Estimate ``runner.event``'s probability by ``method`` (``METHODS``).

    Args:
        runner: flies the episodes.
        method: "mc", "is" (with ``proposal``) or "ce".
        episodes: the estimate's own episodes (after the cross-entropy rounds, for ce; the
            seeds, for split); or
        until_rel_halfwidth: fly batches until the interval's half-width is at most this
            fraction of the estimate (and an event was seen), or ``max_episodes``.
        max_episodes: the most episodes of the estimate's own under ``until_rel_halfwidth``.
        batch: episodes per batch under ``until_rel_halfwidth``.
        proposal: the ``is`` proposal (``navsim.perception.proposal.tilt_for``).
        rounds: the most cross-entropy rounds.
        round_episodes: episodes per round.
        elite: the fraction of a round that is its elite.
        smoothing: the new proposal's weight in the next.
        floor: the smallest proposal probability as a fraction of the model's.
        first_seed: the first seed flown.

    Seeds: the cross-entropy rounds fly ``round_episodes`` seeds each from ``first_seed`` on
    (as far as they go), the estimate's own episodes the seeds after them.
    """
    p_rows = np.asarray(runner.agent.model.matrix, dtype=float)
    tilt, history, first = None, [], first_seed
    if method == "is":
        tilt = proposal
    if method == "ce":
        q = p_rows.copy()
        for k in range(rounds):
            seeds = range(first, first + round_episodes)
            first += round_episodes
            flown = runner.run(seeds, runner.rows(q))
            ranked = sorted(flown, key=lambda f: (f.closeness, f.seed))
            n_elite = max(1, math.ceil(elite * len(ranked)))
            level = ranked[n_elite - 1].closeness
            # an elite member tied with the rest tells nothing about the event: only those
            # closer than every other episode (all of the elite once it has the event) count
            rest = ranked[n_elite].closeness if n_elite < len(ranked) else math.inf
            chosen = [f for f in ranked[:n_elite] if f.closeness < rest or level == 0.0]
            if any(f.event for f in flown):  # the event itself is the best guide: its episodes
                chosen = [f for f in ranked if f.event]
            history.append(
                {"round": k, "level": level, "elite": len(chosen),
                 "events": sum(f.event for f in flown)}
            )  # fmt: skip
            if chosen:
                q = ce_update(q, p_rows, chosen, smoothing=smoothing, floor=floor)
            if level == 0.0:  # the elite all had the event: Q has found it
                break
        tilt = runner.rows(q)
    if method == "split":
        fly_seeds, summary = runner.run_split, partial(summarize_split, runner.event)
    else:

        def fly_seeds(seeds: Sequence[int]) -> list[Flown]:
            return runner.run(seeds, tilt)

        def summary(own: Sequence[Flown]) -> Estimate:
            return summarize(runner.event, method, own, spent=runner.flown)

    own: list = []
    if episodes is not None:
        own = fly_seeds(range(first, first + episodes))
    else:
        while len(own) < max_episodes:
            size = min(batch, max_episodes - len(own))
            own += fly_seeds(range(first + len(own), first + len(own) + size))
            result = summary(own)
            low, high = result.ci95
            if result.events and (high - low) / 2 <= until_rel_halfwidth * result.probability:
                break
    result = summary(own)
    result.rounds = history
    if method == "ce":
        result.proposal = tilt.matrix.tolist()
    return result


def format_estimate(result: Estimate, *, agent: str, n_objects: int) -> str:
    """The lines ``navsim estimate`` prints."""
    low, high = result.ci95
    interval = {"mc": "Wilson", "split": "normal interval of the mean over seeds"}.get(
        result.method, "normal interval of the weighted mean"
    )
    lines = [
        f"P({result.event}) for {agent} at N = {n_objects} by {result.method}: "
        f"{result.probability:.3g}, 95% interval [{low:.3g}, {high:.3g}] ({interval})",
    ]
    if result.method == "split":
        lines.append(
            f"episodes {result.episodes:,} flown for {result.ess:,.0f} seeds (spines and "
            f"branches; {result.events:,} with the event)"
        )
    else:
        lines.append(
            f"episodes {result.episodes:,} ({result.events:,} with the event among the "
            f"estimate's own), effective sample size {result.ess:,.0f}"
        )
    for r in result.rounds:
        lines.append(
            f"  cross-entropy round {r['round']}: level {r['level']:.3g}, elite {r['elite']}, "
            f"{r['events']} with the event"
        )
    if result.method in ("is", "ce") and result.ess < DEGENERATE * result.events:
        lines.append(
            f"warning: the weights are degenerate (an effective sample size of {result.ess:,.0f} "
            f"for {result.events:,} episodes with the event): a few episodes carry the estimate "
            "and its interval may be too narrow; try --within, --once or more episodes"
        )
    if result.mc_equivalent_episodes is None:
        lines.append("plain Monte Carlo equivalent: none (no event seen, no standard error)")
    else:
        ratio = result.mc_equivalent_episodes / result.episodes
        lines.append(
            f"plain Monte Carlo would need {result.mc_equivalent_episodes:,.0f} episodes for "
            f"the same standard error ({ratio:.3g}x the episodes used)"
        )
    return "\n".join(lines)
