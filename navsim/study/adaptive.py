"""Seeds until the intervals are tight: a sweep run in blocks of seeds until it is precise enough.

``sweep_until_halfwidth`` runs seeds 0..B-1, then 0..2B-1, ... (``run_sweep`` on the same
scenario with a growing seed count, so each block computes only its new episodes) until the 95%
Wilson interval of the chosen rate has a half-width of at most W in every (agent, N) cell, or
the seed count reaches M. The half-width of a cell is half the width of its interval,
(high - low) / 2 (the Wilson interval is not symmetric about the rate).

Every episode is a pure function of (scenario, agent, N, seed) and the stopping rule only looks
at the store, so the result is exactly the plain sweep with the final seed count, and a rerun of
the same command on the same folder resumes: the blocks already in the store cost nothing and
their stopping decisions come out the same.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from navsim.study.report import wilson_interval
from navsim.study.results import label_variants
from navsim.study.scenario import ScenarioFile, with_overrides
from navsim.study.store import ResultStore
from navsim.study.sweep import SweepOutcome, run_sweep

HALFWIDTH_METRICS = ("completed", "unsafe", "collided", "safe_mission")
"""Rates whose intervals can decide when to stop (columns of the results store)."""

DEFAULT_METRIC = "safe_mission"
DEFAULT_BLOCK = 10
"""Seeds added per block."""

DEFAULT_MAX_SEEDS = 400
"""Upper bound on the seed count. Every rate's half-width is within 0.1 from 93 seeds and within
0.05 from 381 (the worst case, a rate near 1/2); a rate of 0 or 1 needs 16 and 35."""


def wilson_halfwidth(successes: int, trials: int) -> float:
    """Half the width of the 95% Wilson interval; infinite for no trials."""
    if trials == 0:
        return math.inf
    lo, hi = wilson_interval(successes, trials)
    return (hi - lo) / 2


def halfwidths(
    episodes: pd.DataFrame,
    agents: Sequence[str],
    objects: Sequence[int],
    *,
    metric: str = DEFAULT_METRIC,
    seeds: int,
    variants: Sequence[str] | None = None,
) -> pd.DataFrame:
    """Per (agent, N) cell: episodes, events and the Wilson half-width over seeds 0..seeds-1.

    Only status-ok episodes count; a cell without any has an infinite half-width. With
    ``variants`` (names in the episodes' ``variant`` column) a cell is (variant, agent, N).

    Returns:
        Columns agent, n_objects, episodes, events, halfwidth (``variant`` first, with
        ``variants``), one row per cell in the order of variants, ``agents``, ``objects``.
    """
    if metric not in HALFWIDTH_METRICS:
        raise ValueError(f"metric must be one of {', '.join(HALFWIDTH_METRICS)}, got {metric!r}")
    ok = episodes[(episodes["status"] == "ok") & (episodes["seed"] < seeds)]
    variants = list(variants) if variants is not None else [None]
    rows = []
    for variant in variants:
        inside = ok if variant is None else ok[ok["variant"] == variant]
        for agent in agents:
            for n in objects:
                cell = inside[(inside["agent"] == agent) & (inside["n_objects"] == n)]
                events = int(cell[metric].astype(bool).sum())
                rows.append(
                    {
                        **({} if variant is None else {"variant": variant}),
                        "agent": agent,
                        "n_objects": int(n),
                        "episodes": len(cell),
                        "events": events,
                        "halfwidth": wilson_halfwidth(events, len(cell)),
                    }
                )
    columns = ["agent", "n_objects", "episodes", "events", "halfwidth"]
    return pd.DataFrame(rows, columns=columns if variants == [None] else ["variant", *columns])


@dataclass
class SeedsOutcome(SweepOutcome):
    """What an adaptive sweep did: the ``SweepOutcome`` of all its blocks, and where it stopped.

    Attributes:
        seeds: the final seed count (seeds 0..seeds-1 are in the store).
        widest: the largest half-width over the cells at that count.
        widest_cell: (agent, N) of that cell.
        widest_variant: its variant, in a sweep with ``[sweep.vary]`` variants (else None).
        reached: whether every half-width is within the target.
    """

    seeds: int = 0
    widest: float = math.inf
    widest_cell: tuple[str, int] | None = None
    reached: bool = False
    widest_variant: str | None = None


def sweep_until_halfwidth(
    spec: ScenarioFile,
    folder: str | Path,
    *,
    halfwidth: float,
    metric: str = DEFAULT_METRIC,
    block: int = DEFAULT_BLOCK,
    max_seeds: int = DEFAULT_MAX_SEEDS,
    on_block: Callable[[int, pd.DataFrame], None] | None = None,
    **sweep_options,
) -> SeedsOutcome:
    """Run ``spec`` in blocks of ``block`` seeds until every cell's half-width <= ``halfwidth``.

    Args:
        spec: the scenario (agents and N as given; its seed count is ignored).
        folder: the output folder, as for ``run_sweep``.
        halfwidth: the target half-width of the 95% Wilson interval, in (0, 1).
        metric: the rate the intervals are of (``HALFWIDTH_METRICS``).
        block: seeds added per block (>= 1).
        max_seeds: stop at this many seeds even if an interval is still wider.
        on_block: called after each block with (seed count, ``halfwidths`` table).
        **sweep_options: passed to ``run_sweep`` (jobs, backend, scheduler, progress, command,
            episode_timeout_s, recompute); ``recompute`` applies to the first block only.

    Returns:
        The combined outcome. It stops early, without deciding, when a block is interrupted
        or has failed episodes (a rerun retries them and goes on).

    Raises:
        ValueError: for a target, block or maximum out of range, or an unknown metric.
    """
    if not 0 < halfwidth < 1:
        raise ValueError(f"halfwidth must lie in (0, 1), got {halfwidth}")
    if block < 1 or max_seeds < 1:
        raise ValueError(f"block and max_seeds must be >= 1, got {block}, {max_seeds}")
    if metric not in HALFWIDTH_METRICS:
        raise ValueError(f"metric must be one of {', '.join(HALFWIDTH_METRICS)}, got {metric!r}")
    seeds = min(block, max_seeds)
    ran = errors = crashed = timed_out = 0
    elapsed = 0.0
    while True:
        outcome = run_sweep(with_overrides(spec, seeds=seeds), folder, **sweep_options)
        sweep_options["recompute"] = False  # the first block cleared the store, if asked
        earlier, ran = ran, ran + outcome.ran
        errors += outcome.errors
        crashed += outcome.crashed
        timed_out += outcome.timed_out
        elapsed += outcome.elapsed_s
        result = SeedsOutcome(
            total=outcome.total,
            skipped=outcome.skipped - earlier,
            ran=ran,
            errors=errors,
            elapsed_s=elapsed,
            interrupted=outcome.interrupted,
            workers=outcome.workers,
            crashed=crashed,
            timed_out=timed_out,
            seeds=seeds,
        )
        if outcome.interrupted or outcome.errors:
            return result
        store = ResultStore(folder)
        try:
            episodes, manifest = store.episodes(), store.manifest()
        finally:
            store.close()
        names = [v.name for v in spec.variants] if spec.varied else None
        if names is not None:
            episodes = label_variants(episodes, manifest)
        table = halfwidths(
            episodes, spec.run_agents, spec.objects, metric=metric, seeds=seeds, variants=names
        )
        widest = table.loc[table["halfwidth"].idxmax()]
        result.widest = float(widest["halfwidth"])
        result.widest_cell = (str(widest["agent"]), int(widest["n_objects"]))
        if names is not None:
            result.widest_variant = str(widest["variant"])
        result.reached = result.widest <= halfwidth
        if on_block is not None:
            on_block(seeds, table)
        if result.reached or seeds >= max_seeds:
            return result
        seeds = min(seeds + block, max_seeds)
