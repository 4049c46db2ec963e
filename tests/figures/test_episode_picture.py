"""Episode pictures from traces: a hand-built collision, a clean flight, the GIF, the command."""

import matplotlib
import numpy as np
import pytest
from conftest import make_world
from matplotlib.colors import to_rgba
from PIL import Image

from navsim.agents import Agent, resolve_agent
from navsim.cli.main import main
from navsim.config import Scenario
from navsim.episode import Trace, run_episode
from navsim.figures.episode import (
    TRUE_COLOURS,
    animation_times,
    episode_view,
    flown_path,
    outcome_text,
    plot_episode,
    plot_episode_file,
    trace_document,
)
from navsim.perception.model import three_way
from navsim.world import BG, ID, OOD

matplotlib.use("Agg")

BLOCKER = (30.0, 40.0, 12.0)
"""An id object on the straight start -> goal line: whoever does not see it hits it."""


def blocked_world():
    return make_world([(BLOCKER, 1.0, ID), ((50, 62, 12), 1.0, OOD), ((55, 30, 8), 1.0, BG)])


def traced(agent: Agent) -> Trace:
    trace = Trace()
    run_episode(Scenario(), agent, n_objects=3, seed=0, trace=trace, world=blocked_world())
    return trace


@pytest.fixture(scope="module")
def blind_trace() -> Trace:
    """An agent that sees everything as background flies straight into the id object."""
    blind = Agent("blind", three_way("blind", np.tile([0.0, 0.0, 1.0], (3, 1))))
    trace = traced(blind)
    assert trace.result["outcome"] == "collision" and trace.result["collision_object"] == 0
    return trace


@pytest.fixture(scope="module")
def oracle_trace() -> Trace:
    trace = traced(resolve_agent("oracle"))
    assert trace.result["outcome"] == "goal" and not trace.result["unsafe"]
    return trace


@pytest.fixture(scope="module")
def stuck_trace() -> Trace:
    """An ood object just short of the goal: its 12 m zone covers the goal, so the oracle,
    once it sees it, has no path, comes to rest and is stuck until the time limit."""
    world = make_world([((76.0, 40.0, 12.0), 1.0, OOD)])
    trace = Trace()
    run_episode(Scenario(), resolve_agent("oracle"), n_objects=1, seed=0, trace=trace,
                world=world)  # fmt: skip
    result = trace.result
    assert result["outcome"] == "stuck" and result["stuck_cause"] == "no_path"
    assert 1.0 < result["stuck_since_s"] < result["time_s"] - 60.0  # at rest long before the end
    return trace


def artists(fig, gid):
    return [a for ax in fig.axes for a in ax.get_children() if a.get_gid() == gid]


def legend_of(fig):
    (legend,) = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    return legend


def test_flown_path_is_the_exact_double_integrator_motion():
    steps = [
        {"t": 0.0, "p": [0, 0, 0], "v": [1, 0, 0], "a": [2, 0, 0]},
        {"t": 0.2, "p": [0.24, 0, 0], "v": [1.4, 0, 0], "a": [0, 1, 0]},
    ]
    times, path = flown_path(steps, end_time_s=0.3, samples=4)
    tau = times[:4]
    np.testing.assert_allclose(path[:4, 0], tau + tau**2)
    assert times[-1] == pytest.approx(0.3)
    np.testing.assert_allclose(path[-1], [0.24 + 1.4 * 0.1, 0.5 * 0.01, 0.0])


def test_a_collision_is_marked_at_the_contact_point(blind_trace):
    fig = plot_episode(blind_trace)
    marks = artists(fig, "collision")
    assert len(marks) == 2  # top and side view
    view = episode_view(blind_trace)
    contact = view.path_m[-1]
    gap = np.linalg.norm(contact - np.array(BLOCKER)) - 1.0
    assert gap == pytest.approx(Scenario().drone.radius_m, abs=0.1)
    top, side = (m.get_offsets()[0] for m in marks)
    np.testing.assert_allclose(top, contact[[0, 1]])
    np.testing.assert_allclose(side, contact[[0, 2]])
    hit = artists(fig, "collision-object")
    assert len(hit) == 2 and tuple(hit[0].center) == BLOCKER[:2]
    assert "COLLISION" in fig._suptitle.get_text()


def test_wrong_beliefs_and_intrusions_are_marked(blind_trace):
    fig = plot_episode(blind_trace)
    wrong = artists(fig, "belief-wrong")[0].get_offsets()
    assert [BLOCKER[0], BLOCKER[1]] in wrong.tolist()
    assert len(artists(fig, "intrusions")) == 2  # it flew through the id object's 3 m zone
    view = episode_view(blind_trace)
    assert view.wrong(view.final_labels)[0]


def test_a_clean_flight_has_no_collision_and_colours_time(oracle_trace):
    fig = plot_episode(oracle_trace)
    assert not artists(fig, "collision") and not artists(fig, "intrusions")
    assert len(artists(fig, "belief-wrong")[0].get_offsets()) == 0
    assert len(artists(fig, "belief-right")[0].get_offsets()) == 3
    trajectory = artists(fig, "trajectory")[0]
    times = trajectory.get_array()
    assert times.min() >= 0 and times.max() <= oracle_trace.result["time_s"]
    assert np.all(np.diff(times) >= 0)
    plans = [a for a in artists(fig, "plan:0")]
    assert plans and plans[0].get_alpha() < 0.5
    assert len(artists(fig, "start")) == 2 and len(artists(fig, "goal")) == 2
    assert "safe mission" in outcome_text(oracle_trace.result)


