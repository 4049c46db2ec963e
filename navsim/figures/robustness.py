"""The forest plot of a robustness table (``navsim.study.robustness.robustness``).

One panel per N, side by side with a shared x axis; in each, one row per variant from the top
(the base scenario first, then the variants in table order), the paired difference B - A of
the metric's rate (a fraction in [-1, 1]) as a marker with its 95% Newcombe interval as a
horizontal bar, and a vertical line at 0 (no difference). A marker is filled where the row's
Holm-adjusted p (over the whole table) is below ``FAMILY_ALPHA``, hollow otherwise. Beside each
row the panel writes Kendall's tau of all agents' rates against the base ("-" where undefined),
under the axis which side of 0 favours which agent (``HIGHER_IS_BETTER``). A (variant, N) the
table has no row for is left empty and named in the panel.

Titles and labels come from the data: the metric, the two agents, the N values, the seed pairs
behind each panel. Plotted values are exactly the table's (a test can read them back from the
Axes); artists carry a ``gid`` (``"diff:N=30"``, ``"ci:N=30"``, ``"zero:N=30"``). Nothing here
uses pyplot: figures are plain ``Figure`` objects, saved through the Agg renderer (PNG) and
matplotlib's SVG writer by ``navsim.figures.sweep.save_figure``.
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.transforms import blended_transform_factory

from navsim.figures.sweep import save_figure
from navsim.study.compare import FAMILY_ALPHA
from navsim.study.report import CONFIDENCE
from navsim.study.robustness import BASE, HIGHER_IS_BETTER

FIGURE_NAME = "robustness"
"""File stem of the forest plot in a sweep's figures folder."""

_COLOUR = "#1f77b4"
_BASE_COLOUR = "#000000"
_ROW_HEIGHT_IN = 0.32
_PANEL_WIDTH_IN = 3.4


def _pairs_text(rows: pd.DataFrame) -> str:
    pairs = sorted({int(k) for k in rows["n_pairs"]})
    if not pairs:
        return "no pairs"
    span = f"{pairs[0]}" if len(pairs) == 1 else f"{pairs[0]}-{pairs[-1]}"
    return f"{span} seed pairs"


