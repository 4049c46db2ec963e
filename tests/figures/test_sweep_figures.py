"""Sweep figures drawn from a small real sweep: plotted values read back from the Axes."""

import xml.etree.ElementTree as ET

import matplotlib
import numpy as np
import pandas as pd
import pytest
from matplotlib.collections import LineCollection, PathCollection, PolyCollection
from matplotlib.figure import Figure
from matplotlib.legend import Legend
from PIL import Image

from navsim.cli.main import main
from navsim.figures.sweep import (
    FIGURE_NAMES,
    MIN_COMPLETIONS_FOR_MEDIAN,
    agent_styles,
    parse_objects_range,
    plot_metrics,
    plot_safe_mission,
    plot_safety_efficiency,
    plot_unsafe_causes,
    sweep_figures,
    write_sweep_figures,
)
from navsim.study.report import UNSAFE_CAUSES
from navsim.study.results import model_labels, read_sweep, scenario_order
from navsim.study.scenario import load_scenario
from navsim.study.sweep import run_sweep

matplotlib.use("Agg")

AGENTS = ["oracle", "binary-t075", "yolov8-aot-m1"]
SCENARIO = """
name = "plots-test"
description = "figure tests: three agents, N 15/30/60, four seeds"
[sweep]
objects = [15, 30, 60]
seeds = 4
baseline = "oracle"
[agents]
oracle = "oracle"
binary-t075 = "binary-t075"
yolov8-aot-m1 = "yolov8-aot-m1"
[scoring]
time_limit_s = 60.0
"""


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """A real 36-episode sweep folder, and its summary."""
    root = tmp_path_factory.mktemp("sweep")
    path = root / "plots-test.toml"
    path.write_text(SCENARIO)
    out = root / "out"
    outcome = run_sweep(load_scenario(path), out, jobs=2, progress=False)
    assert outcome.errors == 0 and outcome.ran == 36
    return out, read_sweep(out).summary


def by_gid(fig: Figure, gid: str):
    found = [a for ax in fig.axes for a in ax.get_children() if a.get_gid() == gid]
    assert len(found) == 1, f"expected one artist {gid!r}, found {len(found)}"
    return found[0]


def gids(fig: Figure, prefix: str) -> set[str]:
    return {
        a.get_gid()
        for ax in fig.axes
        for a in ax.get_children()
        if (a.get_gid() or "").startswith(prefix)
    }


def legend_texts(fig: Figure) -> set[str]:
    """Every legend entry's text, of the figure's and its Axes' legends."""
    legends = [*fig.legends, *(a for ax in fig.axes for a in ax.get_children()
                               if isinstance(a, Legend))]  # fmt: skip
    return {t.get_text() for legend in legends for t in legend.get_texts()}


def rows(summary: pd.DataFrame, agent: str, lo: int = 0, hi: int = 10**6) -> pd.DataFrame:
    r = summary[(summary["agent"] == agent) & summary["n_objects"].between(lo, hi)]
    return r.sort_values("n_objects")


def test_the_summary_is_in_scenario_order_with_every_cell(sweep):
    _, summary = sweep
    assert list(dict.fromkeys(summary["agent"])) == AGENTS
    assert len(summary) == 9 and (summary["episodes"] == 4).all()


def test_plane_markers_are_the_table_values_over_the_sub_range(sweep):
    _, summary = sweep
    fig = plot_safety_efficiency(summary)
    assert isinstance(fig, Figure)
    for agent in AGENTS:
        expected = rows(summary, agent, 30, 90)
        assert list(expected["n_objects"]) == [30, 60]
        markers = by_gid(fig, f"plane:{agent}")
        assert isinstance(markers, PathCollection)
        np.testing.assert_allclose(
            markers.get_offsets(), expected[["completion_rate", "unsafe_rate"]].to_numpy()
        )
        sizes = markers.get_sizes()
        assert len(sizes) == 2 and sizes[1] > sizes[0]


def test_plane_interval_bars_span_both_wilson_intervals(sweep):
    _, summary = sweep
    fig = plot_safety_efficiency(summary)
    for agent in AGENTS:
        expected = rows(summary, agent, 30, 90)
        x_bars = by_gid(fig, f"plane-ci:{agent}:x")
        y_bars = by_gid(fig, f"plane-ci:{agent}:y")
        assert isinstance(x_bars, LineCollection)
        x_segments = np.array(x_bars.get_segments())
        y_segments = np.array(y_bars.get_segments())
        np.testing.assert_allclose(x_segments[:, 0, 0], expected["completion_lo"])
        np.testing.assert_allclose(x_segments[:, 1, 0], expected["completion_hi"])
        np.testing.assert_allclose(x_segments[:, 0, 1], expected["unsafe_rate"])
        np.testing.assert_allclose(y_segments[:, 0, 1], expected["unsafe_lo"])
        np.testing.assert_allclose(y_segments[:, 1, 1], expected["unsafe_hi"])
        np.testing.assert_allclose(y_segments[:, 0, 0], expected["completion_rate"])


