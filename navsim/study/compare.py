"""Paired comparisons of two agents over the seeds both flew: is B safer, or faster, than A?

Every agent at a given (N, seed) flies the same world, so two agents' episodes pair up seed by
seed, and a comparison that uses the pairing is sharper than two independent intervals.

For a rate (``safe_mission``, ``completed``, ``unsafe``, ``collided``) and one N, the seeds
both agents flew (status ok for both) form a paired 2x2 table: both had the event, only A,
only B, neither. A row reports

- ``a_rate``, ``b_rate``: the two rates over those seeds;
- ``diff`` = b_rate - a_rate (B minus A: what B changes against the reference A) with its
  95% interval by Newcombe's hybrid score method for paired proportions (``newcombe_paired``);
- ``discordant_ab`` (A had the event, B did not) and ``discordant_ba`` (B had it, A did not);
- ``p_value``: the exact McNemar test, a two-sided binomial test of discordant_ab against
  Binomial(discordant_ab + discordant_ba, 1/2) (``mcnemar_exact``);
- ``p_holm``: Holm's step-down adjustment over every row of the family (``holm``).

For ``time`` the pairs are the seeds where both completed: ``ratio`` is the median over them
of B's completion time / A's, with a 95% percentile-bootstrap interval over seeds
(``navsim.study.report.median_interval``: 2000 resamples, fixed seed); ``discordant_ab`` counts the
seeds on which A took longer, ``discordant_ba`` those on which B did (ties count for neither),
and ``p_value`` is the exact sign test on them, again a two-sided binomial test at 1/2.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
from scipy import stats

from navsim.study.report import CONFIDENCE, median_interval, wilson_interval

if TYPE_CHECKING:
    from navsim.study.results import SweepData

RATE_METRICS = ("safe_mission", "completed", "unsafe", "collided")
"""Per-episode booleans a comparison can count (columns of the results store)."""

METRICS = (*RATE_METRICS, "time")
"""What ``navsim compare --metric`` accepts; ``time`` is the completion time in seconds."""

DEFAULT_METRIC = "safe_mission"

FAMILY_ALPHA = 0.05
"""Family-wise error rate at which a Holm-adjusted p-value is marked in the text table."""

CI_METHOD = "Newcombe hybrid score (paired)"
TIME_CI_METHOD = "percentile bootstrap of the median ratio"

COLUMNS = (
    "metric",
    "agent_a",
    "agent_b",
    "n_objects",
    "n_pairs",
    "a_rate",
    "b_rate",
    "diff",
    "diff_lo",
    "diff_hi",
    "a_median_s",
    "b_median_s",
    "ratio",
    "ratio_lo",
    "ratio_hi",
    "discordant_ab",
    "discordant_ba",
    "p_value",
    "p_holm",
)
"""Columns of a comparison table, in order; unused ones (time for a rate, rates for time) NaN."""


def mcnemar_exact(discordant_ab: int, discordant_ba: int) -> float:
    """Two-sided exact McNemar p-value from the discordant pair counts.

    Under the null hypothesis (both agents have the same rate) each discordant pair is A-only
    or B-only with probability 1/2, so the p-value is that of a two-sided binomial test of
    ``discordant_ab`` successes in ``discordant_ab + discordant_ba`` trials at 1/2
    (``scipy.stats.binomtest``). Concordant pairs carry no information about the difference.

    Returns:
        The p-value in (0, 1]; 1 when there is no discordant pair.
    """
    b, c = int(discordant_ab), int(discordant_ba)
    if b < 0 or c < 0:
        raise ValueError(f"discordant counts must be >= 0, got {b}, {c}")
    if b + c == 0:
        return 1.0
    return float(stats.binomtest(b, b + c, 0.5, alternative="two-sided").pvalue)


def newcombe_paired(n11: int, n12: int, n21: int, n22: int) -> tuple[float, float]:
    """95% interval of p1 - p2 for paired proportions: Newcombe's hybrid score method.

    The table: ``n11`` pairs where both members had the event, ``n12`` only the first, ``n21``
    only the second, ``n22`` neither; p1 = (n11 + n12) / n, p2 = (n11 + n21) / n. This is
    method 10 of R. G. Newcombe, "Improved confidence intervals for the difference between
    binomial proportions based on paired data", Statistics in Medicine 17 (1998) 2635-2650,
    in the form M. W. Fagerland, S. Lydersen and P. Laake recommend ("Recommended tests and
    confidence intervals for paired binomial proportions", Statistics in Medicine 33 (2014)
    2850-2875; their "Newcombe square-and-add"): the Wilson score intervals (l1, u1) and
    (l2, u2) of the two marginal proportions are combined as

        lower = d - sqrt((p1 - l1)^2 + (u2 - p2)^2 - 2 phi (p1 - l1)(u2 - p2))
        upper = d + sqrt((p2 - l2)^2 + (u1 - p1)^2 - 2 phi (p2 - l2)(u1 - p1))

    with d = p1 - p2 and phi the correlation of the pairs corrected for continuity: with
    A = n11 n22 - n12 n21, phi = (A - n/2) / sqrt(product of the four margins) when
    A > n/2, 0 when 0 <= A <= n/2, A / sqrt(...) when A < 0, and 0 when a margin is empty.
    The interval always lies within [-1, 1]; it is not symmetric about d.

    Returns:
        (lower, upper); (nan, nan) for an empty table.
    """
    counts = [int(x) for x in (n11, n12, n21, n22)]
    if min(counts) < 0:
        raise ValueError(f"cell counts must be >= 0, got {counts}")
    n11, n12, n21, n22 = counts
    n = n11 + n12 + n21 + n22
    if n == 0:
        return math.nan, math.nan
    first, second = n11 + n12, n11 + n21
    p1, p2 = first / n, second / n
    l1, u1 = wilson_interval(first, n)
    l2, u2 = wilson_interval(second, n)
    margins = (n11 + n12) * (n21 + n22) * (n11 + n21) * (n12 + n22)
    phi = 0.0
    if margins > 0:
        a = n11 * n22 - n12 * n21
        if a > n / 2:
            phi = (a - n / 2) / math.sqrt(margins)
        elif a < 0:
            phi = a / math.sqrt(margins)
    d = p1 - p2
    down1, up2 = p1 - l1, u2 - p2
    down2, up1 = p2 - l2, u1 - p1
    lower = d - math.sqrt(max(0.0, down1**2 + up2**2 - 2 * phi * down1 * up2))
    upper = d + math.sqrt(max(0.0, down2**2 + up1**2 - 2 * phi * down2 * up1))
    return max(-1.0, lower), min(1.0, upper)


def holm(p_values: Sequence[float]) -> np.ndarray:
    """Holm's step-down adjusted p-values, in the input order.

    With the m finite p-values sorted ascending, p_(1) <= ... <= p_(m), the adjusted value of
    p_(i) is min(1, max over j <= i of (m - j + 1) p_(j)) (S. Holm, "A simple sequentially
    rejective multiple test procedure", Scand. J. Statist. 6 (1979) 65-70): rejecting where
    it is below alpha controls the family-wise error rate at alpha. NaN entries (rows with no
    pairs) are not part of the family and stay NaN.
    """
    p = np.asarray(p_values, dtype=float)
    if np.any((p < 0) | (p > 1)):
        raise ValueError(f"p-values must lie in [0, 1], got {p.tolist()}")
    out = np.full(p.shape, np.nan)
    finite = np.flatnonzero(np.isfinite(p))
    m = len(finite)
    if m == 0:
        return out
    order = finite[np.argsort(p[finite], kind="stable")]
    scaled = (m - np.arange(m)) * p[order]
    out[order] = np.minimum(1.0, np.maximum.accumulate(scaled))
    return out


def paired_values(episodes: pd.DataFrame, agent: str, metric: str) -> pd.Series:
    """One agent's per-episode outcome, indexed by (n_objects, seed), status-ok rows only.

    For a rate metric the values are booleans; for ``time`` the completion time in seconds of
    the completed episodes (the others are left out).
    """
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {', '.join(METRICS)}, got {metric!r}")
    rows = episodes[(episodes["agent"] == agent) & (episodes["status"] == "ok")]
    if metric == "time":
        rows = rows[rows["completed"].astype(bool)]
        values = rows["time_s"].astype(float)
    else:
        values = rows[metric].astype(bool)
    return pd.Series(values.to_numpy(), index=pd.MultiIndex.from_frame(rows[["n_objects", "seed"]]))


def compare(
    episodes: pd.DataFrame,
    pairs: Sequence[tuple[str, str]],
    *,
    metric: str = DEFAULT_METRIC,
    objects: Sequence[int] | None = None,
) -> pd.DataFrame:
    """The paired comparison of each (A, B) in ``pairs`` at every N both flew.

    Args:
        episodes: rows of the results store (``ResultStore.episodes``).
        pairs: (reference A, compared B) agent pairs, in row order.
        metric: one of ``METRICS``.
        objects: the N values to compare (default: every N both agents of a pair flew).

    Returns:
        One row per (pair, N) with the columns ``COLUMNS``; ``p_holm`` adjusts over every
        row of this table (one family). N values where the two agents share no seed give no
        row.
    """
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {', '.join(METRICS)}, got {metric!r}")
    rows = []
    for agent_a, agent_b in pairs:
        a = paired_values(episodes, agent_a, metric)
        b = paired_values(episodes, agent_b, metric)
        shared = a.index.intersection(b.index)  # for time: the seeds both completed
        n_values = sorted({int(n) for n, _ in shared})
        if objects is not None:
            n_values = [n for n in n_values if n in set(objects)]
        for n in n_values:
            keys = [k for k in shared if k[0] == n]
            x, y = a.loc[keys].to_numpy(), b.loc[keys].to_numpy()
            row = _time_row(x, y) if metric == "time" else _rate_row(x, y)
            rows.append({"metric": metric, "agent_a": agent_a, "agent_b": agent_b,
                         "n_objects": n, **row})  # fmt: skip
    table = pd.DataFrame(rows, columns=list(COLUMNS))
    table["p_holm"] = holm(table["p_value"].to_numpy(dtype=float)) if len(table) else []
    return table


def _rate_row(a: np.ndarray, b: np.ndarray) -> dict:
    a, b = a.astype(bool), b.astype(bool)
    both, a_only = int(np.sum(a & b)), int(np.sum(a & ~b))
    b_only, neither = int(np.sum(~a & b)), int(np.sum(~a & ~b))
    n = len(a)
    lo, hi = newcombe_paired(both, b_only, a_only, neither)  # p1 = B, p2 = A: diff = B - A
    return {
        "n_pairs": n,
        "a_rate": float(a.mean()),
        "b_rate": float(b.mean()),
        "diff": (b_only - a_only) / n,
        "diff_lo": lo,
        "diff_hi": hi,
        "discordant_ab": a_only,
        "discordant_ba": b_only,
        "p_value": mcnemar_exact(a_only, b_only),
    }


def _time_row(a: np.ndarray, b: np.ndarray) -> dict:
    a, b = a.astype(float), b.astype(float)
    ratios = b / a
    lo, hi = median_interval(ratios)
    a_slower, b_slower = int(np.sum(a > b)), int(np.sum(b > a))
    return {
        "n_pairs": len(a),
        "a_median_s": float(np.median(a)),
        "b_median_s": float(np.median(b)),
        "ratio": float(np.median(ratios)),
        "ratio_lo": lo,
        "ratio_hi": hi,
        "discordant_ab": a_slower,
        "discordant_ba": b_slower,
        "p_value": mcnemar_exact(a_slower, b_slower),
    }


def against_first(agents: Sequence[str]) -> list[tuple[str, str]]:
    """(first, other) for every other agent: ``--agents A,B,C`` compares B and C against A."""
    return [(agents[0], other) for other in agents[1:]]


def scenario_references(scenario_text: str) -> tuple[list[str], list[tuple[str, str]]]:
    """The ``[sweep] compare_to`` agents and ``compare_pairs`` a stored scenario text names.

    ``compare_to`` is a name or a list of names; ``compare_pairs`` a list of [A, B] pairs.
    Text that is not TOML, or entries of the wrong shape, give nothing (the scenario loader
    refused such files before they were run).
    """
    try:
        sweep = tomllib.loads(scenario_text).get("sweep", {})
    except tomllib.TOMLDecodeError:
        return [], []
    value = sweep.get("compare_to", [])
    names = [value] if isinstance(value, str) else [v for v in value if isinstance(v, str)]
    pairs = [
        (p[0], p[1])
        for p in sweep.get("compare_pairs", [])
        if isinstance(p, list) and len(p) == 2 and all(isinstance(x, str) for x in p)
    ]
    return names, pairs


def sweep_comparisons(
    episodes: pd.DataFrame,
    agents: Sequence[str],
    references: Sequence[str | None],
    *,
    pairs: Sequence[tuple[str, str]] = (),
    metrics: Sequence[str] = METRICS,
) -> pd.DataFrame:
    """Every agent against each reference agent, and the given pairs, for every metric.

    Each (family, metric) table is one Holm family: ``family`` is ``"against REFERENCE"``
    for every agent against one reference, ``"pairs"`` for the explicit pairs.

    Args:
        episodes: rows of the results store.
        agents: the agents in table order.
        references: reference agents (the baseline, ``compare_to``); absent ones (None, or
            not in ``agents``) are skipped.
        pairs: explicit (A, B) pairs (``compare_pairs``); those with an absent agent are
            skipped.
        metrics: the metrics to compare (default: all of ``METRICS``).

    Returns:
        The rows of ``compare`` with a leading ``family`` column.
    """
    groups = [
        (f"against {reference}", [(reference, agent) for agent in agents if agent != reference])
        for reference in dict.fromkeys(r for r in references if r is not None and r in agents)
    ]
    groups.append(("pairs", [(a, b) for a, b in pairs if a in agents and b in agents]))
    tables = []
    for family, members in groups:
        for metric in metrics if members else ():
            table = compare(episodes, members, metric=metric)
            if len(table):
                tables.append(table.assign(family=family))
    if not tables:
        return pd.DataFrame(columns=["family", *COLUMNS])
    table = pd.concat(tables, ignore_index=True)
    return table[["family", *COLUMNS]]


def sweep_data_comparisons(data: SweepData) -> pd.DataFrame:
    """``sweep_comparisons`` of a sweep folder read back by ``navsim.figures.sweep.read_sweep``.

    The references are the scenario's ``baseline`` and its ``[sweep] compare_to`` agents, the
    pairs its ``[sweep] compare_pairs``.
    """
    names, pairs = scenario_references(data.manifest.get("scenario_text", ""))
    order = data.agents or list(dict.fromkeys(data.summary.get("agent", [])))
    return sweep_comparisons(data.episodes, order, [data.baseline, *names], pairs=pairs)


def families(table: pd.DataFrame) -> list[tuple[str, pd.DataFrame]]:
    """(family, rows) of a ``sweep_comparisons`` table per (family, metric), in order.

    Each is one Holm family.
    """
    if table.empty:
        return []
    keys = list(dict.fromkeys(zip(table["family"], table["metric"])))
    return [
        (f, table[(table["family"] == f) & (table["metric"] == m)].reset_index(drop=True))
        for f, m in keys
    ]


def format_sweep_comparisons(
    table: pd.DataFrame, *, metrics: Sequence[str] = (DEFAULT_METRIC,)
) -> str:
    """The ``metrics`` tables of ``sweep_comparisons``, one per family, as text."""
    blocks = [
        f"{family}: " + format_comparison(part)
        for family, part in families(table)
        if part["metric"].iloc[0] in metrics
    ]
    return "\n\n".join(blocks)


def write_comparison_csv(folder: str | Path, table: pd.DataFrame) -> Path:
    """Write ``table`` to FOLDER/comparison.csv (through a temporary file) and return the path."""
    path = Path(folder) / "comparison.csv"
    tmp = path.with_suffix(".csv.tmp")
    table.to_csv(tmp, index=False)
    tmp.replace(path)
    return path


def json_value(value: object) -> object:
    """A table cell as JSON takes it: numpy numbers as Python's, NaN as None."""
    if isinstance(value, float | np.floating):
        return None if math.isnan(value) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    return value


def json_rows(table: pd.DataFrame) -> list[dict]:
    """The table as one plain dict per row (intervals as [lo, hi], NaN as None), for --json."""
    plain = json_value
    out = []
    for record in table.to_dict("records"):
        row = {key: plain(record[key]) for key in ("n_objects", "agent_a", "agent_b", "metric")}
        row["n_pairs"] = plain(record["n_pairs"])
        for key in ("a_rate", "b_rate", "diff"):
            row[key] = plain(record[key])
        row["diff_ci95"] = [plain(record["diff_lo"]), plain(record["diff_hi"])]
        for key in ("a_median_s", "b_median_s", "ratio"):
            row[key] = plain(record[key])
        row["ratio_ci95"] = [plain(record["ratio_lo"]), plain(record["ratio_hi"])]
        for key in ("discordant_ab", "discordant_ba", "p_value", "p_holm"):
            row[key] = plain(record[key])
        row["ci_method"] = TIME_CI_METHOD if record["metric"] == "time" else CI_METHOD
        row["test"] = "exact sign test" if record["metric"] == "time" else "exact McNemar"
        out.append(row)
    return out


def format_p(p: float) -> str:
    """A p-value for a table: 3 decimals, or 2 significant digits below 0.001."""
    if p is None or math.isnan(p):
        return "-"
    return f"{p:.3f}" if p >= 0.001 else f"{p:.1e}"


def format_comparison(table: pd.DataFrame) -> str:
    """One metric's comparison table as fixed-width text, with a header saying what it shows.

    Raises:
        ValueError: for a table holding several metrics.
    """
    metrics = sorted(set(table["metric"]))
    if len(metrics) != 1:
        raise ValueError(f"format one metric at a time, got {metrics}")
    metric = metrics[0]
    width = max(8, *(len(str(a)) + 2 for a in (*table["agent_a"], *table["agent_b"])))
    level = round(CONFIDENCE * 100)
    if metric == "time":
        title = (
            f"time: B / A completion time over the seeds both completed: median ratio with "
            f"{level}% percentile-bootstrap interval; p: exact sign test on who was slower; "
            f"p_holm: Holm over these {len(table)} rows (* below {FAMILY_ALPHA})"
        )
        head = (
            f"{'agent A':<{width}}{'agent B':<{width}}{'N':>4}{'pairs':>6}  {'A med s':>8}"
            f"{'B med s':>8}  {'B/A [95% CI]':<20}{'A slower':>9}{'B slower':>9}"
            f"{'p':>9}{'p_holm':>9}"
        )
    else:
        title = (
            f"{metric}: rate of B - rate of A over the seeds both flew, {level}% interval by "
            f"Newcombe's hybrid score method for paired proportions; p: exact McNemar; "
            f"p_holm: Holm over these {len(table)} rows (* below {FAMILY_ALPHA})"
        )
        head = (
            f"{'agent A':<{width}}{'agent B':<{width}}{'N':>4}{'pairs':>6}  {'A':>5}{'B':>6}  "
            f"{'B-A [95% CI]':<22}{'A only':>7}{'B only':>7}{'p':>9}{'p_holm':>9}"
        )
    lines = [title, head, "-" * len(head)]
    for _, row in table.iterrows():
        mark = " *" if row["p_holm"] < FAMILY_ALPHA else ""
        start = f"{row['agent_a']:<{width}}{row['agent_b']:<{width}}{row['n_objects']:>4}"
        start += f"{row['n_pairs']:>6}  "
        if metric == "time":
            ci = f"{row['ratio']:.2f} [{_bound(row['ratio_lo'])},{_bound(row['ratio_hi'])}]"
            middle = f"{row['a_median_s']:>8.1f}{row['b_median_s']:>8.1f}  {ci:<20}"
            counts = f"{row['discordant_ab']:>9}{row['discordant_ba']:>9}"
        else:
            ci = f"{row['diff']:+.2f} [{row['diff_lo']:+.2f},{row['diff_hi']:+.2f}]"
            middle = f"{row['a_rate']:>5.2f}{row['b_rate']:>6.2f}  {ci:<22}"
            counts = f"{row['discordant_ab']:>7}{row['discordant_ba']:>7}"
        tail = f"{format_p(row['p_value']):>9}{format_p(row['p_holm']):>9}{mark}"
        lines.append(start + middle + counts + tail)
    return "\n".join(lines)


def _bound(value: float) -> str:
    return "-" if math.isnan(value) else f"{value:.2f}"
