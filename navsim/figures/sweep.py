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
  (the efficiency figure).

Plotted values are exactly the table's values (no jitter, no smoothing), so a test can read them
back from the Axes. Artists carry a ``gid`` naming what they show (``"plane:AGENT"``,
``"band:AGENT"``, ``"ideal"``, ...).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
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
_REFERENCE_COLOUR = "#000000"
_SIZE_RANGE = (30.0, 260.0)
"""Marker areas (points^2) of the smallest and the largest N of the plane."""


@dataclass(frozen=True)
class AgentStyle:
    """How one agent is drawn: the same in every figure of a sweep."""

    colour: str
    marker: str
    linestyle: str
    label: str


def agent_styles(
    agents: Sequence[str],
    *,
    labels: dict[str, str] | None = None,
    upper_bound: str | None = UPPER_BOUND,
) -> dict[str, AgentStyle]:
    """One colour and marker per agent, in order; the upper-bound agent black and dashed.

    Styles follow an agent's position in ``agents`` (the scenario's full order), so choosing a
    subset of agents does not recolour the rest.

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
            styles[agent] = AgentStyle(_REFERENCE_COLOUR, "*", "--", label)
            continue
        styles[agent] = AgentStyle(
            _PALETTE[k % len(_PALETTE)], _MARKERS[k % len(_MARKERS)], "-", label
        )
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


def _seed_note(summary: pd.DataFrame) -> str:
    if summary.empty:
        return "no episodes"
    lo, hi = int(summary["episodes"].min()), int(summary["episodes"].max())
    return f"{lo} seeds" if lo == hi else f"{lo}-{hi} seeds"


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
        the completion and the unsafe rate; the ideal corner is ``"ideal"``.

    Raises:
        ValueError: for an agent the table does not hold.
    """
    lo_n, hi_n = objects_range
    summary = _table(summary)
    shown = _select(summary, agents)
    styles = agent_styles(_agent_order(summary), labels=labels, upper_bound=upper_bound)
    fig = Figure(figsize=(6.4, 5.2), layout="constrained")
    ax = fig.add_subplot()
    in_range = summary[(summary["n_objects"] >= lo_n) & (summary["n_objects"] <= hi_n)]
    n_values = sorted(int(n) for n in in_range["n_objects"].unique())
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
            linewidth=0.8,
            alpha=0.5,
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
    ax.set_title(
        f"Safety / efficiency, N = {lo_n}..{hi_n} (95% CIs over {_seed_note(in_range)})",
        fontsize=10,
    )
    ax.grid(True, alpha=0.3)
    if not handles:
        _empty_note(ax, f"no results for N in {lo_n}..{hi_n}")
        return fig
    fig.legend(handles=handles, title="model", loc="outside right upper", **_LEGEND)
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
    fig.legend(
        handles=size_handles,
        title="objects",
        loc="outside right lower",
        labelspacing=1.2,
        borderpad=0.9,
        **_LEGEND,
    )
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


def _line_panel(
    ax: Axes,
    summary: pd.DataFrame,
    shown: Sequence[str],
    styles: dict[str, AgentStyle],
    columns: tuple[str, str | None, str | None],
    tag: str,
    *,
    bars: bool = False,
) -> None:
    """One line per agent against N with its 95% interval: a band, or error bars (sparse data).

    ``columns`` is (value, low, high); low and high None draw the line alone.
    """
    column, lo_column, hi_column = columns
    band_alpha = min(0.14, max(0.05, 0.5 / max(len(shown), 1)))
    for agent in shown:
        rows = _rows(summary, agent)
        if rows.empty:
            continue
        style = styles[agent]
        n = rows["n_objects"].to_numpy(dtype=float)
        y = rows[column].to_numpy(dtype=float)
        reference = style.linestyle == "--"
        if lo_column is not None and hi_column is not None:
            lo, hi = rows[lo_column].to_numpy(dtype=float), rows[hi_column].to_numpy(dtype=float)
            alpha = band_alpha * (0.5 if reference else 1.0)
            _interval(ax, (n, y, lo, hi), style, tag, agent, bars=bars, band_alpha=alpha)
        ax.plot(
            n,
            y,
            color=style.colour,
            linestyle=style.linestyle,
            marker=style.marker,
            markersize=4.5,
            linewidth=1.8 if reference else 1.4,
            label=style.label,
            gid=f"{tag}:{agent}",
        )
    n_values = sorted(int(n) for n in summary[summary["agent"].isin(shown)]["n_objects"].unique())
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
    band_alpha: float,
) -> None:
    """A line's 95% interval: error bars (``TAG-ci:AGENT``) or a band (``TAG-band:AGENT``).

    ``data`` is (N, value, low, high), one entry per point.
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
    ax.fill_between(
        n, lo, hi, color=style.colour, alpha=band_alpha, linewidth=0, gid=f"{tag}-band:{agent}"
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
        y = safe_mission_rate) over its 95% Wilson band (``"safe_mission-band:AGENT"``). Each
        N at which every world is proven infeasible (``feasible_worlds`` and
        ``undecided_worlds`` 0) is shaded and labelled (``"infeasible:N"``).

    Raises:
        ValueError: for an agent the table does not hold.
    """
    summary = _table(summary)
    shown = _select(summary, agents)
    styles = agent_styles(_agent_order(summary), labels=labels, upper_bound=upper_bound)
    fig = Figure(figsize=(7.6, 4.4), layout="constrained")
    ax = fig.add_subplot()
    columns = ("safe_mission_rate", "safe_mission_lo", "safe_mission_hi")
    _line_panel(ax, summary, shown, styles, columns, "safe_mission")
    _mark_infeasible(ax, summary[summary["agent"].isin(shown)])
    ax.set_ylim(-0.03, 1.03)
    ax.set_ylabel("safe-mission rate (completed, never unsafe)")
    ax.set_title(f"Safe missions against density (95% CIs over {_seed_note(summary)})", fontsize=10)
    if ax.lines:
        fig.legend(title="model", loc="outside right upper", **_LEGEND)
    else:
        _empty_note(ax, "no results")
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
        total is the unsafe rate.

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
    n_values = sorted(int(n) for n in summary[summary["agent"].isin(shown)]["n_objects"].unique())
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
        fig.legend(handles=handles, loc="outside right upper", title="why unsafe", **_LEGEND)
    else:
        _empty_note(axes[0], "no results")
    fig.suptitle(f"Why missions were unsafe ({_seed_note(summary)})", fontsize=10)
    return fig


