"""Pictures a reader can trust (issue 24): read back from the Figure what a reader relies on.

Titles name the N drawn, every agent of a 15-agent study has its own style, legends sit
outside the data and the title, bands stay translucent, medians come with their n and not
below the stated minimum, stopped lines and never-unsafe panels say why. The summaries are
synthetic (one row per agent and N, the columns of ``navsim.study.report.summarize``), so
each case is built exactly and the tests run in seconds.
"""

import math

import matplotlib
import numpy as np
import pandas as pd
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PathCollection, PolyCollection
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.legend import Legend

from navsim.figures.sweep import (
    BAND_FACE_ALPHA_MAX,
    BANDS_TOTAL_ALPHA,
    MIN_COMPLETIONS_FOR_MEDIAN,
    NEVER_UNSAFE_TEXT,
    agent_styles,
    gap_notes,
    missing_reason,
    n_runs,
    n_text,
    plot_metrics,
    plot_safe_mission,
    plot_safety_efficiency,
    plot_unsafe_causes,
)
from navsim.study.report import UNSAFE_CAUSES

matplotlib.use("Agg")

SENSING = [
    "oracle", "m0", "m1", "oracle-fov90", "oracle-occluded", "oracle-detect", "oracle-all",
    "m0-fov90", "m0-occluded", "m0-detect", "m0-all", "m1-fov90", "m1-occluded", "m1-detect",
    "m1-all",
]  # fmt: skip
"""The sensing study's agents: the oracle and 14 others."""


def cell(agent: str, n: int, *, episodes: int = 40, done: int = 40, unsafe: int = 0,
         median: float = 30.0, spl: float | None = None, sct: float | None = None,
         feasible: int | None = None, undecided: int = 0) -> dict:  # fmt: skip
    """One summary row: ``done`` of ``episodes`` completed, ``unsafe`` unsafe (all by one
    cause), the median time (s) of the completions, SPL/SCT (default: the completion rate)."""
    feasible = episodes if feasible is None else feasible
    row = {"agent": agent, "n_objects": n, "episodes": episodes,
           "feasible_worlds": feasible, "undecided_worlds": undecided}  # fmt: skip
    for name, hits in (("completion", done), ("unsafe", unsafe), ("collision", 0),
                       ("safe_mission", min(done, episodes - unsafe))):  # fmt: skip
        rate = hits / episodes
        row[f"{name}_rate"] = rate
        row[f"{name}_lo"], row[f"{name}_hi"] = max(rate - 0.1, 0.0), min(rate + 0.1, 1.0)
    for cause in UNSAFE_CAUSES:
        row[f"unsafe_{cause}_rate"] = unsafe / episodes if cause == "intrusion_late" else 0.0
    has = done > 0
    row["median_time_s"] = median if has else math.nan
    row["median_time_lo"] = median - 2.0 if has else math.nan
    row["median_time_hi"] = median + 3.0 if has else math.nan
    no_path = feasible == 0
    row["spl"] = math.nan if no_path else (done / episodes if spl is None else spl)
    row["spl_episodes"] = 0 if no_path else feasible
    row["sct"] = math.nan if no_path else (0.8 * done / episodes if sct is None else sct)
    row["sct_episodes"] = row["spl_episodes"]
    return row


def table(cells: list[dict]) -> pd.DataFrame:
    return pd.DataFrame(cells)


def sensing_summary() -> pd.DataFrame:
    return table([cell(a, n, done=40 - 2 * k, unsafe=k) for k, a in enumerate(SENSING)
                  for n in (15, 30, 60, 90)])  # fmt: skip


def by_gid(fig: Figure, gid: str):
    found = [a for ax in fig.axes for a in ax.get_children() if a.get_gid() == gid]
    assert len(found) == 1, f"expected one artist {gid!r}, found {len(found)}"
    return found[0]


def legends(fig: Figure) -> list[Legend]:
    return [*fig.legends, *(a for ax in fig.axes for a in ax.get_children()
                            if isinstance(a, Legend))]  # fmt: skip


def drawn(fig: Figure):
    """The figure drawn once (layout done) and its renderer."""
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return canvas.get_renderer()


# --- titles come from the data -------------------------------------------------------------


def test_the_plane_title_names_the_n_plotted_not_the_papers_range():
    summary = table([cell(a, n) for a in ("oracle", "m0") for n in (15, 45, 120, 200)])
    wide = plot_safety_efficiency(summary, objects_range=(0, 500))
    assert "N = 15, 45, 120, 200 (" in wide.get_suptitle()
    assert "30" not in wide.get_suptitle() and "90" not in wide.get_suptitle()
    default = plot_safety_efficiency(summary)  # the paper's 30..90 holds only N = 45 here
    assert "N = 45 (" in default.get_suptitle() and "30..90" not in default.get_suptitle()
    assert "40 seeds" in default.get_suptitle()
    for fig in (plot_safe_mission(summary), plot_metrics(summary)):
        assert "N = 15, 45, 120, 200 (" in fig.get_suptitle()


