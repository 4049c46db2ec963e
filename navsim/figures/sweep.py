"""Sweep figures, drawn from the summary table of ``navsim.study.report.summarize``.

Every function takes the table (one row per agent and N) and returns a matplotlib ``Figure``;
nothing here uses pyplot, so no window opens and no global figure state is kept. Saving goes
through the Agg renderer (PNG) and matplotlib's SVG writer.

The figures are those of the paper's navigation study (docs/design.md, section 13):

- the safety/efficiency plane over an N sub-range (30..90 by default): x = completion rate,
  y = unsafe rate, one marker per (agent, N) whose area grows with N, 95% Wilson intervals both
  ways, the ideal corner (all missions completed, none unsafe) at the bottom right;
- the safe-mission rate against N over the whole sweep, one line and 95% band per agent, the
  oracle dashed as the upper bound;
- completion rate, unsafe rate, median completion time, SPL and SCT against N, one panel each
  (the efficiency figure), with a panel of notes saying why a line stops where it does;
- the unsafe rate by cause, one panel per agent.

What a reader can rely on:

- titles come from the data drawn (the N values plotted, the seeds behind them);
- every agent has its own (colour, marker, line style) for any number of agents
  (``agent_styles``), and legends sit outside the plotting area;
- interval bands are translucent with an outline in the agent's colour, so overlapping bands
  stay apart;
- a median completion time is drawn with its number of completions n (marker area) and not at
  all from fewer than ``MIN_COMPLETIONS_FOR_MEDIAN`` completions;
- where a line has no value at some N, the figure says why (no completed mission, no world
  admitting a path, no episodes), derived from the table;
- a causes panel of an agent that was never unsafe says so.

Plotted values are exactly the table's values (no jitter, no smoothing), so a test can read them
back from the Axes. Artists carry a ``gid`` naming what they show (``"plane:AGENT"``,
``"band:AGENT"``, ``"ideal"``, ...).
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.legend import Legend
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from navsim.study.results import SweepData, read_sweep

PLANE_RANGE = (30, 90)
"""Paper: the safety/efficiency plane covers the N = 30..90 density sub-range."""

UPPER_BOUND = "oracle"
"""The agent drawn dashed as the upper bound, where the table has it."""

FIGURE_NAMES = ("safety_efficiency", "safe_mission", "metrics", "unsafe_causes")
"""File stems of the sweep figures, in the order they are written."""

FIGURES_DIR = "figures"
"""Sub-folder of a sweep's output folder the figures go to."""

PNG_DPI = 150

MIN_COMPLETIONS_FOR_MEDIAN = 5
"""Fewest completed episodes (of one agent at one N) whose median completion time is drawn.

A median of one to four completion times says little about the agent (one lucky world sets
it) and its bootstrap interval is degenerate or spans most of the axis, so the metrics figure
leaves such a point out and says so in a footnote ("medians of fewer than 5 completions not
drawn"); the summary table still holds the value."""

BAND_FACE_ALPHA_MAX = 0.12
"""Opacity of one agent's 95% band where few bands are drawn."""

BANDS_TOTAL_ALPHA = 0.22
"""Opacity at most of all bands of a panel stacked on one spot: each band's face opacity is
``1 - (1 - BANDS_TOTAL_ALPHA) ** (1 / agents)`` (capped by ``BAND_FACE_ALPHA_MAX``), so many
overlapping bands never merge into an opaque block; the band's outline, in the agent's colour,
keeps it apart from the others."""

BAND_EDGE_ALPHA = 0.45
"""Opacity of a band's outline (drawn in the agent's colour)."""

_PALETTE = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#17becf",
    "#bcbd22",
    "#7f7f7f",
)
_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "<", ">", "h")
_LINESTYLES = ("-", "-.", ":")
"""Line styles of the non-reference agents, one per block of ``len(_PALETTE)`` agents; the
dashed style ``--`` is the reference's."""
_REFERENCE_COLOUR = "#000000"
_SIZE_RANGE = (30.0, 260.0)
"""Marker areas (points^2) of the smallest and the largest N of the plane."""
_MEDIAN_AREA = (8.0, 72.0)
"""Marker areas (points^2) of a median time from no and from every episode completing."""
_LEGEND_ROWS = 18
"""Entries per legend column before a legend gets another column."""


@dataclass(frozen=True)
class AgentStyle:
    """How one agent is drawn: the same in every figure of a sweep.

    ``linestyle`` is a matplotlib line style (a name such as ``"-"``, or an (offset, dashes)
    tuple past the named ones); ``reference`` marks the upper-bound agent (black, dashed).
    """

    colour: str
    marker: str
    linestyle: str | tuple
    label: str
    reference: bool = False


def _style_of(k: int) -> tuple[str, str, str | tuple]:
    """The (colour, marker, line style) of the k-th non-reference agent; injective in k.

    Agents 0..9 get ten colours and ten markers, solid; each further block of ten agents
    reuses the colours with the markers shifted by the block number and the next line style.
    Two agents with the same colour are a multiple of ten apart; with the same marker too a
    multiple of 100; with the same named style too a multiple of 300, from where the line
    style is a dash pattern numbered by the cycle, so no two agents share all three.
    """
    colours, markers = len(_PALETTE), len(_MARKERS)
    block = k // colours
    colour = _PALETTE[k % colours]
    marker = _MARKERS[(k + block) % markers]
    cycle = block // (markers * len(_LINESTYLES))
    if cycle == 0:
        linestyle: str | tuple = _LINESTYLES[block % len(_LINESTYLES)]
    else:  # past 300 agents: a dash pattern per (cycle, named style)
        linestyle = (0, (float(cycle + 1), 1.5, float(block % len(_LINESTYLES) + 1), 1.5))
    return colour, marker, linestyle