def plot_metrics(
    summary: pd.DataFrame,
    *,
    agents: Sequence[str] | None = None,
    labels: dict[str, str] | None = None,
    upper_bound: str | None = UPPER_BOUND,
) -> Figure:
    """Mission and efficiency metrics against N: completion, unsafe, median time, SPL, SCT.

    The median time is over completed episodes only; an (agent, N) that completed nothing has
    no point (a gap in its line), so the time panel shows its bootstrap intervals as error bars.
    SPL and SCT are means over the seeds whose ground truth admits a path (a failed mission
    counts 0), drawn without intervals.

    Returns:
        A Figure with six Axes in two rows: lines ``"completion:AGENT"``, ``"unsafe:AGENT"``
        (95% Wilson bands ``"...-band:AGENT"``), ``"median_time:AGENT"`` in seconds (95%
        bootstrap error bars ``"median_time-ci:AGENT"``), ``"spl:AGENT"`` and ``"sct:AGENT"``;
        the sixth Axes holds the legend.

    Raises:
        ValueError: for an agent the table does not hold.
    """
    summary = _table(summary)
    shown = _select(summary, agents)
    styles = agent_styles(_agent_order(summary), labels=labels, upper_bound=upper_bound)
    fig = Figure(figsize=(14.0, 7.6), layout="constrained")
    axes = fig.subplots(2, 3).ravel()
    panels = (
        ("completion", "completion rate", ("completion_rate", "completion_lo", "completion_hi")),
        ("unsafe", "unsafe rate", ("unsafe_rate", "unsafe_lo", "unsafe_hi")),
        ("median_time", "median completion time (s)",
         ("median_time_s", "median_time_lo", "median_time_hi")),
        ("spl", "SPL (success weighted by path length)", ("spl", None, None)),
        ("sct", "SCT (success weighted by completion time)", ("sct", None, None)),
    )  # fmt: skip
    for ax, (name, ylabel, columns) in zip(axes, panels):
        bars = name == "median_time"
        if columns[0] not in summary:  # a summary made before SPL/SCT existed
            summary = summary.assign(**{columns[0]: math.nan})
        _line_panel(ax, summary, shown, styles, columns, name, bars=bars)
        ax.set_ylabel(ylabel)
        if not bars:
            ax.set_ylim(-0.03, 1.03)
        elif np.isfinite(summary["median_time_s"].to_numpy(dtype=float)).any():
            ax.set_ylim(bottom=0.0)
    legend_ax = axes[-1]
    legend_ax.set_axis_off()
    if axes[0].lines:
        legend_ax.legend(
            *axes[0].get_legend_handles_labels(), title="model", loc="center", **_LEGEND
        )
    else:
        _empty_note(axes[0], "no results")
    fig.suptitle(
        f"Mission and efficiency metrics against density (95% CIs over {_seed_note(summary)})",
        fontsize=10,
    )
    return fig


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
    figures = sweep_figures(
        data.summary,
        agents=agents,
        labels=data.labels,
        objects_range=objects_range,
        upper_bound=UPPER_BOUND,
    )
    written = []
    for name, fig in figures.items():
        written += save_figure(fig, target / name)
    return written
