"""Aggregate tables with confidence intervals, and the CSV / Parquet exports of a results store.

Per (agent, N), over the seeds:
- completion, unsafe, collision, safe-mission, stuck and timeout rates with 95% Wilson
  intervals, each also over the feasible worlds only (those whose ground truth admits a path:
  elsewhere no agent can complete a safe mission);
- the unsafe rate decomposed by cause (``UNSAFE_CAUSES``: a collision's cause where the drone
  collided, else the cause of its first intrusion), the parts summing to the unsafe rate;
- the share of flight time spent on ways out of blocked regions;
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

from navsim.scoring import COLLISION_CAUSES, INTRUSION_CAUSES
from navsim.study.store import KEY, TIMING_COLUMNS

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


RATES = ("completed", "unsafe", "collided", "safe_mission", "stuck", "timeout")
RATE_NAMES = {"completed": "completion", "unsafe": "unsafe", "collided": "collision",
              "safe_mission": "safe_mission", "stuck": "stuck", "timeout": "timeout"}  # fmt: skip

UNSAFE_CAUSES: tuple[str, ...] = tuple(
    [f"collision_{c}" for c in COLLISION_CAUSES] + [f"intrusion_{c}" for c in INTRUSION_CAUSES]
)
"""Why an unsafe episode was unsafe: its collision's cause, else its first intrusion's."""


def unsafe_cause(episodes: pd.DataFrame) -> pd.Series:
    """Per episode, one of ``UNSAFE_CAUSES``, or None for a safe episode."""
    collided = episodes["collided"].astype(bool)
    collision = "collision_" + episodes["collision_cause"].astype(str)
    intrusion = "intrusion_" + episodes["intrusion_cause"].astype(str)
    intruded = episodes["intruded"].astype(bool)
    cause = np.where(collided, collision, np.where(intruded, intrusion, None))
    return pd.Series(cause, index=episodes.index, dtype=object)


def _flags(group: pd.DataFrame) -> dict[str, np.ndarray]:
    """The per-episode booleans every rate counts."""
    flags = {c: group[c].astype(bool).to_numpy() for c in ("completed", "unsafe", "collided",
                                                          "safe_mission")}  # fmt: skip
    flags["stuck"] = (group["outcome"] == "stuck").to_numpy()
    flags["timeout"] = (group["outcome"] == "timeout").to_numpy()
    return flags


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
            verdict = group["truth_feasible"]
            feasible = (verdict == True).fillna(False).to_numpy(dtype=bool)  # noqa: E712
            row = {
                "agent": agent,
                "n_objects": int(n),
                "episodes": len(group),
                "feasible_worlds": int(feasible.sum()),
                "undecided_worlds": int(verdict.isna().sum()),
            }
            flags = _flags(group)
            for column in RATES:
                name = RATE_NAMES[column]
                for suffix, mask in (("", slice(None)), ("_feasible", feasible)):
                    hits, trials = int(flags[column][mask].sum()), len(flags[column][mask])
                    lo, hi = wilson_interval(hits, trials)
                    row[f"{name}{suffix}_rate"] = hits / trials if trials else math.nan
                    row[f"{name}{suffix}_lo"], row[f"{name}{suffix}_hi"] = lo, hi
            causes = unsafe_cause(group).value_counts()
            for cause in UNSAFE_CAUSES:
                row[f"unsafe_{cause}_rate"] = int(causes.get(cause, 0)) / len(group)
            flown = np.where(
                group["outcome"] == "stuck", group["stuck_since_s"], group["time_s"]
            ).astype(float)
            total = float(flown.sum())
            row["escape_share"] = float(group["escape_time_s"].sum()) / total if total else 0.0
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
    first = []  # a variant sweep's rows stay grouped by variant, in the order given
    if "variant" in table.columns:
        order = {v: i for i, v in enumerate(dict.fromkeys(table["variant"]))}
        table = table.assign(_variant=table["variant"].map(order))
        first = ["_variant"]
    if agents:
        rank = {a: i for i, a in enumerate(agents)}
        table = table.assign(_rank=table["agent"].map(lambda a: rank.get(a, len(rank))))
        keys = [*first, "_rank", "n_objects", "seed"]
    else:
        keys = [*first, "agent", "n_objects", "seed"]
    table = table.sort_values(keys, kind="stable")
    return table.drop(columns=[c for c in ("_variant", "_rank") if c in table]).reset_index(
        drop=True
    )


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
        "timings": episodes[
            ["variant"] * ("variant" in episodes.columns)
            + [c for c in KEY if c != "scenario_hash"]
            + list(TIMING_COLUMNS)
        ],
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
        f"{'agent':<16}{'N':>4}{'eps':>5}{'feas':>5}  {'completion':<17}{'unsafe':<17}"
        f"{'collision':<17}{'safe mission':<17}{'median time s':<20}{'rel.time':>8}{'SPL':>6}"
        f"{'SCT':>6}"
    )
    lines = [header, "-" * len(header)]
    for _, row in summary.iterrows():
        lines.append(
            f"{row['agent']:<16}{row['n_objects']:>4}{row['episodes']:>5}"
            f"{row['feasible_worlds']:>5}  "
            f"{rate(row, 'completion'):<17}{rate(row, 'unsafe'):<17}{rate(row, 'collision'):<17}"
            f"{rate(row, 'safe_mission'):<17}{seconds(row):<20}"
            f"{number(row['relative_time']):>8}{number(row['spl']):>6}"
            f"{number(row.get('sct', math.nan)):>6}"
        )
    return "\n".join(lines)


_CAUSE_HEADINGS = {
    "collision_unseen": "c:unseen",
    "collision_missed": "c:missed",
    "collision_late": "c:late",
    "collision_planner": "c:planner",
    "intrusion_unseen": "i:unseen",
    "intrusion_misclassified": "i:miscl",
    "intrusion_late": "i:late",
    "intrusion_trapped": "i:trapped",
    "intrusion_tracking": "i:track",
}


def format_causes(summary: pd.DataFrame) -> str:
    """Why missions ended and why they were unsafe, as a fixed-width text table.

    Per (agent, N): the feasible worlds, the stuck and timeout rates, the unsafe rate and its
    parts by cause (c: collision, i: first intrusion), and the share of flight on ways out.
    """
    headings = [_CAUSE_HEADINGS[c] for c in UNSAFE_CAUSES]
    header = (
        f"{'agent':<16}{'N':>4}{'feas':>7}{'stuck':>7}{'t/out':>7}{'unsafe':>8}  "
        + "".join(f"{h:>10}" for h in headings)
        + f"{'escape':>8}"
    )
    lines = [header, "-" * len(header)]
    for _, row in summary.iterrows():
        parts = "".join(f"{row[f'unsafe_{c}_rate']:>10.2f}" for c in UNSAFE_CAUSES)
        lines.append(
            f"{row['agent']:<16}{row['n_objects']:>4}"
            f"{str(row['feasible_worlds']) + '/' + str(row['episodes']):>7}"
            f"{row['stuck_rate']:>7.2f}{row['timeout_rate']:>7.2f}{row['unsafe_rate']:>8.2f}  "
            f"{parts}{row['escape_share']:>8.2f}"
        )
    return "\n".join(lines)


def format_variants(variant_summary: pd.DataFrame, metric: str = "safe_mission") -> str:
    """A text table of one rate per (variant, agent) and N, for a sweep with variants.

    ``metric`` is a rate of ``summarize`` (``safe_mission``, ``completion``, ``unsafe``,
    ``collision``); each cell is the rate with its 95% Wilson interval.
    """
    ns = sorted(variant_summary["n_objects"].unique())
    width = max(len("variant"), *(len(str(v)) for v in variant_summary["variant"]))
    agent_width = max(len("agent"), *(len(str(a)) for a in variant_summary["agent"]))
    head = f"{'variant':<{width}} {'agent':<{agent_width}} " + " ".join(
        f"{'N=' + str(n):>18}" for n in ns
    )
    lines = [head, "-" * len(head)]
    for (variant, agent), rows in variant_summary.groupby(["variant", "agent"], sort=False):
        by_n = rows.set_index("n_objects")
        cells = []
        for n in ns:
            if n not in by_n.index:
                cells.append(f"{'-':>18}")
                continue
            row = by_n.loc[n]
            rate, lo, hi = row[f"{metric}_rate"], row[f"{metric}_lo"], row[f"{metric}_hi"]
            cells.append(f"{rate:>6.2f} [{lo:.2f},{hi:.2f}]")
        lines.append(f"{variant:<{width}} {agent:<{agent_width}} " + " ".join(cells))
    return "\n".join(lines)