def agent_styles(
    agents: Sequence[str],
    *,
    labels: dict[str, str] | None = None,
    upper_bound: str | None = UPPER_BOUND,
) -> dict[str, AgentStyle]:
    """A distinct (colour, marker, line style) per agent, in order; the upper bound black, dashed.

    Styles follow an agent's position in ``agents`` (the scenario's full order), so choosing a
    subset of agents does not recolour the rest. No two agents share all of colour, marker and
    line style, however many there are (see ``_style_of``): the first ten differ in colour and
    marker and are solid, the next ten dash-dotted with shifted markers, then dotted, ...

    Args:
        agents: every agent of the sweep, in the scenario's order.
        labels: legend text per agent (default: the agent's name).
        upper_bound: the agent drawn as the reference (black, dashed); None for none.
    """
    labels = labels or {}
    styles = {}
    k = 0
    for agent in agents:
        label = labels.get(agent, agent)
        if agent == upper_bound:
            styles[agent] = AgentStyle(_REFERENCE_COLOUR, "*", "--", label, reference=True)
            continue
        colour, marker, linestyle = _style_of(k)
        styles[agent] = AgentStyle(colour, marker, linestyle, label)
        k += 1
    return styles


_COLUMNS = (
    ("agent", "n_objects", "episodes")
    + tuple(
        f"{name}_{part}"
        for name in ("completion", "unsafe", "collision", "safe_mission")
        for part in ("rate", "lo", "hi")
    )
    + ("median_time_s", "median_time_lo", "median_time_hi", "spl", "sct")
)


def _table(summary: pd.DataFrame) -> pd.DataFrame:
    """The summary, or an empty table with its columns where it has none (no episodes)."""
    if summary.empty and "agent" not in summary.columns:
        return pd.DataFrame(
            {c: pd.Series(dtype=object if c == "agent" else float) for c in _COLUMNS}
        )
    return summary


def _agent_order(summary: pd.DataFrame) -> list[str]:
    return list(dict.fromkeys(summary["agent"])) if len(summary) else []


def _select(summary: pd.DataFrame, agents: Sequence[str] | None) -> list[str]:
    present = _agent_order(summary)
    if agents is None:
        return present
    unknown = [a for a in agents if a not in present]
    if unknown:
        raise ValueError(
            f"agents {', '.join(unknown)} not in the results (they hold: {', '.join(present)})"
        )
    return list(agents)


def _rows(summary: pd.DataFrame, agent: str) -> pd.DataFrame:
    return summary[summary["agent"] == agent].sort_values("n_objects", kind="stable")


def _n_values(summary: pd.DataFrame) -> list[int]:
    """The N values a table holds, increasing."""
    return sorted(int(n) for n in summary["n_objects"].unique())


def _seed_note(summary: pd.DataFrame) -> str:
    if summary.empty:
        return "no episodes"
    lo, hi = int(summary["episodes"].min()), int(summary["episodes"].max())
    return f"{lo} seeds" if lo == hi else f"{lo}-{hi} seeds"


def n_text(n_values: Sequence[int]) -> str:
    """The N values a figure shows, for its title: ``"N = 30, 60, 90"``.

    More than eight values are given as their range and count (``"N = 15..480, 9 values"``).
    """
    values = sorted(int(n) for n in n_values)
    if not values:
        return "no N"
    if len(values) > 8:
        return f"N = {values[0]}..{values[-1]}, {len(values)} values"
    return "N = " + ", ".join(str(n) for n in values)


def n_runs(ns: Sequence[int], order: Sequence[int]) -> str:
    """N values as runs over the sweep's N order: [90, 120, 180] of 15..240 -> ``"90-180"``."""
    position = {n: k for k, n in enumerate(order)}
    ns = sorted(ns, key=lambda n: position.get(n, len(position)))
    runs: list[list[int]] = []
    for n in ns:
        if runs and position.get(n, -9) == position.get(runs[-1][-1], -9) + 1:
            runs[-1].append(n)
        else:
            runs.append([n])
    return ", ".join(str(r[0]) if len(r) == 1 else f"{r[0]}-{r[-1]}" for r in runs)


def completions(rows: pd.DataFrame) -> np.ndarray:
    """Completed episodes per row: ``completion_rate x episodes`` (exact counts, as integers)."""
    if rows.empty:
        return np.zeros(0, dtype=int)
    rate = rows["completion_rate"].to_numpy(dtype=float)
    episodes = rows["episodes"].to_numpy(dtype=float)
    return np.rint(np.nan_to_num(rate * episodes)).astype(int)


