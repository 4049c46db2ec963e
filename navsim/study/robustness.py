"""Does a conclusion survive the simulator's own choices? One paired comparison per variant.

A sweep with variants (``[sweep.vary]``) flies the base scenario and each variant of it; the
episodes carry a string column ``variant`` (``"base"`` for the base scenario, else the
variant's name such as ``"perception.range_m=20"``). A frame without that column is one
variant, ``"base"``. Within a variant every agent at a given (N, seed) flies the same world, so
two agents pair up seed by seed exactly as in ``navsim compare``; across variants nothing is
paired (a variant changes the worlds or what the agents do in them).

``robustness`` compares agent B against agent A on one rate metric (``RATE_METRICS``) for
every (variant, N): each row is the row ``navsim.study.compare.compare`` gives for the pair
within that variant (rates in [0, 1] over the seeds both flew with status ok, ``diff`` =
b_rate - a_rate with its 95% Newcombe paired interval, the exact McNemar p on the discordant
seeds), with

- ``p_holm``: Holm's step-down adjustment over every row of the table, all variants x N
  together (one family), so "significant after Holm" holds for the whole robustness claim;
- ``kendall_tau``: Kendall's tau-b (``scipy.stats.kendalltau``, its default) between every
  agent's rate of the metric in the variant and the same agent's rate in the base scenario at
  the same N, over the agents that flew both (``tau_agents`` of them). Each agent's rate is
  over all its status-ok episodes at that (variant, N), as in the summary table, not only the
  seeds the pair shares. Tau-b corrects for ties: tied rates on either side count as neither
  concordant nor discordant and shrink the denominator. Tau is NaN for the base itself, for a
  variant with no base rows at that N, where fewer than two agents flew both, and where either
  side's rates are all equal (a ranking with no order).

Direction: ``diff`` is always B - A. Which sign is better depends on the metric
(``HIGHER_IS_BETTER``): for ``safe_mission`` and ``completed`` a higher rate is better, so a
positive diff means B is better; for ``unsafe`` and ``collided`` a lower rate is better, so a
negative diff means B is better. ``verdicts`` reads the signs this way.

Invariants of a table: one row per (variant, N) at which A and B share at least one seed
(other (variant, N) give no row); rows in variant order ("base" first, then the order of first
appearance in the episodes), N ascending within a variant; ``diff_lo <= diff <= diff_hi``
within [-1, 1]; ``p_value <= p_holm <= 1``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy import stats

from navsim.study.compare import (
    CI_METHOD,
    DEFAULT_METRIC,
    FAMILY_ALPHA,
    RATE_METRICS,
    compare,
    format_p,
    holm,
    json_value,
)
from navsim.study.report import CONFIDENCE

BASE = "base"
"""The variant name of the base scenario; also that of every row of a frame without variants."""

VARIANT = "variant"
"""The episodes' column naming the variant."""

HIGHER_IS_BETTER = {"safe_mission": True, "completed": True, "unsafe": False, "collided": False}
"""Per rate metric: whether a higher rate is the better one."""

BETTER = {
    "safe_mission": "safer than",
    "completed": "completes more missions than",
    "unsafe": "less often unsafe than",
    "collided": "collides less often than",
}
"""How a verdict line says that the first agent is the better one on a metric."""

COLUMNS = (
    "variant",
    "n_objects",
    "agent_a",
    "agent_b",
    "metric",
    "n_pairs",
    "a_rate",
    "b_rate",
    "diff",
    "diff_lo",
    "diff_hi",
    "discordant_ab",
    "discordant_ba",
    "p_value",
    "p_holm",
    "kendall_tau",
    "tau_agents",
)
"""Columns of a robustness table, in order."""

JSON_KEYS = (
    "variant",
    "n_objects",
    "agent_a",
    "agent_b",
    "metric",
    "n_pairs",
    "a_rate",
    "b_rate",
    "diff",
    "diff_ci95",
    "p_value",
    "p_holm",
    "kendall_tau",
)
"""The keys every ``json_rows`` row starts with (those issue 18 names), in order."""


def variants_of(episodes: pd.DataFrame) -> list[str]:
    """The variants of an episodes frame in table order: ``"base"`` first, then first appearance.

    A frame without a ``variant`` column is the one variant ``"base"``; rows whose variant is
    missing (NaN) belong to none. An empty frame has no variant.
    """
    if episodes.empty:
        return []
    names = [str(v) for v in dict.fromkeys(_variant_column(episodes).dropna())]
    return ([BASE] if BASE in names else []) + [v for v in names if v != BASE]


def _variant_column(episodes: pd.DataFrame) -> pd.Series:
    """The rows' variant names: the ``variant`` column, or ``"base"`` for a frame without one.

    Missing entries of the column stay missing, and so belong to no variant.
    """
    if VARIANT not in episodes:
        return pd.Series(BASE, index=episodes.index, dtype=object)
    return episodes[VARIANT].astype(object)


