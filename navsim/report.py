"""Aggregate tables with confidence intervals, and the CSV / Parquet exports of a results store.

Per (agent, N), over the seeds:
- completion, unsafe, collision and safe-mission rates with 95% Wilson intervals;
- median completion time of the completed episodes with a 95% percentile-bootstrap interval;
- relative time: the median over seeds where both completed of time / baseline time at the
  same seed (paired; the baseline is the oracle by default);
- SPL (success weighted by path length): the mean over seeds whose ground truth admits a path
  of completed x truth path length / max(flown length, truth path length);
- SCT (success weighted by completion time, Yokoyama et al. 2021): the mean over the same
  seeds of completed x T* / max(T, T*), T the episode's completion time and T* the fastest
  time a double integrator could complete along the ground-truth path from rest
  (``navsim.scoring.min_completion_time_s``). SCT is 1 only for a flight as fast as the
  limits allow along the shortest path; it can rank agents that SPL ties (same path, slower).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from navsim.store import KEY, TIMING_COLUMNS

CONFIDENCE = 0.95
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0
"""Bootstrap intervals use a fixed stream, so a table is the same every time it is made."""


def wilson_interval(successes: int, trials: int) -> tuple[float, float]:
    """95% Wilson score interval of a binomial proportion; (nan, nan) for no trials."""
    if trials == 0:
        return math.nan, math.nan
    ci = stats.binomtest(int(successes), int(trials)).proportion_ci(CONFIDENCE, method="wilson")
    return float(ci.low), float(ci.high)


def median_interval(values: np.ndarray, *, seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """95% percentile-bootstrap interval of the median; (nan, nan) for fewer than two values."""
    values = np.asarray(values, dtype=float)
    if len(values) < 2:
        return math.nan, math.nan
    if np.all(values == values[0]):
        return float(values[0]), float(values[0])
    result = stats.bootstrap(
        (values,),
        np.median,
        n_resamples=BOOTSTRAP_RESAMPLES,
        confidence_level=CONFIDENCE,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


RATES = ("completed", "unsafe", "collided", "safe_mission")
RATE_NAMES = {"completed": "completion", "unsafe": "unsafe", "collided": "collision",
              "safe_mission": "safe_mission"}  # fmt: skip


def summarize(
    episodes: pd.DataFrame, *, agents: list[str] | None = None, baseline: str | None = None
) -> pd.DataFrame:
    """One row per (agent, N) of the finished (status ok) episodes.

    Args:
        episodes: rows of the results store.
        agents: row order of the agents (default: sorted).
        baseline: agent the paired relative time is measured against; None leaves it out.
    """
    ok = episodes[episodes["status"] == "ok"]
    order = agents or sorted(ok["agent"].unique())
    base = None
    if baseline is not None:
        b = ok[(ok["agent"] == baseline) & ok["completed"].astype(bool)]
        base = b.set_index(["n_objects", "seed"])["time_s"]
    rows = []
    for agent in order:
        for n, group in ok[ok["agent"] == agent].groupby("n_objects", sort=True):
            row = {"agent": agent, "n_objects": int(n), "episodes": len(group)}
            for column in RATES:
                k = int(group[column].astype(bool).sum())
                lo, hi = wilson_interval(k, len(group))
                name = RATE_NAMES[column]
                row[f"{name}_rate"] = k / len(group)
                row[f"{name}_lo"], row[f"{name}_hi"] = lo, hi
            done = group[group["completed"].astype(bool)]
            times = done["time_s"].to_numpy(dtype=float)
            row["median_time_s"] = float(np.median(times)) if len(times) else math.nan
            row["median_time_lo"], row["median_time_hi"] = median_interval(times)
            row["relative_time"], row["relative_pairs"] = _relative_time(done, base, n)
            row["spl"], row["spl_episodes"] = _spl(group)
            row["sct"], row["sct_episodes"] = _sct(group)
            rows.append(row)
    return pd.DataFrame(rows)


def _relative_time(done: pd.DataFrame, base: pd.Series | None, n: int) -> tuple[float, int]:
    if base is None or done.empty:
        return math.nan, 0
    ratios = []
    for seed, time_s in zip(done["seed"], done["time_s"]):
        reference = base.get((n, seed))
        if reference is not None and reference > 0:
            ratios.append(time_s / reference)
    return (float(np.median(ratios)) if ratios else math.nan), len(ratios)


def _spl(group: pd.DataFrame) -> tuple[float, int]:
    feasible = group[group["truth_path_m"].notna()]
    if feasible.empty:
        return math.nan, 0
    truth = feasible["truth_path_m"].to_numpy(dtype=float)
    flown = feasible["path_length_m"].to_numpy(dtype=float)
    success = feasible["completed"].astype(bool).to_numpy()
    weights = np.where(success, truth / np.maximum(np.maximum(flown, truth), 1e-12), 0.0)
    return float(weights.mean()), len(feasible)


def _sct(group: pd.DataFrame) -> tuple[float, int]:
    """SCT over the seeds SPL uses; NaN where any of them lacks T* (rows stored before SCT)."""
    if "truth_min_time_s" not in group:
        return math.nan, 0
    feasible = group[group["truth_path_m"].notna()]
    if feasible.empty or feasible["truth_min_time_s"].isna().any():
        return math.nan, 0
    fastest = feasible["truth_min_time_s"].to_numpy(dtype=float)
    taken = feasible["time_s"].to_numpy(dtype=float)
    success = feasible["completed"].astype(bool).to_numpy()
    slowest = np.maximum(taken, fastest)
    ratio = np.divide(fastest, slowest, out=np.ones_like(fastest), where=slowest > 0)
    return float(np.where(success, ratio, 0.0).mean()), len(feasible)


def episode_table(episodes: pd.DataFrame, agents: list[str] | None = None) -> pd.DataFrame:
    """The per-episode table as exported: sorted, without timings and timestamps."""
    drop = [*TIMING_COLUMNS, "finished_at"]
    table = episodes.drop(columns=[c for c in drop if c in episodes.columns])
    if agents:
        rank = {a: i for i, a in enumerate(agents)}
        table = table.assign(_rank=table["agent"].map(lambda a: rank.get(a, len(rank))))
        table = table.sort_values(["_rank", "n_objects", "seed"], kind="stable").drop(
            columns="_rank"
        )
    else:
        table = table.sort_values(["agent", "n_objects", "seed"], kind="stable")
    return table.reset_index(drop=True)


def write_exports(
    folder: str | Path,
    episodes: pd.DataFrame,
    summary: pd.DataFrame,
    agents: list[str] | None = None,
) -> list[Path]:
    """Write episodes.csv, timings.csv and summary.csv (and .parquet where pyarrow exists)."""
    folder = Path(folder)
    tables = {
        "episodes": episode_table(episodes, agents),
        "timings": episodes[[c for c in KEY if c != "scenario_hash"] + list(TIMING_COLUMNS)],
        "summary": summary,
    }
    written = []
    for name, table in tables.items():
        path = folder / f"{name}.csv"
        tmp = path.with_suffix(".csv.tmp")
        table.to_csv(tmp, index=False)
        tmp.replace(path)
        written.append(path)
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return written
    for name in ("episodes", "summary"):
        path = folder / f"{name}.parquet"
        tables[name].to_parquet(path, index=False)
        written.append(path)
    return written


def format_summary(summary: pd.DataFrame) -> str:
    """The summary as a fixed-width text table for the terminal."""

    def rate(row, name):
        return f"{row[f'{name}_rate']:.2f} [{row[f'{name}_lo']:.2f},{row[f'{name}_hi']:.2f}]"

    def seconds(row):
        if math.isnan(row["median_time_s"]):
            return "-"
        if math.isnan(row["median_time_lo"]):
            return f"{row['median_time_s']:.1f}"
        return (
            f"{row['median_time_s']:.1f} [{row['median_time_lo']:.1f},{row['median_time_hi']:.1f}]"
        )

    def number(value, digits=2):
        return (
            "-"
            if value is None or (isinstance(value, float) and math.isnan(value))
            else (f"{value:.{digits}f}")
        )

    header = (
        f"{'agent':<16}{'N':>4}{'eps':>5}  {'completion':<17}{'unsafe':<17}{'collision':<17}"
        f"{'safe mission':<17}{'median time s':<20}{'rel.time':>8}{'SPL':>6}{'SCT':>6}"
    )
    lines = [header, "-" * len(header)]
    for _, row in summary.iterrows():
        lines.append(
            f"{row['agent']:<16}{row['n_objects']:>4}{row['episodes']:>5}  "
            f"{rate(row, 'completion'):<17}{rate(row, 'unsafe'):<17}{rate(row, 'collision'):<17}"
            f"{rate(row, 'safe_mission'):<17}{seconds(row):<20}"
            f"{number(row['relative_time']):>8}{number(row['spl']):>6}"
            f"{number(row.get('sct', math.nan)):>6}"
        )
    return "\n".join(lines)