def test_titles_count_the_seeds_of_the_agents_shown():
    summary = table([cell("oracle", 30, episodes=40), cell("m0", 30, episodes=10, done=10)])
    assert "10 seeds" in plot_safety_efficiency(summary, agents=["m0"]).get_suptitle()
    assert "10-40 seeds" in plot_safe_mission(summary).get_suptitle()


def test_n_text_and_runs():
    assert n_text([90, 30, 60]) == "N = 30, 60, 90"
    assert n_text(range(10, 100, 10)) == "N = 10..90, 9 values"
    order = [15, 30, 60, 90, 120, 180, 240]
    assert n_runs([90, 120, 180, 240], order) == "90-240"
    assert n_runs([15, 60, 90, 240], order) == "15, 60-90, 240"


# --- distinct styles, legends outside -------------------------------------------------------


def test_fourteen_agents_and_the_oracle_are_all_drawn_differently():
    styles = agent_styles(SENSING)
    triples = [(s.colour, s.marker, s.linestyle) for s in styles.values()]
    assert len(set(triples)) == len(SENSING) == 15
    assert styles["oracle"].reference and styles["oracle"].linestyle == "--"
    assert not any(s.reference for a, s in styles.items() if a != "oracle")
    fig = plot_safe_mission(sensing_summary())
    lines = [by_gid(fig, f"safe_mission:{a}") for a in SENSING]
    drawn_styles = {(to_rgba(x.get_color()), x.get_marker(), x.get_linestyle()) for x in lines}
    assert len(drawn_styles) == 15
    (legend,) = legends(fig)
    handles = {(to_rgba(h.get_color()), h.get_marker(), h.get_linestyle())
               for h in legend.legend_handles}  # fmt: skip
    assert handles == drawn_styles


def test_styles_stay_distinct_for_hundreds_of_agents():
    names = [f"agent-{k}" for k in range(700)]
    styles = agent_styles(names, upper_bound=None)
    assert len({(s.colour, s.marker, str(s.linestyle)) for s in styles.values()}) == 700
    # a subset keeps its styles (position in the full order decides)
    assert agent_styles(names[:15], upper_bound=None)["agent-14"] == styles["agent-14"]


@pytest.mark.parametrize("plot", [plot_safety_efficiency, plot_safe_mission, plot_metrics,
                                  plot_unsafe_causes])  # fmt: skip
def test_legends_cover_neither_data_nor_the_title(plot):
    fig = plot(sensing_summary())
    renderer = drawn(fig)
    title = fig._suptitle.get_window_extent(renderer)
    panels = [ax.get_window_extent(renderer) for ax in fig.axes if ax.axison]
    assert legends(fig)
    for legend in legends(fig):
        box = legend.get_window_extent(renderer)
        assert not box.overlaps(title), f"legend {legend.get_title().get_text()!r} on the title"
        for panel in panels:
            assert not box.overlaps(panel), f"legend {legend.get_title().get_text()!r} on data"
        # inside the figure: nothing clipped
        assert box.x0 >= 0 and box.y0 >= 0
        assert box.x1 <= fig.bbox.width + 0.5 and box.y1 <= fig.bbox.height + 0.5


# --- translucent bands with outlines --------------------------------------------------------


def test_bands_are_translucent_with_outlines_in_the_agents_colour():
    summary = table([cell(a, n, done=0) for a in SENSING[:7] for n in (60, 90, 120)])
    fig = plot_safe_mission(summary)  # seven identical bands at 0..0.1, as from N = 60
    styles = agent_styles(SENSING[:7])
    faces = []
    for agent in SENSING[:7]:
        band = by_gid(fig, f"safe_mission-band:{agent}")
        assert isinstance(band, PolyCollection)
        face, edge = band.get_facecolor()[0], band.get_edgecolor()[0]
        colour = to_rgba(styles[agent].colour)
        np.testing.assert_allclose(face[:3], colour[:3])
        np.testing.assert_allclose(edge[:3], colour[:3])
        assert 0 < face[3] <= BAND_FACE_ALPHA_MAX and edge[3] > 2 * face[3]
        assert band.get_linewidth()[0] > 0
        faces.append(face[3])
    stacked = 1.0 - np.prod(1.0 - np.array(faces))  # opacity where all seven overlap
    assert stacked <= BANDS_TOTAL_ALPHA + 1e-9 < 0.5


# --- the unsafe-causes panel of a never-unsafe agent ----------------------------------------


def test_a_never_unsafe_agent_says_so():
    summary = table([cell("oracle", n) for n in (15, 30)]
                    + [cell("m0", n, unsafe=3) for n in (15, 30)])  # fmt: skip
    fig = plot_unsafe_causes(summary)
    note = by_gid(fig, "never-unsafe:oracle")
    assert NEVER_UNSAFE_TEXT in note.get_text() and "0 of 80" in note.get_text()
    assert note.axes.get_title() == "oracle"
    assert not [a for ax in fig.axes for a in ax.texts if a.get_gid() == "never-unsafe:m0"]