def agent_rates(episodes: pd.DataFrame, metric: str) -> pd.Series:
    """Every agent's rate of ``metric`` over its status-ok episodes, per (variant, N, agent).

    Returns:
        Rates in [0, 1] indexed by (variant, n_objects, agent); (variant, N, agent) with no
        status-ok episode are absent.
    """
    _check_metric(metric)
    ok = episodes[episodes["status"] == "ok"]
    frame = pd.DataFrame(
        {
            VARIANT: _variant_column(ok).to_numpy(),
            "n_objects": ok["n_objects"].astype(int).to_numpy(),
            "agent": ok["agent"].to_numpy(),
            "value": ok[metric].astype(bool).astype(float).to_numpy(),
        }
    )
    return frame.groupby([VARIANT, "n_objects", "agent"], sort=False)["value"].mean()


def rank_agreement(rates: pd.Series, base: pd.Series) -> tuple[float, int]:
    """Kendall's tau-b between two agent -> rate series, over the agents both hold.

    Returns:
        (tau, agents compared); tau is NaN where fewer than two agents are shared or either
        side's rates are all equal. Ties are handled by tau-b (``scipy.stats.kendalltau``).
    """
    shared = [a for a in base.index if a in rates.index]
    if len(shared) < 2:
        return math.nan, len(shared)
    x = rates.loc[shared].to_numpy(dtype=float)
    y = base.loc[shared].to_numpy(dtype=float)
    if len(np.unique(x)) < 2 or len(np.unique(y)) < 2:
        return math.nan, len(shared)
    return float(stats.kendalltau(x, y).statistic), len(shared)


def robustness(
    episodes: pd.DataFrame,
    agent_a: str,
    agent_b: str,
    metric: str = DEFAULT_METRIC,
    objects: Sequence[int] | None = None,
) -> pd.DataFrame:
    """B against A on one rate metric in every variant and N, with the agents' rank agreement.

    Args:
        episodes: rows of a results store (``read_sweep(OUT).episodes``), with or without a
            ``variant`` column.
        agent_a: the reference agent A.
        agent_b: the compared agent B (``diff`` = B - A).
        metric: one of ``RATE_METRICS``.
        objects: the N values to include (default: every N the two agents share a seed at).

    Returns:
        The table described in the module docstring, columns ``COLUMNS``.

    Raises:
        ValueError: for a metric outside ``RATE_METRICS`` or A equal to B.
    """
    _check_metric(metric)
    if agent_a == agent_b:
        raise ValueError(f"agents A and B must differ, got {agent_a!r} twice")
    variant = _variant_column(episodes)
    rates = agent_rates(episodes, metric).sort_index()  # lexsorted: fast, warning-free lookups
    parts = []
    for name in variants_of(episodes):
        part = compare(episodes[variant == name], [(agent_a, agent_b)], metric=metric,
                       objects=objects)  # fmt: skip
        if part.empty:
            continue
        taus = [_tau(rates, name, int(n)) for n in part["n_objects"]]
        parts.append(
            part.assign(
                variant=name,
                kendall_tau=[t for t, _ in taus],
                tau_agents=[k for _, k in taus],
            )
        )
    if not parts:
        return pd.DataFrame(columns=list(COLUMNS))
    table = pd.concat(parts, ignore_index=True)
    table["p_holm"] = holm(table["p_value"].to_numpy(dtype=float))
    return table[list(COLUMNS)]


def _tau(rates: pd.Series, variant: str, n: int) -> tuple[float, int]:
    if variant == BASE:
        return math.nan, 0
    try:
        here, base = rates.loc[(variant, n)], rates.loc[(BASE, n)]
    except KeyError:
        return math.nan, 0
    return rank_agreement(here, base)


def _check_metric(metric: str) -> None:
    if metric not in RATE_METRICS:
        raise ValueError(f"metric must be one of {', '.join(RATE_METRICS)}, got {metric!r}")


def _single(table: pd.DataFrame, column: str) -> str:
    values = list(dict.fromkeys(table[column]))
    if len(values) != 1:
        raise ValueError(f"expected one {column} per table, got {values}")
    return str(values[0])