def plot_robustness(table: pd.DataFrame, *, alpha: float = FAMILY_ALPHA) -> Figure:
    """The forest plot of a robustness table: one panel per N, one row per variant.

    Args:
        table: one metric and one agent pair (the output of ``robustness``); may be empty.
        alpha: the family-wise level below which a Holm-adjusted p fills the marker.

    Raises:
        ValueError: for a table of several metrics or agent pairs.
    """
    if table.empty:
        fig = Figure(figsize=(_PANEL_WIDTH_IN + 1.5, 1.8), layout="constrained")
        ax = fig.add_subplot()
        ax.set_axis_off()
        ax.text(0.5, 0.5, "no seed that both agents flew", ha="center", va="center")
        return fig
    metrics = list(dict.fromkeys(table["metric"]))
    pairs = list(dict.fromkeys(zip(table["agent_a"], table["agent_b"])))
    if len(metrics) != 1 or len(pairs) != 1:
        raise ValueError(f"plot one metric and one pair, got {metrics} and {pairs}")
    metric, (agent_a, agent_b) = metrics[0], pairs[0]
    variants = list(dict.fromkeys(table["variant"]))
    if BASE in variants:
        variants = [BASE] + [v for v in variants if v != BASE]
    n_values = sorted({int(n) for n in table["n_objects"]})
    height = max(2.4, _ROW_HEIGHT_IN * len(variants) + 1.9)
    width = _PANEL_WIDTH_IN * len(n_values) + 0.08 * max(len(v) for v in variants) + 1.2
    fig = Figure(figsize=(width, height), layout="constrained")
    axes = fig.subplots(1, len(n_values), sharex=True, sharey=True, squeeze=False)[0]
    y_of = {v: i for i, v in enumerate(variants)}
    lo = min(0.0, float(np.nanmin(table["diff_lo"].to_numpy(dtype=float))))
    hi = max(0.0, float(np.nanmax(table["diff_hi"].to_numpy(dtype=float))))
    pad = max(0.05, 0.08 * (hi - lo))
    b_better_right = HIGHER_IS_BETTER[metric]
    for ax, n in zip(axes, n_values):
        rows = table[table["n_objects"] == n]
        y = np.array([y_of[v] for v in rows["variant"]], dtype=float)
        diff = rows["diff"].to_numpy(dtype=float)
        d_lo, d_hi = rows["diff_lo"].to_numpy(dtype=float), rows["diff_hi"].to_numpy(dtype=float)
        filled = rows["p_holm"].to_numpy(dtype=float) < alpha
        colours = [_BASE_COLOUR if v == BASE else _COLOUR for v in rows["variant"]]
        ax.axvline(0.0, color="0.35", linewidth=0.9, zorder=1, gid=f"zero:N={n}")
        ax.hlines(y, d_lo, d_hi, colors=colours, linewidth=1.6, zorder=2, gid=f"ci:N={n}")
        ax.scatter(
            diff, y, s=36, zorder=3, marker="o", edgecolors=colours, linewidths=1.4,
            facecolors=[c if f else "white" for c, f in zip(colours, filled)],
            gid=f"diff:N={n}",
        )  # fmt: skip
        beside = blended_transform_factory(ax.transAxes, ax.transData)
        for variant, tau in zip(rows["variant"], rows["kendall_tau"].to_numpy(dtype=float)):
            text = "τ -" if math.isnan(tau) else f"τ {tau:+.2f}"
            ax.text(1.02, y_of[variant], text, transform=beside, va="center", fontsize=7,
                    color="0.3", clip_on=False)  # fmt: skip
        missing = [v for v in variants if v not in set(rows["variant"])]
        for variant in missing:
            ax.text(0.5, y_of[variant], "no pairs", transform=beside, ha="center",
                    va="center", fontsize=7, color="0.5")  # fmt: skip
        ax.set_title(f"N = {n} ({_pairs_text(rows)})", fontsize=9)
        ax.grid(axis="x", color="0.9", linewidth=0.6)
        ax.set_axisbelow(True)
        left, right = (agent_a, agent_b) if b_better_right else (agent_b, agent_a)
        ax.set_xlabel(
            f"{metric} rate, {agent_b} − {agent_a}\n← {left} better   {right} better →",
            fontsize=8,
        )
        ax.tick_params(labelsize=8)
    axes[0].set_ylim(len(variants) - 0.5, -0.5)  # base on top
    axes[0].set_yticks(range(len(variants)), variants)
    for label in axes[0].get_yticklabels():
        if label.get_text() == BASE:
            label.set_fontweight("bold")
    axes[0].set_xlim(lo - pad, hi + pad)
    level = round(CONFIDENCE * 100)
    rows_text = "1 row" if len(table) == 1 else f"{len(table)} rows"
    details = (
        f"{level}% Newcombe paired interval; filled: Holm-adjusted p < {alpha:g} over "
        f"{rows_text}; τ: Kendall's tau-b of all agents' rates against the base"
    )
    wrap = max(40, int(width * 12))  # characters of a 9 pt line across the figure
    fig.suptitle(
        f"{metric}: {agent_b} − {agent_a} per variant\n" + textwrap.fill(details, wrap),
        fontsize=9,
    )
    return fig


def write_robustness_figure(
    table: pd.DataFrame, path: str | Path, *, alpha: float = FAMILY_ALPHA
) -> list[Path]:
    """Draw ``plot_robustness(table)`` and save it as STEM.png and STEM.svg.

    Args:
        table: the robustness table.
        path: FILE.png or FILE.svg (either gives both, next to each other), or a stem.
        alpha: as in ``plot_robustness``.

    Returns:
        The two files written, PNG first.
    """
    path = Path(path)
    stem = path.with_suffix("") if path.suffix.lower() in (".png", ".svg") else path
    return save_figure(plot_robustness(table, alpha=alpha), stem)