def test_plane_marks_the_ideal_corner_and_names_the_models(sweep):
    _, summary = sweep
    fig = plot_safety_efficiency(summary)
    ideal = by_gid(fig, "ideal")
    assert (1.0, 0.0) in set(zip(ideal.get_xdata(), ideal.get_ydata()))
    texts = legend_texts(fig)
    assert set(AGENTS) <= texts
    assert {"N = 30", "N = 60"} <= texts and "N = 15" not in texts
    assert "N = 30, 60 " in fig.get_suptitle() and "90" not in fig.get_suptitle()


def test_plane_sub_range_and_agent_choice(sweep):
    _, summary = sweep
    fig = plot_safety_efficiency(summary, objects_range=(60, 60), agents=["binary-t075"])
    assert gids(fig, "plane:") == {"plane:binary-t075"}
    expected = rows(summary, "binary-t075", 60, 60)
    np.testing.assert_allclose(
        by_gid(fig, "plane:binary-t075").get_offsets(),
        expected[["completion_rate", "unsafe_rate"]].to_numpy(),
    )
    with pytest.raises(ValueError, match="no-such-agent"):
        plot_safety_efficiency(summary, agents=["no-such-agent"])
    empty = plot_safety_efficiency(summary, objects_range=(500, 600))
    assert not gids(empty, "plane:")
    assert any("no results" in t.get_text() for t in empty.axes[0].texts)


def test_safe_mission_lines_bands_and_the_dashed_oracle(sweep):
    _, summary = sweep
    fig = plot_safe_mission(summary)
    for agent in AGENTS:
        expected = rows(summary, agent)
        line = by_gid(fig, f"safe_mission:{agent}")
        np.testing.assert_array_equal(line.get_xdata(), expected["n_objects"])
        np.testing.assert_allclose(line.get_ydata(), expected["safe_mission_rate"])
        assert line.get_linestyle() == ("--" if agent == "oracle" else "-")
        band = by_gid(fig, f"safe_mission-band:{agent}")
        assert isinstance(band, PolyCollection)
        vertices = {tuple(np.round(v, 9)) for v in band.get_paths()[0].vertices}
        for n, lo, hi in expected[["n_objects", "safe_mission_lo", "safe_mission_hi"]].to_numpy():
            assert (round(n, 9), round(lo, 9)) in vertices
            assert (round(n, 9), round(hi, 9)) in vertices
    assert set(AGENTS) <= legend_texts(fig)


def test_metric_panels_show_completion_unsafe_median_time_spl_and_sct(sweep):
    _, summary = sweep
    # four seeds a cell: draw medians from a single completion on to read every one back
    fig = plot_metrics(summary, min_completions=1)
    assert len(fig.axes) == 7  # five panels, the median's size key and the notes
    panels = ("completion", "unsafe", "median_time", "spl", "sct")
    columns = ("completion_rate", "unsafe_rate", "median_time_s", "spl", "sct")
    for agent in AGENTS:
        expected = rows(summary, agent)
        for k, (panel, column) in enumerate(zip(panels, columns)):
            line = by_gid(fig, f"{panel}:{agent}")
            assert line.axes is fig.axes[k]
            np.testing.assert_array_equal(line.get_xdata(), expected["n_objects"])
            np.testing.assert_allclose(line.get_ydata(), expected[column], equal_nan=True)
    assert by_gid(fig, "completion:oracle").get_linestyle() == "--"
    assert gids(fig, "spl-") == gids(fig, "sct-") == set()  # means, drawn without intervals
    assert np.isfinite(summary["sct"]).all() and summary["sct"].between(0, 1).all()
    assert legend_texts(fig) >= set(AGENTS)
    # by default no median of fewer than MIN_COMPLETIONS_FOR_MEDIAN (> 4) completions is drawn
    assert MIN_COMPLETIONS_FOR_MEDIAN > 4
    default = plot_metrics(summary)
    for agent in AGENTS:
        assert np.isnan(by_gid(default, f"median_time:{agent}").get_ydata()).all()
        assert len(by_gid(default, f"median_time-n:{agent}").get_offsets()) == 0


def test_a_subset_of_agents_keeps_its_colours(sweep):
    _, summary = sweep
    full = plot_safe_mission(summary)
    subset = plot_safe_mission(summary, agents=["yolov8-aot-m1"])
    assert gids(subset, "safe_mission:") == {"safe_mission:yolov8-aot-m1"}
    colour = by_gid(full, "safe_mission:yolov8-aot-m1").get_color()
    assert by_gid(subset, "safe_mission:yolov8-aot-m1").get_color() == colour
    styles = agent_styles(AGENTS)
    assert styles["oracle"].linestyle == "--"
    assert len({s.colour for s in styles.values()}) == 3