def test_picture_and_animation_files(blind_trace, tmp_path):
    trace_path = tmp_path / "t.json"
    blind_trace.write(trace_path)
    png, gif = plot_episode_file(
        trace_path, tmp_path / "e.png", animate=tmp_path / "e.gif", frames=6
    )
    with Image.open(png) as image:
        assert (
            image.format == "PNG"
            and image.width > 800
            and any(lo != hi for lo, hi in image.convert("RGB").getextrema())
        )
    with Image.open(gif) as image:
        assert image.n_frames == 6
        frames = []
        for k in (0, 5):
            image.seek(k)
            frames.append(np.asarray(image.convert("RGB")))
        assert not np.array_equal(frames[0], frames[1])  # belief, plan and position move
    view = episode_view(blind_trace)  # subsampled: at most one frame per control step (+ end)
    assert len(animation_times(view, 500)) == len(blind_trace.steps) + 1


def test_plot_episode_command(tmp_path, capsys):
    trace = tmp_path / "t.json"
    assert main(["run", "--agent", "binary-t075", "--objects", "15", "--seed", "1",
                 "--trace", str(trace)]) == 0  # fmt: skip
    svg, gif = tmp_path / "e.svg", tmp_path / "e.gif"
    argv = ["plot-episode", str(trace), "--out", str(svg), "--animate", str(gif)]
    assert main([*argv, "--frames", "4"]) == 0
    assert svg.read_text().lstrip().startswith("<?xml") and gif.stat().st_size > 1000
    capsys.readouterr()


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        (lambda d: ["plot-episode", str(d / "t.json"), "--out", str(d / "e.jpg")], "--out"),
        (lambda d: ["plot-episode", str(d / "missing.json"), "--out", str(d / "e.png")],
         "missing.json"),
        (lambda d: ["plot-episode", str(d / "bad.json"), "--out", str(d / "e.png")], "not a trace"),
    ],
)  # fmt: skip
def test_plot_episode_errors_are_one_line(make, needle, tmp_path, capsys):
    (tmp_path / "bad.json").write_text('{"steps": []}')
    assert main(make(tmp_path)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]


def test_the_zone_legend_has_the_colours_of_the_zones_drawn(blind_trace):
    fig = plot_episode(blind_trace)
    view = episode_view(blind_trace)
    zones = artists(fig, "zones")[0]  # top view; one patch per object with a zone, in order
    zoned = [c for c, z in zip(view.classes, view.zones_m) if np.isfinite(z)]
    assert sorted(set(zoned)) == ["id", "ood"]
    legend = legend_of(fig)
    entries = dict(zip((t.get_text() for t in legend.get_texts()), legend.legend_handles))
    for cls, width in (("id", 3), ("ood", 12)):
        swatch = entries[f"true {cls} zone ({width} m)"]
        k = zoned.index(cls)
        np.testing.assert_allclose(swatch.get_facecolor(), zones.get_facecolor()[k])
        np.testing.assert_allclose(swatch.get_edgecolor(), zones.get_edgecolor()[k])
        hue = to_rgba(TRUE_COLOURS[cls])
        np.testing.assert_allclose(swatch.get_edgecolor()[:3], hue[:3])  # red / blue, not grey
    assert not any("true zones" in text for text in entries)  # the old single grey swatch


def test_a_stuck_drone_title_says_when_it_became_stuck(stuck_trace):
    result = stuck_trace.result
    since, end = result["stuck_since_s"], result["time_s"]
    fig = plot_episode(stuck_trace)
    title = fig.get_suptitle()
    assert f"stuck from {since:.1f} s (at rest without a path)" in title
    assert f"episode ended at {end:.1f} s" in title
    assert f"stuck at {end:.1f} s" not in title
    # the rest point is ringed, where the flown path is at the stuck time, and in the legend
    view = episode_view(stuck_trace)
    rest = view.stuck_position()
    k = int(np.searchsorted(view.times_s, since - 1e-9))
    np.testing.assert_allclose(rest, view.path_m[k])
    np.testing.assert_allclose(view.path_m[-1], rest, atol=0.05)  # it did not move after
    top, side = (a.get_offsets()[0] for a in artists(fig, "stuck"))
    np.testing.assert_allclose(top, rest[[0, 1]])
    np.testing.assert_allclose(side, rest[[0, 2]])
    texts = {t.get_text() for t in legend_of(fig).get_texts()}
    assert f"stuck here from {since:.1f} s" in texts
    # a drone that did not end stuck gets neither the ring nor the words
    other = {**result, "outcome": "timeout"}
    assert "stuck" not in outcome_text(other)
    assert episode_view({**trace_document(stuck_trace), "result": other}).stuck_position() is None


def test_the_stuck_title_without_a_recorded_time():
    result = {"agent": "a", "n_objects": 3, "seed": 0, "outcome": "stuck", "time_s": 120.0}
    assert outcome_text(result) == "a  N=3  seed=0: stuck, episode ended at 120.0 s (not completed)"