def _empty_note(ax: Axes, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.4")


def _errors(value: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(2, k) asymmetric error-bar lengths; NaN bounds give no bar."""
    return np.vstack([np.nan_to_num(value - lo), np.nan_to_num(hi - value)])


def marker_areas(n_values: Sequence[int], lo: int, hi: int) -> np.ndarray:
    """Marker areas in points^2 growing linearly with N from ``lo`` to ``hi``."""
    n = np.asarray(n_values, dtype=float)
    small, large = _SIZE_RANGE
    if hi <= lo:
        return np.full(n.shape, 0.5 * (small + large))
    return small + (large - small) * (n - lo) / (hi - lo)


def median_areas(n: Sequence[int] | np.ndarray, most: int) -> np.ndarray:
    """Marker areas in points^2 of medians of ``n`` completions, growing linearly with n.

    ``most`` (the episodes per cell) gets the largest marker; 0 completions the smallest.
    """
    small, large = _MEDIAN_AREA
    n = np.asarray(n, dtype=float)
    return small + (large - small) * n / max(float(most), 1.0)


def _legend_columns(entries: int) -> int:
    return max(1, math.ceil(entries / _LEGEND_ROWS))


def legend_beside(
    ax: Axes, handles: Sequence, *, title: str, upper: bool = True, **options: object
) -> Legend:
    """A legend right of ``ax``, outside its plotting area, top- (or bottom-) aligned with it.

    The legend belongs to ``ax`` (several may: each is added as an artist), so the
    constrained layout makes room for it beside the Axes and below any title: it never
    covers data or a title. Past ``_LEGEND_ROWS`` entries it gets more columns.
    """
    legend = Legend(
        ax,
        list(handles),
        [h.get_label() for h in handles],
        title=title,
        loc="upper left" if upper else "lower left",
        bbox_to_anchor=(1.02, 1.0 if upper else 0.0),
        borderaxespad=0.0,
        ncols=_legend_columns(len(handles)),
        **{**_LEGEND, **options},
    )
    ax.add_artist(legend)
    legend.set_clip_on(False)  # drawn whole, and counted by the constrained layout
    return legend


def plot_safety_efficiency(
    summary: pd.DataFrame,
    *,
    objects_range: tuple[int, int] = PLANE_RANGE,
    agents: Sequence[str] | None = None,
    labels: dict[str, str] | None = None,
    upper_bound: str | None = UPPER_BOUND,
) -> Figure:
    """The safety/efficiency plane: unsafe rate against completion rate per (agent, N).

    Args:
        summary: the table of ``navsim.study.report.summarize`` (rates in [0, 1]).
        objects_range: inclusive (lo, hi) range of N shown; marker area grows with N over it.
        agents: agents to show, in legend order (default: all, in the table's order).
        labels: legend text per agent (default: the agent's name).
        upper_bound: the reference agent (black star), where present.

    Returns:
        A Figure with one Axes. Per agent: a scatter (``gid`` ``"plane:AGENT"``) whose offsets
        are (completion_rate, unsafe_rate) in increasing N and whose sizes grow with N, and
        error bars (``"plane-ci:AGENT:x"`` and ``":y"``) spanning the 95% Wilson intervals of
        the completion and the unsafe rate; the ideal corner is ``"ideal"``. The title (the
        figure's suptitle) names the N values plotted and the seeds behind them; the legends
        of the models and of the marker sizes sit right of the Axes.

    Raises:
        ValueError: for an agent the table does not hold.
    """
    lo_n, hi_n = objects_range
    summary = _table(summary)
    shown = _select(summary, agents)
    styles = agent_styles(_agent_order(summary), labels=labels, upper_bound=upper_bound)
    in_range = summary[
        (summary["n_objects"] >= lo_n)
        & (summary["n_objects"] <= hi_n)
        & summary["agent"].isin(shown)
    ]
    n_values = _n_values(in_range)
    entries = len(shown) + 1.6 * len(n_values) + 3
    fig = Figure(figsize=(6.6, max(5.2, 0.19 * entries + 1.0)), layout="constrained")
    ax = fig.add_subplot()
    handles = []
    for agent in shown:
        rows = _rows(in_range, agent)
        if rows.empty:
            continue
        style = styles[agent]
        x = rows["completion_rate"].to_numpy(dtype=float)
        y = rows["unsafe_rate"].to_numpy(dtype=float)
        bars = ax.errorbar(
            x,
            y,
            xerr=_errors(
                x, rows["completion_lo"].to_numpy(float), rows["completion_hi"].to_numpy(float)
            ),
            yerr=_errors(y, rows["unsafe_lo"].to_numpy(float), rows["unsafe_hi"].to_numpy(float)),
            fmt="none",
            ecolor=style.colour,
            elinewidth=0.9,
            alpha=0.55,
            capsize=2,
            zorder=2,
        )
        for i, collection in enumerate(bars.lines[2]):
            collection.set_gid(f"plane-ci:{agent}:{'xy'[i]}")
        ax.plot(
            x,
            y,
            color=style.colour,
            linestyle=style.linestyle,
            linewidth=0.9,
            alpha=0.6,
            zorder=2,
            gid=f"plane-path:{agent}",
        )
        ax.scatter(
            x,
            y,
            s=marker_areas(rows["n_objects"], n_values[0], n_values[-1]),
            color=style.colour,
            marker=style.marker,
            edgecolors="white",
            linewidths=0.6,
            zorder=3,
            gid=f"plane:{agent}",
        )
        handles.append(
            Line2D(
                [],
                [],
                color=style.colour,
                marker=style.marker,
                linestyle=style.linestyle,
                markersize=7,
                label=style.label,
            )
        )
    _mark_ideal(ax)
    ax.set_xlim(-0.04, 1.06)
    ax.set_ylim(-0.04, 1.04)
    ax.set_xlabel("completion rate")
    ax.set_ylabel("unsafe rate (collision or zone intrusion)")
    ax.grid(True, alpha=0.3)
    if not handles:
        fig.suptitle(f"Safety / efficiency: no results for N in {lo_n}..{hi_n}", fontsize=10)
        _empty_note(ax, f"no results for N in {lo_n}..{hi_n}")
        return fig
    fig.suptitle(
        f"Safety / efficiency, {n_text(n_values)} (95% CIs over {_seed_note(in_range)})",
        fontsize=10,
    )
    legend_beside(ax, handles, title="model", handlelength=3.2)
    areas = marker_areas(n_values, n_values[0], n_values[-1])
    size_handles = [
        Line2D(
            [],
            [],
            linestyle="none",
            marker="o",
            markersize=math.sqrt(a),
            color="0.55",
            markeredgecolor="white",
            label=f"N = {n}",
        )
        for n, a in zip(n_values, areas)
    ]
    legend_beside(ax, size_handles, title="objects", upper=False, labelspacing=1.2, borderpad=0.9)
    return fig


_LEGEND = {"fontsize": 8, "title_fontsize": 8, "framealpha": 0.9}
_IDEAL_COLOUR = "#2a9d2a"


def _mark_ideal(ax: Axes) -> None:
    """The ideal corner (completion 1, unsafe 0): a green corner bracket and its name."""
    ax.plot(
        [0.9, 1.0, 1.0],
        [0.0, 0.0, 0.1],
        color=_IDEAL_COLOUR,
        linewidth=3.0,
        alpha=0.8,
        solid_capstyle="butt",
        zorder=1,
        gid="ideal",
    )
    ax.text(
        0.985,
        0.11,
        "ideal",
        ha="right",
        va="bottom",
        color=_IDEAL_COLOUR,
        fontsize=9,
        fontweight="bold",
    )


def band_alphas(agents: int) -> tuple[float, float]:
    """(face, outline) opacity of one agent's band in a panel of ``agents`` bands.

    The face opacity shrinks with the number of bands so that all of them stacked on one spot
    stay below ``BANDS_TOTAL_ALPHA``; the outline keeps ``BAND_EDGE_ALPHA``.
    """
    face = 1.0 - (1.0 - BANDS_TOTAL_ALPHA) ** (1.0 / max(agents, 1))
    return min(BAND_FACE_ALPHA_MAX, face), BAND_EDGE_ALPHA


def _line_panel(
    ax: Axes,
    summary: pd.DataFrame,
    shown: Sequence[str],
    styles: dict[str, AgentStyle],
    columns: tuple[str, str | None, str | None],
    tag: str,
    *,
    bars: bool = False,
    min_completions: int | None = None,
) -> None:
    """One line per agent against N with its 95% interval: a band, or error bars (sparse data).

    ``columns`` is (value, low, high); low and high None draw the line alone. With
    ``min_completions`` (the median-time panel) a value is drawn only where at least that many
    episodes completed, its marker (a scatter ``TAG-n:AGENT``) with an area growing with the
    completions (``median_areas``); the line holds NaN where a value is left out.
    """
    column, lo_column, hi_column = columns
    face_alpha, edge_alpha = band_alphas(len(shown))
    most = int(summary["episodes"].max()) if len(summary) else 1
    for agent in shown:
        rows = _rows(summary, agent)
        if rows.empty:
            continue
        style = styles[agent]
        n = rows["n_objects"].to_numpy(dtype=float)
        y = rows[column].to_numpy(dtype=float)
        done = completions(rows)
        if min_completions is not None:
            y = np.where(done >= min_completions, y, np.nan)
        if lo_column is not None and hi_column is not None:
            lo, hi = rows[lo_column].to_numpy(dtype=float), rows[hi_column].to_numpy(dtype=float)
            keep = np.isfinite(y)
            alpha = face_alpha * (0.6 if style.reference else 1.0)
            _interval(
                ax,
                (n[keep], y[keep], lo[keep], hi[keep]),
                style,
                tag,
                agent,
                bars=bars,
                band_alpha=(alpha, edge_alpha),
            )
        ax.plot(
            n,
            y,
            color=style.colour,
            linestyle=style.linestyle,
            marker="none" if min_completions is not None else style.marker,
            markersize=4.5,
            linewidth=1.8 if style.reference else 1.4,
            label=style.label,
            gid=f"{tag}:{agent}",
        )
        if min_completions is not None:
            keep = np.isfinite(y)
            ax.scatter(
                n[keep],
                y[keep],
                s=median_areas(done[keep], most),
                color=style.colour,
                marker=style.marker,
                edgecolors="white",
                linewidths=0.4,
                zorder=3,
                gid=f"{tag}-n:{agent}",
            )
    n_values = _n_values(summary[summary["agent"].isin(shown)])
    if n_values:
        ax.set_xticks(n_values)
    ax.set_xlabel("objects N")
    ax.grid(True, alpha=0.3)


def _interval(
    ax: Axes,
    data: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    style: AgentStyle,
    tag: str,
    agent: str,
    *,
    bars: bool,
    band_alpha: float | tuple[float, float],
) -> None:
    """A line's 95% interval: error bars (``TAG-ci:AGENT``) or a band (``TAG-band:AGENT``).

    ``data`` is (N, value, low, high), one entry per point. A band is translucent (face
    opacity ``band_alpha``, or its first entry) with an outline in the agent's colour (the
    second entry's opacity, default ``BAND_EDGE_ALPHA``).
    """
    n, y, lo, hi = data
    if bars:
        container = ax.errorbar(
            n,
            y,
            yerr=_errors(y, lo, hi),
            fmt="none",
            ecolor=style.colour,
            elinewidth=0.9,
            capsize=2.5,
            alpha=0.6,
        )
        for collection in container.lines[2]:
            collection.set_gid(f"{tag}-ci:{agent}")
        return
    face, edge = band_alpha if isinstance(band_alpha, tuple) else (band_alpha, BAND_EDGE_ALPHA)
    ax.fill_between(
        n,
        lo,
        hi,
        facecolor=to_rgba(style.colour, face),
        edgecolor=to_rgba(style.colour, edge),
        linewidth=0.6,
        gid=f"{tag}-band:{agent}",
    )


def plot_safe_mission(
    summary: pd.DataFrame,
    *,
    agents: Sequence[str] | None = None,
    labels: dict[str, str] | None = None,
    upper_bound: str | None = UPPER_BOUND,
) -> Figure:
    """Safe-mission rate (completed and never unsafe) against N, the oracle dashed above.

    Args:
        summary: the table of ``navsim.study.report.summarize``.
        agents: agents to show (default: all, in the table's order).
        labels: legend text per agent (default: the agent's name).
        upper_bound: the agent drawn black and dashed as the upper bound, where present.

    Returns:
        A Figure with one Axes; per agent a line (``gid`` ``"safe_mission:AGENT"``, x = N,
        y = safe_mission_rate) over its 95% Wilson band (``"safe_mission-band:AGENT"``:
        translucent, outlined in the agent's colour, see ``band_alphas``). Each N at which
        every world is proven infeasible (``feasible_worlds`` and ``undecided_worlds`` 0) is
        shaded and labelled (``"infeasible:N"``). The legend sits right of the Axes.

    Raises:
        ValueError: for an agent the table does not hold.
    """
    summary = _table(summary)
    shown = _select(summary, agents)
    styles = agent_styles(_agent_order(summary), labels=labels, upper_bound=upper_bound)
    drawn = summary[summary["agent"].isin(shown)]
    fig = Figure(figsize=(7.6, max(4.4, 0.19 * len(shown) + 1.2)), layout="constrained")
    ax = fig.add_subplot()
    columns = ("safe_mission_rate", "safe_mission_lo", "safe_mission_hi")
    _line_panel(ax, summary, shown, styles, columns, "safe_mission")
    _mark_infeasible(ax, drawn)
    ax.set_ylim(-0.03, 1.03)
    ax.set_ylabel("safe-mission rate (completed, never unsafe)")
    fig.suptitle(
        f"Safe missions against density, {n_text(_n_values(drawn))} "
        f"(95% CIs over {_seed_note(drawn)})",
        fontsize=10,
    )
    if ax.lines:
        legend_beside(ax, ax.get_legend_handles_labels()[0], title="model", handlelength=3.2)
    else:
        _empty_note(ax, "no results")
    return fig


VARIANT_COLUMNS = 4
"""Panels per row of the variants figure."""


def plot_variants(
    variant_summary: pd.DataFrame,
    *,
    agents: Sequence[str] | None = None,
    labels: dict[str, str] | None = None,
    upper_bound: str | None = UPPER_BOUND,
) -> Figure:
    """Safe-mission rate against N in each ``[sweep.vary]`` variant: one panel per variant.

    Args:
        variant_summary: ``SweepData.variant_summary`` (a ``variant`` column, base first).
        agents: agents to show (default: all, in the table's order).
        labels: legend text per agent (default: the agent's name).
        upper_bound: the agent drawn black and dashed, where present.

    Returns:
        A Figure with one Axes per variant, in the table's order (titled by the variant's
        name), sharing their y axis; per agent a line (``gid`` ``"variant-VARIANT:AGENT"``) over
        its 95% Wilson band, styled as in every other sweep figure, and one legend beside the
        first row.
    """
    table = variant_summary
    names = list(dict.fromkeys(table["variant"]))
    shown = _select(_table(table), agents)
    styles = agent_styles(_agent_order(_table(table)), labels=labels, upper_bound=upper_bound)
    rows = math.ceil(len(names) / VARIANT_COLUMNS)
    columns = min(len(names), VARIANT_COLUMNS)
    fig = Figure(figsize=(3.3 * columns + 2.6, 2.7 * rows + 0.8), layout="constrained")
    axes = fig.subplots(rows, columns, squeeze=False, sharey=True)
    drawn = table[table["agent"].isin(shown)]
    for k, name in enumerate(names):
        ax = axes[k // VARIANT_COLUMNS][k % VARIANT_COLUMNS]
        summary = _table(table[table["variant"] == name])
        rates = ("safe_mission_rate", "safe_mission_lo", "safe_mission_hi")
        _line_panel(ax, summary, shown, styles, rates, f"variant-{name}")
        ax.set_title("\n".join(textwrap.wrap(name, 34)), fontsize=8)
        ax.set_ylim(-0.03, 1.03)
        if k % VARIANT_COLUMNS == 0:
            ax.set_ylabel("safe-mission rate")
    for k in range(len(names), rows * columns):
        axes[k // VARIANT_COLUMNS][k % VARIANT_COLUMNS].set_visible(False)
    fig.suptitle(
        f"Safe missions in each of {len(names)} variants (base first), "
        f"{n_text(_n_values(drawn))} (95% CIs over {_seed_note(drawn)})",
        fontsize=10,
    )
    first = axes[0][columns - 1]
    handles = axes[0][0].get_legend_handles_labels()[0]
    if handles:
        legend_beside(first, handles, title="model", handlelength=3.2)
    return fig


def _mark_infeasible(ax: Axes, summary: pd.DataFrame) -> None:
    """Shade the densities where every world's ground truth is proven to admit no path.

    Each such N gets the span halfway to its neighbours (a little either side at the ends).
    A density with an undecided world is not shaded.
    """
    if "feasible_worlds" not in summary or summary.empty:
        return
    open_worlds = summary["feasible_worlds"] + summary.get("undecided_worlds", 0)
    by_n = open_worlds.groupby(summary["n_objects"]).max().sort_index()
    values = by_n.index.to_numpy(dtype=float)
    edge = 0.03 * max(float(values[-1] - values[0]), 1.0)
    limits = ax.get_xlim()
    marked = False
    for k, (n, feasible) in enumerate(by_n.items()):
        if feasible > 0:
            continue
        left = 0.5 * (values[k - 1] + n) if k > 0 else n - edge
        right = 0.5 * (n + values[k + 1]) if k + 1 < len(values) else n + edge
        ax.axvspan(left, right, color="0.85", alpha=0.6, zorder=0, gid=f"infeasible:{n}")
        marked = True
    ax.set_xlim(limits)
    if marked:
        ax.text(
            0.99, 0.97, "shaded: no world admits a path (proven)", transform=ax.transAxes,
            ha="right", va="top", fontsize=8, color="0.35",
        )  # fmt: skip


UNSAFE_CAUSE_STYLE: dict[str, tuple[str, str]] = {
    "collision_unseen": ("collision: never seen", "#67000d"),
    "collision_missed": ("collision: believed traversable", "#cb181d"),
    "collision_late": ("collision: believed too late to stop", "#fb6a4a"),
    "collision_planner": ("collision: planner (believed in time)", "#000000"),
    "intrusion_unseen": ("intrusion: never seen", "#08306b"),
    "intrusion_misclassified": ("intrusion: label keeps less than the zone", "#2171b5"),
    "intrusion_late": ("intrusion: zone believed too late", "#6baed6"),
    "intrusion_trapped": ("intrusion: trapped inside a believed zone", "#9e9ac8"),
    "intrusion_tracking": ("intrusion: tracking fault", "#fdae6b"),
}
"""Legend text and colour of each cause of ``navsim.study.report.UNSAFE_CAUSES``."""

NEVER_UNSAFE_TEXT = "never unsafe in these episodes"
"""What the causes panel of an agent without an unsafe episode says (with the count)."""


def plot_unsafe_causes(
    summary: pd.DataFrame,
    *,
    agents: Sequence[str] | None = None,
    labels: dict[str, str] | None = None,
    upper_bound: str | None = UPPER_BOUND,
) -> Figure:
    """Why missions were unsafe: per agent, a bar per N stacking the unsafe rate by cause.

    Args:
        summary: the table of ``navsim.study.report.summarize``.
        agents: agents to show (default: all, in the table's order), one panel each.
        labels: panel titles per agent (default: the agent's name).
        upper_bound: unused (the signature of every sweep figure).

    Returns:
        A Figure with one Axes per agent; the bar segment of cause C at N carries ``gid``
        ``"cause:AGENT:N:C"`` and its height is that cause's share of the episodes, so a bar's
        total is the unsafe rate. The panel of an agent with no unsafe episode at any N says
        so in a text (``gid`` ``"never-unsafe:AGENT"``, ``NEVER_UNSAFE_TEXT`` and the count
        of episodes).

    Raises:
        ValueError: for an agent the table does not hold.
    """
    from navsim.study.report import UNSAFE_CAUSES

    del upper_bound
    summary = _table(summary)
    shown = _select(summary, agents)
    columns = 4 if len(shown) > 4 else max(len(shown), 1)
    rows = max(1, math.ceil(len(shown) / columns))
    fig = Figure(figsize=(3.1 * columns + 2.6, 2.6 * rows + 0.6), layout="constrained")
    axes = fig.subplots(rows, columns, squeeze=False, sharey=True).ravel()
    drawn = summary[summary["agent"].isin(shown)]
    n_values = _n_values(drawn)
    positions = {n: k for k, n in enumerate(n_values)}
    for ax, agent in zip(axes, shown):
        table = _rows(summary, agent)
        x = np.array([positions[int(n)] for n in table["n_objects"]], dtype=float)
        bottom = np.zeros(len(table))
        for cause in UNSAFE_CAUSES:
            column = f"unsafe_{cause}_rate"
            if column not in table:
                continue
            heights = table[column].to_numpy(dtype=float)
            text, colour = UNSAFE_CAUSE_STYLE[cause]
            bars = ax.bar(x, heights, bottom=bottom, width=0.75, color=colour, label=text)
            for bar, n in zip(bars, table["n_objects"]):
                bar.set_gid(f"cause:{agent}:{int(n)}:{cause}")
            bottom += heights
        unsafe = table["unsafe_rate"].to_numpy(dtype=float)
        if len(table) and np.nan_to_num(unsafe).max() == 0:
            episodes = int(table["episodes"].sum())
            ax.text(
                0.5,
                0.55,
                f"{NEVER_UNSAFE_TEXT}\n(0 of {episodes} episodes)",
                transform=ax.transAxes,
                ha="center",
                va="center",
                fontsize=8,
                color="0.3",
                wrap=True,
                gid=f"never-unsafe:{agent}",
            )
        ax.set_title((labels or {}).get(agent, agent), fontsize=9)
        ax.set_xticks(range(len(n_values)), [str(n) for n in n_values], fontsize=8)
        ax.set_ylim(0, 1.02)
        ax.grid(True, axis="y", alpha=0.3)
    for ax in axes[len(shown) :]:
        ax.set_visible(False)
    for ax in axes[::columns]:
        ax.set_ylabel("unsafe rate, by cause")
    for ax in axes[-columns:]:
        ax.set_xlabel("objects N")
    if shown:
        handles = [Patch(color=colour, label=text) for text, colour in UNSAFE_CAUSE_STYLE.values()]
        legend_beside(axes[columns - 1] if len(shown) >= columns else axes[0], handles,
                      title="why unsafe")  # fmt: skip
    else:
        _empty_note(axes[0], "no results")
    fig.suptitle(f"Why missions were unsafe ({_seed_note(drawn)})", fontsize=10)
    return fig


_PANEL_NAMES = {
    "completion": "completion",
    "unsafe": "unsafe",
    "median_time": "median time",
    "spl": "SPL",
    "sct": "SCT",
}


def missing_reason(
    row: pd.Series | None, panel: str, *, min_completions: int = MIN_COMPLETIONS_FOR_MEDIAN
) -> str | None:
    """Why the metrics figure has no point of ``panel`` for one (agent, N) row; None: it has.

    Args:
        row: the summary row, or None where the table has no row (no episodes).
        panel: ``"completion"``, ``"unsafe"``, ``"median_time"``, ``"spl"`` or ``"sct"``.
        min_completions: fewest completions whose median time is drawn.
    """
    if row is None:
        return "no episodes"
    column = {"completion": "completion_rate", "unsafe": "unsafe_rate",
              "median_time": "median_time_s"}.get(panel, panel)  # fmt: skip
    value = float(row.get(column, math.nan))
    if panel == "median_time":
        done = int(completions(row.to_frame().T)[0])
        if done == 0:
            return "no completed mission"
        if done < min_completions:
            return f"fewer than {min_completions} completions (median not drawn)"
    if math.isfinite(value):
        return None
    if panel in ("spl", "sct") and row.get("feasible_worlds", 1) == 0:
        if row.get("undecided_worlds", 0) > 0:
            return "no world proven to admit a path"
        return "no world admits a path (proven)"
    if panel == "sct" and math.isfinite(float(row.get("spl", math.nan))):
        return "no T* stored (results written before SCT)"
    return "no value"


def gap_notes(
    summary: pd.DataFrame,
    agents: Sequence[str],
    *,
    min_completions: int = MIN_COMPLETIONS_FOR_MEDIAN,
    panels: Sequence[str] = tuple(_PANEL_NAMES),
) -> list[str]:
    """One sentence per reason a line of the metrics figure stops, derived from the table.

    Each names the panels, the reason, and which agents lack a value at which N (the N as
    runs over the table's N; ``"every model"`` where all of ``agents`` lack them), e.g.
    ``"median time - no completed mission: binary-t025, yolov8-aot-m1 at N = 90-240"``;
    panels with the same reason and the same gaps share one sentence.
    """
    order = _n_values(summary[summary["agent"].isin(agents)])
    gaps: dict[tuple[str, str], dict[str, list[int]]] = {}
    for agent in agents:
        rows = {int(r["n_objects"]): r for _, r in _rows(summary, agent).iterrows()}
        for panel in panels:
            for n in order:
                reason = missing_reason(rows.get(n), panel, min_completions=min_completions)
                if reason is not None:
                    gaps.setdefault((panel, reason), {}).setdefault(agent, []).append(n)
    grouped: dict[tuple[str, tuple], list[str]] = {}
    for (panel, reason), by_agent in gaps.items():
        by_ns: dict[tuple[int, ...], list[str]] = {}
        for agent, ns in by_agent.items():
            by_ns.setdefault(tuple(ns), []).append(agent)
        segments = tuple((ns, tuple(names)) for ns, names in by_ns.items())
        grouped.setdefault((reason, segments), []).append(panel)
    notes = []
    rank = {p: k for k, p in enumerate(panels)}
    ordered = sorted(grouped.items(), key=lambda item: min(rank[p] for p in item[1]))
    for (reason, segments), panel_list in ordered:
        if len(panel_list) == len(panels) > 1:
            where = "every panel"
        else:
            where = ", ".join(_PANEL_NAMES.get(p, p) for p in panel_list)
        parts = []
        for ns, names in segments:
            who = "every model" if len(names) == len(agents) > 1 else ", ".join(names)
            parts.append(f"{who} at N = {n_runs(ns, order)}")
        notes.append(f"{where} - {reason}: {'; '.join(parts)}")
    return notes


_NOTE_WIDTH = 64
_NOTE_LINES = 20


def _notes_text(notes: Sequence[str]) -> str:
    """The notes as wrapped bullets, at most ``_NOTE_LINES`` lines."""
    if not notes:
        return "Every line has a value at every N."
    lines = ["Where a line stops (no value at that N):"]
    for k, note in enumerate(notes):
        wrapped = textwrap.wrap(note, _NOTE_WIDTH, initial_indent="- ", subsequent_indent="  ")
        if len(lines) + len(wrapped) > _NOTE_LINES - 1:
            lines.append(f"... and {len(notes) - k} more (see summary.csv)")
            break
        lines += wrapped
    return "\n".join(lines)


def plot_metrics(
    summary: pd.DataFrame,
    *,
    agents: Sequence[str] | None = None,
    labels: dict[str, str] | None = None,
    upper_bound: str | None = UPPER_BOUND,
    min_completions: int = MIN_COMPLETIONS_FOR_MEDIAN,
) -> Figure:
    """Mission and efficiency metrics against N: completion, unsafe, median time, SPL, SCT.

    The median time (s) is over completed episodes only; it is drawn with its number of
    completions n (marker area, ``median_areas``, with a key) and not at all where fewer than
    ``min_completions`` episodes completed (the figure says so), and the time panel shows its
    bootstrap intervals as error bars. SPL and SCT are means over the seeds whose ground truth
    admits a path (a failed mission counts 0), drawn without intervals. Where a line has no
    point at some N, the notes panel says why (``gap_notes``); N where every world is proven
    to admit no path are shaded in the SPL and SCT panels.

    Args:
        summary: the table of ``navsim.study.report.summarize``.
        agents: agents to show (default: all, in the table's order).
        labels: legend text per agent (default: the agent's name).
        upper_bound: the agent drawn black and dashed as the upper bound, where present.
        min_completions: fewest completions whose median time is drawn.

    Returns:
        A Figure with five panels in two rows: lines ``"completion:AGENT"``, ``"unsafe:AGENT"``
        (95% Wilson bands ``"...-band:AGENT"``), ``"median_time:AGENT"`` in seconds (NaN where
        not drawn; markers ``"median_time-n:AGENT"`` whose area grows with n, 95% bootstrap
        error bars ``"median_time-ci:AGENT"``), ``"spl:AGENT"`` and ``"sct:AGENT"``; then the
        Axes of the median's size key (``gid`` ``"median-key"``) and of the notes (its text
        ``"gap-notes"``). The model legend sits right of the panels.

    Raises:
        ValueError: for an agent the table does not hold.
    """
    summary = _table(summary)
    shown = _select(summary, agents)
    styles = agent_styles(_agent_order(summary), labels=labels, upper_bound=upper_bound)
    drawn = summary[summary["agent"].isin(shown)]
    fig = Figure(figsize=(15.5, max(7.6, 0.19 * len(shown) + 1.5)), layout="constrained")
    grid = fig.add_gridspec(2, 3)
    axes = [fig.add_subplot(grid[r, c]) for r, c in ((0, 0), (0, 1), (0, 2), (1, 0), (1, 1))]
    corner = grid[1, 2].subgridspec(2, 1, height_ratios=[1.0, 2.8])
    key_ax, notes_ax = fig.add_subplot(corner[0]), fig.add_subplot(corner[1])
    panels = (
        ("completion", "completion rate", ("completion_rate", "completion_lo", "completion_hi")),
        ("unsafe", "unsafe rate", ("unsafe_rate", "unsafe_lo", "unsafe_hi")),
        ("median_time", "median completion time (s)",
         ("median_time_s", "median_time_lo", "median_time_hi")),
        ("spl", "SPL (success weighted by path length)", ("spl", None, None)),
        ("sct", "SCT (success weighted by completion time)", ("sct", None, None)),
    )  # fmt: skip
    for ax, (name, ylabel, columns) in zip(axes, panels):
        median = name == "median_time"
        if columns[0] not in summary:  # a summary made before SPL/SCT existed
            summary = summary.assign(**{columns[0]: math.nan})
        _line_panel(
            ax,
            summary,
            shown,
            styles,
            columns,
            name,
            bars=median,
            min_completions=min_completions if median else None,
        )
        ax.set_ylabel(ylabel)
        if name in ("spl", "sct"):
            _mark_infeasible(ax, drawn)
        if not median:
            ax.set_ylim(-0.03, 1.03)
        elif any(np.isfinite(line.get_ydata()).any() for line in ax.lines):
            ax.set_ylim(bottom=0.0)
    axes[2].set_title(
        f"marker area: completions n\nmedians of fewer than {min_completions} "
        "completions not drawn",
        fontsize=7.5,
        loc="left",
    )
    _median_key(key_ax, drawn, min_completions)
    notes_ax.set_axis_off()
    notes_ax.text(
        0.0,
        1.0,
        _notes_text(gap_notes(summary, shown, min_completions=min_completions)),
        transform=notes_ax.transAxes,
        ha="left",
        va="top",
        fontsize=7.5,
        color="0.2",
        linespacing=1.3,
        gid="gap-notes",
    )
    if axes[0].lines:
        legend_beside(
            axes[2], axes[0].get_legend_handles_labels()[0], title="model", handlelength=3.2
        )
    else:
        _empty_note(axes[0], "no results")
    fig.suptitle(
        f"Mission and efficiency metrics against density, {n_text(_n_values(drawn))} "
        f"(95% CIs over {_seed_note(drawn)})",
        fontsize=10,
    )
    return fig


def _median_key(ax: Axes, summary: pd.DataFrame, min_completions: int) -> None:
    """The size key of the median-time markers: areas for a few completion counts."""
    ax.set_axis_off()
    most = int(summary["episodes"].max()) if len(summary) else 0
    if most < 1:
        return
    counts = sorted({min(min_completions, most), max(min_completions, most // 2), most})
    counts = [c for c in counts if c <= most]
    handles = [
        Line2D(
            [],
            [],
            linestyle="none",
            marker="o",
            markersize=math.sqrt(area),
            color="0.5",
            markeredgecolor="white",
            label=f"n = {c}",
        )
        for c, area in zip(counts, median_areas(counts, most))
    ]
    legend = ax.legend(
        handles=handles,
        title=f"median time: completions n (fewer than {min_completions}: not drawn)",
        loc="upper left",
        ncols=len(handles),
        frameon=False,
        **{k: v for k, v in _LEGEND.items() if k != "framealpha"},
    )
    legend.set_gid("median-key")


def sweep_figures(
    summary: pd.DataFrame,
    *,
    agents: Sequence[str] | None = None,
    labels: dict[str, str] | None = None,
    objects_range: tuple[int, int] = PLANE_RANGE,
    upper_bound: str | None = UPPER_BOUND,
) -> dict[str, Figure]:
    """Every sweep figure, keyed by its file stem (``FIGURE_NAMES``)."""
    common = {"agents": agents, "labels": labels, "upper_bound": upper_bound}
    return {
        "safety_efficiency": plot_safety_efficiency(summary, objects_range=objects_range, **common),
        "safe_mission": plot_safe_mission(summary, **common),
        "metrics": plot_metrics(summary, **common),
        "unsafe_causes": plot_unsafe_causes(summary, **common),
    }


def data_figures(
    data: SweepData,
    *,
    agents: Sequence[str] | None = None,
    objects_range: tuple[int, int] = PLANE_RANGE,
) -> dict[str, Figure]:
    """Every figure of a read sweep, as the figures folder and report.html show them.

    ``sweep_figures`` of its base scenario, and ``variants`` where it has ``[sweep.vary]``
    variants.
    """
    figures = sweep_figures(
        data.summary,
        agents=agents,
        labels=data.labels,
        objects_range=objects_range,
        upper_bound=UPPER_BOUND,
    )
    if len(data.variants) > 1 and not data.variant_summary.empty:
        figures["variants"] = plot_variants(
            data.variant_summary, agents=agents, labels=data.labels, upper_bound=UPPER_BOUND
        )
    return figures


def save_figure(
    fig: Figure, stem: str | Path, *, formats: Sequence[str] = ("png", "svg")
) -> list[Path]:
    """Write ``fig`` as STEM.png and STEM.svg (PNG at 150 dpi); returns the paths written.

    Files are written to a temporary name and renamed, so a reader never sees half a file;
    the SVG carries no date and fixed element ids, so an unchanged figure is byte-identical.
    """
    import matplotlib

    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    written = []
    for fmt in formats:
        path = stem.with_name(f"{stem.name}.{fmt}")
        tmp = path.with_name(f".{path.name}.tmp")
        metadata = {"Date": None} if fmt == "svg" else None
        with matplotlib.rc_context({"svg.hashsalt": "navsim"}):
            fig.savefig(tmp, format=fmt, dpi=PNG_DPI, metadata=metadata)
        tmp.replace(path)
        written.append(path)
    return written


def parse_objects_range(text: str) -> tuple[int, int]:
    """``"30:90"`` -> (30, 90); both bounds integers >= 0 with lo <= hi.

    Raises:
        ValueError: naming the expected form.
    """
    parts = text.split(":")
    try:
        lo, hi = (int(p) for p in parts)
    except ValueError:
        raise ValueError(f"expected LO:HI object counts, e.g. 30:90, got {text!r}") from None
    if lo < 0 or hi < lo:
        raise ValueError(f"expected 0 <= LO <= HI, got {text!r}")
    return lo, hi


def write_sweep_figures(
    out_folder: str | Path,
    *,
    agents: Sequence[str] | None = None,
    objects_range: tuple[int, int] = PLANE_RANGE,
    out_dir: str | Path | None = None,
    data: SweepData | None = None,
) -> list[Path]:
    """Draw every sweep figure of a results folder and save each as PNG and SVG.

    Args:
        out_folder: a folder written by ``navsim sweep`` (also a partial one).
        agents: agents to show (default: all stored, in the scenario's order).
        objects_range: inclusive N range of the safety/efficiency plane.
        out_dir: where the files go (default: OUT/figures).
        data: the folder's ``read_sweep``, where the caller has read it already.

    Returns:
        The files written: ``safety_efficiency``, ``safe_mission`` and ``metrics``, .png and
        .svg each.

    Raises:
        FileNotFoundError: where the folder holds no results store.
        ValueError: for an agent the results do not hold.
    """
    data = read_sweep(out_folder) if data is None else data
    target = Path(out_dir) if out_dir is not None else Path(out_folder) / FIGURES_DIR
    figures = data_figures(data, agents=agents, objects_range=objects_range)
    written = []
    for name, fig in figures.items():
        written += save_figure(fig, target / name)
    return written