# --- medians with their n, not below the minimum -------------------------------------------


def test_medians_are_drawn_with_their_n_and_not_under_the_minimum():
    assert isinstance(MIN_COMPLETIONS_FOR_MEDIAN, int) and MIN_COMPLETIONS_FOR_MEDIAN >= 2
    k = MIN_COMPLETIONS_FOR_MEDIAN
    done = {15: 40, 30: 12, 60: k, 90: k - 1, 120: 1, 180: 0}
    medians = {15: 20.0, 30: 25.0, 60: 33.0, 90: 50.0, 120: 96.0, 180: math.nan}
    summary = table([cell("oracle", n, done=d, median=medians[n]) for n, d in done.items()])
    fig = plot_metrics(summary)
    line = by_gid(fig, "median_time:oracle")
    np.testing.assert_allclose(line.get_ydata(), [20.0, 25.0, 33.0, np.nan, np.nan, np.nan])
    points = by_gid(fig, "median_time-n:oracle")
    assert isinstance(points, PathCollection)
    np.testing.assert_allclose(points.get_offsets(), [[15, 20.0], [30, 25.0], [60, 33.0]])
    sizes = points.get_sizes()
    assert sizes[0] > sizes[1] > sizes[2] > 0  # area grows with n: 40 > 12 > k completions
    # the 96 s of a single completion appears nowhere in the panel (no point, no error bar)
    panel = line.axes
    bars = by_gid(fig, "median_time-ci:oracle")
    assert np.array(bars.get_segments())[:, :, 1].max() < 96.0
    assert panel.get_ylim()[1] < 96.0
    # the figure says the minimum, in the panel's title and in the size key
    assert f"fewer than {k} completions not drawn" in panel.get_title(loc="left")
    key = by_gid(fig, "median-key")
    assert f"fewer than {k}" in key.get_title().get_text()
    assert {t.get_text() for t in key.get_texts()} >= {f"n = {k}", "n = 40"}


def test_the_minimum_is_a_parameter():
    summary = table([cell("oracle", 15, done=1, median=96.0)])
    fig = plot_metrics(summary, min_completions=1)
    np.testing.assert_allclose(by_gid(fig, "median_time:oracle").get_ydata(), [96.0])
    assert "fewer than 1 completions" in by_gid(fig, "median_time:oracle").axes.get_title("left")


# --- lines that stop say why ----------------------------------------------------------------


def test_stopped_lines_say_why_from_the_data():
    ns = (15, 30, 60, 90, 120, 180, 240)
    k = MIN_COMPLETIONS_FOR_MEDIAN
    done_m0 = {15: 30, 30: 20, 60: 8, 90: k - 2, 120: 0, 180: 0, 240: 0}
    cells = []
    for n in ns:
        no_world = n == 240
        cells.append(cell("oracle", n, done=0 if no_world else 40,
                          feasible=0 if no_world else 30))  # fmt: skip
        cells.append(cell("m0", n, done=done_m0[n], feasible=0 if no_world else 30))
    summary = table(cells)
    fig = plot_metrics(summary)
    shaded = [a.axes for ax in fig.axes for a in ax.patches if a.get_gid() == "infeasible:240"]
    for panel in ("spl", "sct"):
        line = by_gid(fig, f"{panel}:m0")
        assert np.isnan(line.get_ydata()[-1]) and np.isfinite(line.get_ydata()[:-1]).all()
        assert line.axes in shaded  # the N without a world admitting a path is shaded
    text = by_gid(fig, "gap-notes").get_text().replace("\n  ", " ")
    assert "SPL, SCT - no world admits a path (proven): every model at N = 240" in text
    assert "median time - no completed mission: oracle at N = 240; m0 at N = 120-240" in text
    assert f"fewer than {k} completions (median not drawn): m0 at N = 90" in text
    # no note where every line has every value
    full = plot_metrics(table([cell("oracle", n) for n in (15, 30)]))
    assert by_gid(full, "gap-notes").get_text() == "Every line has a value at every N."


def test_gap_reasons():
    row = pd.Series(cell("m0", 90, done=0, feasible=0, undecided=2))
    assert missing_reason(row, "spl") == "no world proven to admit a path"
    assert missing_reason(row, "median_time") == "no completed mission"
    assert missing_reason(row, "completion") is None
    assert missing_reason(None, "unsafe") == "no episodes"
    old = pd.Series({**cell("m0", 90), "sct": math.nan})
    assert missing_reason(old, "sct") == "no T* stored (results written before SCT)"
    # an agent without rows at an N the others have
    summary = table([cell("oracle", 15), cell("oracle", 30), cell("m0", 15)])
    assert gap_notes(summary, ["oracle", "m0"]) == ["every panel - no episodes: m0 at N = 30"]