def test_unsafe_cause_bars_stack_the_table_values_up_to_the_unsafe_rate(sweep):
    _, summary = sweep
    fig = plot_unsafe_causes(summary)
    for agent in AGENTS:
        for _, row in rows(summary, agent).iterrows():
            n, top = int(row["n_objects"]), 0.0
            for cause in UNSAFE_CAUSES:
                bar = by_gid(fig, f"cause:{agent}:{n}:{cause}")
                assert bar.get_y() == pytest.approx(top)
                assert bar.get_height() == pytest.approx(row[f"unsafe_{cause}_rate"])
                top += bar.get_height()
            assert top == pytest.approx(row["unsafe_rate"])
    # the sweep has unsafe episodes, so some segment has height
    assert max(b.get_height() for b in (by_gid(fig, g) for g in gids(fig, "cause:"))) > 0


def test_densities_without_a_feasible_world_are_shaded(sweep):
    _, summary = sweep
    table = summary.copy()
    assert not gids(plot_safe_mission(table), "infeasible:")  # every N has feasible worlds
    table.loc[table["n_objects"] == 60, "feasible_worlds"] = 0
    fig = plot_safe_mission(table)
    assert gids(fig, "infeasible:") == {"infeasible:60"}
    span = by_gid(fig, "infeasible:60")
    assert span.get_x() == pytest.approx(45.0)  # halfway to N = 30
    assert span.get_x() + span.get_width() > 60.0


def test_figures_of_no_results_still_draw():
    for fig in sweep_figures(pd.DataFrame([])).values():
        assert isinstance(fig, Figure)
        fig.canvas.draw()


def is_non_trivial_png(path) -> bool:
    with Image.open(path) as image:
        image.load()
        assert image.format == "PNG" and image.width > 200 and image.height > 200
        extrema = image.convert("RGB").getextrema()
    return any(lo != hi for lo, hi in extrema)


def test_write_sweep_figures_writes_png_and_svg(sweep, tmp_path):
    out, _ = sweep
    written = write_sweep_figures(out, out_dir=tmp_path / "figs")
    assert sorted(p.name for p in written) == sorted(
        f"{name}.{ext}" for name in FIGURE_NAMES for ext in ("png", "svg")
    )
    for path in written:
        assert path.stat().st_size > 5000
        if path.suffix == ".png":
            assert is_non_trivial_png(path)
        else:
            assert ET.parse(path).getroot().tag.endswith("svg")


def test_plot_command_writes_figures_and_the_report(sweep, tmp_path, capsys):
    out, _ = sweep
    assert main(["plot", str(out)]) == 0  # the whole sweep: OUT/figures and OUT/report.html
    printed = capsys.readouterr().out.split()
    assert str(out / "report.html") in printed and str(out / "figures" / "metrics.png") in printed
    own = {p: p.read_bytes() for p in [out / "report.html", *(out / "figures").iterdir()]}
    assert "yolov8-aot-m1" in own[out / "report.html"].decode().split("<h2>")[1]  # its summary

    figs = tmp_path / "chosen"
    argv = ["plot", str(out), "--agents", "oracle,binary-t075", "--objects-range", "15:30"]
    assert main([*argv, "--out-dir", str(figs)]) == 0
    printed = capsys.readouterr().out.split()
    assert str(figs / "report.html") in printed and str(out / "report.html") not in printed
    assert {p.name for p in figs.iterdir()} >= {"safety_efficiency.png", "safe_mission.svg"}
    subset = (figs / "report.html").read_text()
    assert "binary-t075" in subset and "yolov8-aot-m1" not in subset.split("<h2>")[1]
    # the sweep's own report and figures are untouched
    assert {p: p.read_bytes() for p in own} == own


def test_a_subset_without_out_dir_is_refused_and_writes_nothing(sweep, capsys):
    out, _ = sweep
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*")}
    for extra in (["--agents", "oracle"], ["--objects-range", "15:30"]):
        assert main(["plot", str(out), *extra]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--out-dir" in err[0]
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == before


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--objects-range", "90"], "--objects-range"),
        (["--objects-range", "90:30"], "--objects-range"),
        (["--agents", "nobody"], "nobody"),
    ],
)
def test_plot_command_errors_are_one_line(sweep, extra, needle, capsys, tmp_path):
    out, _ = sweep
    assert main(["plot", str(out), *extra, "--out-dir", str(tmp_path / "figs")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]


def test_plot_command_refuses_a_folder_without_a_store(tmp_path, capsys):
    assert main(["plot", str(tmp_path)]) == 2
    assert "results.sqlite" in capsys.readouterr().err


def test_small_parsers():
    assert parse_objects_range("30:90") == (30, 90)
    with pytest.raises(ValueError):
        parse_objects_range("a:b")
    assert scenario_order(SCENARIO) == (AGENTS, "oracle")
    assert scenario_order("not [ toml") == (None, None)
    episodes = pd.DataFrame({"agent": ["a", "b"], "model": ["a", "m"]})
    assert model_labels(episodes) == {"a": "a", "b": "b (m)"}