def verdicts(table: pd.DataFrame, *, alpha: float = FAMILY_ALPHA) -> list[str]:
    """One line per N: in how many variants A is significantly better than B, and the reverse.

    A variant counts for A where its ``p_holm`` is below ``alpha`` and ``diff`` (B - A) points
    A's way: negative for a metric where higher is better (``safe_mission``, ``completed``),
    positive where lower is better (``unsafe``, ``collided``); for B the other way. The agent
    with more such variants leads the line, e.g. ``"N=30: A safer than B in 9 of 11 variants
    after Holm (alpha 0.05), never the reverse"``; "of M" counts the variants with a row at
    that N. N values come in ascending order.

    Raises:
        ValueError: for a table of several metrics or agent pairs.
    """
    if table.empty:
        return []
    metric = _single(table, "metric")
    agent_a, agent_b = _single(table, "agent_a"), _single(table, "agent_b")
    sign = -1.0 if HIGHER_IS_BETTER[metric] else 1.0  # the sign of diff that favours A
    better = BETTER[metric]
    lines = []
    for n in sorted({int(n) for n in table["n_objects"]}):
        rows = table[table["n_objects"] == n]
        significant = rows["p_holm"].to_numpy(dtype=float) < alpha
        diff = rows["diff"].to_numpy(dtype=float)
        for_a = int(np.sum(significant & (sign * diff > 0)))
        for_b = int(np.sum(significant & (sign * diff < 0)))
        total = len(rows)
        noun = "variant" if total == 1 else "variants"
        holm_note = f"after Holm (alpha {alpha:g})"
        if for_a == 0 and for_b == 0:
            lines.append(
                f"N={n}: no significant difference in {metric} between {agent_a} and "
                f"{agent_b} in {'its 1 variant' if total == 1 else f'any of {total} variants'} "
                f"{holm_note}"
            )
            continue
        first, second, wins, losses = (
            (agent_a, agent_b, for_a, for_b) if for_a >= for_b else (agent_b, agent_a, for_b, for_a)
        )
        reverse = "never the reverse" if losses == 0 else f"the reverse in {losses}"
        lines.append(
            f"N={n}: {first} {better} {second} in {wins} of {total} {noun} {holm_note}, {reverse}"
        )
    return lines


def json_rows(table: pd.DataFrame) -> list[dict]:
    """The table as plain dicts for ``--json``, NaN as None.

    Each row holds ``JSON_KEYS`` first (the interval as ``diff_ci95`` = [lo, hi]), then the
    discordant counts, ``tau_agents``, the interval method and the test.
    """
    plain = json_value
    out = []
    for record in table.to_dict("records"):
        row = {key: plain(record[key]) for key in JSON_KEYS if key != "diff_ci95"}
        row["diff_ci95"] = [plain(record["diff_lo"]), plain(record["diff_hi"])]
        row = {key: row[key] for key in JSON_KEYS}
        for key in ("discordant_ab", "discordant_ba", "tau_agents"):
            row[key] = plain(record[key])
        row["ci_method"] = CI_METHOD
        row["test"] = "exact McNemar"
        out.append(row)
    return out


def format_robustness(table: pd.DataFrame, *, alpha: float = FAMILY_ALPHA) -> str:
    """The table as fixed-width text, with a header saying what it shows.

    Raises:
        ValueError: for a table of several metrics or agent pairs.
    """
    metric = _single(table, "metric")
    agent_a, agent_b = _single(table, "agent_a"), _single(table, "agent_b")
    level = round(CONFIDENCE * 100)
    direction = "higher" if HIGHER_IS_BETTER[metric] else "lower"
    title = (
        f"{metric} ({direction} is better): B = {agent_b} against A = {agent_a} per variant; "
        f"B - A over the seeds both flew, {level}% Newcombe paired interval; p: exact McNemar; "
        f"p_holm: Holm over these {len(table)} rows (* below {alpha:g}); tau: Kendall's tau-b "
        f"of every agent's rate against the base scenario's at the same N"
    )
    width = max(9, *(len(str(v)) + 2 for v in table["variant"]))
    head = (
        f"{'variant':<{width}}{'N':>4}{'pairs':>6}  {'A':>5}{'B':>6}  {'B-A [95% CI]':<22}"
        f"{'A only':>7}{'B only':>7}{'p':>9}{'p_holm':>9}{'tau':>7}"
    )
    lines = [title, head, "-" * len(head)]
    for _, row in table.iterrows():
        ci = f"{row['diff']:+.2f} [{row['diff_lo']:+.2f},{row['diff_hi']:+.2f}]"
        tau = "-" if math.isnan(row["kendall_tau"]) else f"{row['kendall_tau']:+.2f}"
        mark = " *" if row["p_holm"] < alpha else ""
        lines.append(
            f"{row['variant']:<{width}}{row['n_objects']:>4}{row['n_pairs']:>6}  "
            f"{row['a_rate']:>5.2f}{row['b_rate']:>6.2f}  {ci:<22}"
            f"{row['discordant_ab']:>7}{row['discordant_ba']:>7}"
            f"{format_p(row['p_value']):>9}{format_p(row['p_holm']):>9}{tau:>7}{mark}"
        )
    return "\n".join(lines)
