"""Pictures of one episode from its trace (``navsim run --trace``): a still and an animated GIF.

The still has a top view (x-y) and a side view (x-z) of the volume, both orthographic with
equal axes, so a sphere of radius r is a disc of radius r and its ground-truth zone a disc of
radius r + zone. It shows:

- objects filled by true class (id, ood, bg) at their size, true zones shaded around them;
- the label believed at the end for every object seen: a small dot where it was right, a cross
  and the label's name where it was wrong;
- the flown trajectory coloured by time, every plan made as a faint line;
- start, goal (with its radius), the points flown inside a true zone, the collision point and
  the object hit, and where a stuck drone came to rest;
- a legend whose swatches are the colours drawn (a zone swatch per class, in that zone's fill
  and outline);
- a title with the agent, N, seed and the outcome (for a stuck drone: since when it was stuck,
  and when the episode ended).

The trajectory between control steps is the exact double-integrator motion under the held
acceleration (``p + v t + a t^2 / 2``, which is what the RK4 physics integrates), so points
inside zones and the collision point are found between the recorded steps.

The animation (``animate_episode``) is the top view over time: objects filled by the label
believed at that moment, edged by their true class, with the plan being flown, the sensing
range and the path so far.
"""

from __future__ import annotations

import json
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection, PatchCollection
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Rectangle

from navsim.config import TRUE_CLASSES, Scenario

TRUE_COLOURS = {"id": "#3373d9", "ood": "#d94033", "bg": "#999999"}
"""Fill per true class: the hues of ``navsim.physics.CLASS_RGBA`` (id blue, ood red, bg grey)."""

LABEL_COLOURS = {
    "id": TRUE_COLOURS["id"],
    "ood": TRUE_COLOURS["ood"],
    "bg": TRUE_COLOURS["bg"],
    "object": "#8e44ad",
    "none": "#c8c8c8",
}
"""Fill per believed label in the animation; other label names get further colours."""

RIGHT_FOR = {
    "id": {"id"},
    "ood": {"ood"},
    "bg": {"bg"},
    "object": {"id", "ood"},
    "none": {"bg"},
}
"""The true classes each known label name is right for (a two-class 'object' is right for id
and ood objects, 'none' for background). Labels of other names are not judged."""

WRONG_COLOUR = "#e600e6"
INTRUSION_COLOUR = "#ff1a1a"
STUCK_COLOUR = "#e67e00"
"""Edge of the ring marking where a stuck drone came to rest."""
ZONE_FACE_ALPHA = 0.07
ZONE_EDGE_ALPHA = 0.35
"""Opacity of a true zone's fill and outline, both in its class's ``TRUE_COLOURS`` hue (the
legend's swatch of a zone is drawn with the same two colours)."""
SAMPLES_PER_STEP = 5
"""Points of the exact motion drawn per control step."""

_EXTRA_LABEL_COLOURS = ("#17becf", "#bcbd22", "#ff7f0e", "#2ca02c", "#8c564b")


@dataclass(frozen=True)
class EpisodeView:
    """A trace document unpacked into arrays (lengths in metres, times in seconds)."""

    centres_m: np.ndarray
    radii_m: np.ndarray
    classes: list[str]
    zones_m: np.ndarray
    label_names: list[str]
    step_times_s: np.ndarray
    step_labels: np.ndarray
    step_plans: np.ndarray
    plans: list[np.ndarray | None]
    times_s: np.ndarray
    path_m: np.ndarray
    start_m: np.ndarray
    goal_m: np.ndarray
    goal_radius_m: float
    size_m: np.ndarray
    result: dict

    @property
    def final_labels(self) -> np.ndarray:
        """The label index believed for every object at the last step (-1: never seen)."""
        if len(self.step_labels):
            return self.step_labels[-1]
        return np.full(len(self.radii_m), -1)

    def wrong(self, labels: np.ndarray) -> np.ndarray:
        """(N,) True where a seen object's label is wrong for its true class."""
        out = np.zeros(len(labels), dtype=bool)
        for i, label in enumerate(labels):
            if label < 0:
                continue
            right = RIGHT_FOR.get(self.label_names[label])
            out[i] = right is not None and self.classes[i] not in right
        return out

    def stuck_position(self) -> np.ndarray | None:
        """(3,) where a stuck drone came to rest (m): the flown path at ``stuck_since_s``.

        None for an episode that did not end stuck or whose record lacks the time.
        """
        since = self.result.get("stuck_since_s")
        if self.result.get("outcome") != "stuck" or not isinstance(since, int | float):
            return None
        k = min(int(np.searchsorted(self.times_s, since - 1e-9)), len(self.path_m) - 1)
        return self.path_m[k]

    def inside_zones(self) -> np.ndarray:
        """(k,) True where a point of ``path_m`` lies inside any true zone (surface < zone)."""
        if len(self.radii_m) == 0:
            return np.zeros(len(self.path_m), dtype=bool)
        zoned = np.isfinite(self.zones_m)
        d = np.linalg.norm(self.path_m[:, None, :] - self.centres_m[None, zoned, :], axis=2)
        surface = d - self.radii_m[zoned][None, :]
        return np.any(surface < self.zones_m[zoned][None, :], axis=1)


def trace_document(trace: object) -> dict:
    """A trace as its JSON document: a ``navsim.episode.Trace``, a dict, or a file path."""
    if isinstance(trace, dict):
        return trace
    if isinstance(trace, str | Path):
        return json.loads(Path(trace).read_text(encoding="utf-8"))
    return {
        "world": trace.world,
        "labels": list(trace.labels),
        "steps": trace.steps,
        "plans": trace.plans,
        "result": trace.result,
    }


def episode_view(trace: object, scenario: Scenario | None = None) -> EpisodeView:
    """Unpack a trace (see ``trace_document``) for drawing.

    Zones, the goal and the volume come from the trace's world where it records them
    (``zones_m``, ``goal_m``, ``goal_radius_m``, ``size_m``), else from ``scenario`` (default:
    the paper's).

    Raises:
        ValueError: for a document without steps.
    """
    doc = trace_document(trace)
    scenario = scenario or Scenario()
    world = doc.get("world", {})
    steps = doc.get("steps", [])
    if not steps:
        raise ValueError("the trace has no steps (was it written by navsim run --trace?)")
    centres = np.asarray(world.get("centres_m", []), dtype=float).reshape(-1, 3)
    radii = np.asarray(world.get("radii_m", []), dtype=float)
    classes = list(world.get("classes", []))
    if "zones_m" in world:
        zones = np.array([np.nan if z is None else z for z in world["zones_m"]], dtype=float)
    else:
        zones = np.array(
            [np.nan if (z := scenario.scoring.zone(c)) is None else z for c in classes], dtype=float
        )
    result = doc.get("result", {})
    times, path = flown_path(steps, end_time_s=result.get("time_s"), dt_s=scenario.drone.dt_s)
    plans = [
        None if plan.get("waypoints") is None else np.asarray(plan["waypoints"], dtype=float)
        for plan in doc.get("plans", [])
    ]
    return EpisodeView(
        centres_m=centres,
        radii_m=radii,
        classes=classes,
        zones_m=zones,
        label_names=list(doc.get("labels", [])),
        step_times_s=np.array([s["t"] for s in steps], dtype=float),
        step_labels=np.array([s["labels"] for s in steps], dtype=int).reshape(len(steps), -1),
        step_plans=np.array([s.get("plan", -1) for s in steps], dtype=int),
        plans=plans,
        times_s=times,
        path_m=path,
        start_m=np.asarray(world.get("start_m", steps[0]["p"]), dtype=float),
        goal_m=np.asarray(world.get("goal_m", scenario.world.goal_m), dtype=float),
        goal_radius_m=float(world.get("goal_radius_m", scenario.world.goal_radius_m)),
        size_m=np.asarray(world.get("size_m", scenario.world.size_m), dtype=float),
        result=result,
    )


def flown_path(
    steps: Sequence[dict],
    *,
    end_time_s: float | None = None,
    dt_s: float = 0.2,
    samples: int = SAMPLES_PER_STEP,
) -> tuple[np.ndarray, np.ndarray]:
    """The exact flown motion: ``p + v t + a t^2 / 2`` within every recorded control step.

    Args:
        steps: trace steps with ``t`` (s), ``p`` (m), ``v`` (m/s) and ``a`` (m/s^2).
        end_time_s: the episode's end (the record's ``time_s``): the last step is flown up to
            it (the goal or contact sub-step) but no longer than one step; default one step.
        dt_s: the control step, used where the trace has a single step.
        samples: points per control step.

    Returns:
        (times s, (k, 3) positions m), starting at the first step and ending at the episode end
        (a drone at rest stays where it is until the time limit).
    """
    t = np.array([s["t"] for s in steps], dtype=float)
    p = np.array([s["p"] for s in steps], dtype=float).reshape(-1, 3)
    v = np.array([s["v"] for s in steps], dtype=float).reshape(-1, 3)
    a = np.array([s["a"] for s in steps], dtype=float).reshape(-1, 3)
    dt = np.diff(t) if len(t) > 1 else np.array([], dtype=float)
    step = float(np.median(dt)) if len(dt) else dt_s
    last = step if end_time_s is None else min(max(end_time_s - t[-1], 0.0), step)
    durations = np.append(dt, last)
    fractions = np.arange(samples) / samples
    tau = durations[:, None] * fractions[None, :]
    points = (
        p[:, None, :] + v[:, None, :] * tau[..., None] + 0.5 * a[:, None, :] * tau[..., None] ** 2
    )
    times = (t[:, None] + tau).ravel()
    end = p[-1] + v[-1] * last + 0.5 * a[-1] * last**2
    times = np.append(times, t[-1] + last)
    points = np.vstack([points.reshape(-1, 3), end])
    if end_time_s is not None and end_time_s > times[-1] + 1e-9:
        times = np.append(times, end_time_s)
        points = np.vstack([points, end])
    return times, points


STUCK_HOW = {"no_path": "at rest without a path", "no_progress": "no progress"}
"""How a stuck episode's ``stuck_cause`` reads in the title."""


def zone_colours(true_class: str) -> tuple[tuple, tuple]:
    """(fill, outline) RGBA of a true zone around an object of ``true_class``."""
    hue = TRUE_COLOURS.get(true_class, "#666666")
    return to_rgba(hue, ZONE_FACE_ALPHA), to_rgba(hue, ZONE_EDGE_ALPHA)


def outcome_text(result: dict) -> str:
    """One line: agent, N, seed, how the episode ended and its safety verdict.

    A stuck drone's line says when it became stuck (the record's ``stuck_since_s``, s) and
    why, then when the episode ended (``time_s``, the time limit for a drone at rest):
    ``"stuck from 57.8 s (at rest without a path), episode ended at 120.0 s"``.
    """
    if not result:
        return "episode"
    agent, n, seed = (result.get(k, "?") for k in ("agent", "n_objects", "seed"))
    head = f"{agent}  N={n}  seed={seed}"
    outcome = result.get("outcome", "?")
    time_s = result.get("time_s")
    when = f" at {time_s:.1f} s" if isinstance(time_s, int | float) else ""
    since = result.get("stuck_since_s")
    if outcome == "stuck":
        how = STUCK_HOW.get(result.get("stuck_cause"), result.get("stuck_cause"))
        what = "stuck"
        if isinstance(since, int | float):
            what += f" from {since:.1f} s"
        if how:
            what += f" ({how})"
        if when:
            when = f", episode ended{when}"
    elif outcome == "collision":
        cls, index = result.get("collision_class") or "an", result.get("collision_object")
        what = f"COLLISION with {cls} object {index}"
    elif outcome == "goal":
        what = "goal reached"
    else:
        what = outcome
    if result.get("safe_mission"):
        verdict = "safe mission"
    elif result.get("intruded"):
        verdict = (
            f"unsafe: inside true zones {result.get('time_in_zones_s', 0.0):.1f} s, "
            f"deepest {result.get('max_intrusion_m', 0.0):.2f} m"
        )
    elif outcome == "collision":
        verdict = "unsafe"
    else:
        verdict = "not completed"
    return f"{head}: {what}{when} ({verdict})"


def _draw_view(
    ax: Axes, view: EpisodeView, axes: tuple[int, int], *, colourbar_source: list
) -> None:
    i, j = axes
    centres = view.centres_m[:, [i, j]]
    zones, fills = [], []
    for c, r, z in zip(centres, view.radii_m, view.zones_m):
        if np.isfinite(z):
            zones.append(Circle(c, r + z))
        fills.append(Circle(c, r))
    zoned_classes = [c for c, z in zip(view.classes, view.zones_m) if np.isfinite(z)]
    ax.add_collection(
        PatchCollection(
            zones,
            facecolors=[zone_colours(c)[0] for c in zoned_classes],
            edgecolors=[zone_colours(c)[1] for c in zoned_classes],
            linewidths=0.5,
            zorder=1,
            gid="zones",
        )
    )
    ax.add_collection(
        PatchCollection(
            fills,
            facecolors=[TRUE_COLOURS.get(c, "#666666") for c in view.classes],
            edgecolors="black",
            linewidths=0.3,
            alpha=0.9,
            zorder=2,
            gid="objects",
        )
    )
    for k, plan in enumerate(view.plans):
        if plan is not None and len(plan) > 1:
            ax.plot(
                plan[:, i],
                plan[:, j],
                color="0.25",
                linewidth=0.7,
                alpha=0.3,
                zorder=3,
                gid=f"plan:{k}",
            )
    labels = view.final_labels
    wrong = view.wrong(labels)
    seen = labels >= 0
    right = seen & ~wrong
    ax.scatter(
        centres[right, 0], centres[right, 1], s=6, color="black", zorder=5, gid="belief-right"
    )
    ax.scatter(
        centres[wrong, 0],
        centres[wrong, 1],
        s=42,
        marker="x",
        color=WRONG_COLOUR,
        linewidths=1.6,
        zorder=6,
        gid="belief-wrong",
    )
    for k in np.flatnonzero(wrong):
        ax.annotate(
            view.label_names[labels[k]],
            centres[k],
            xytext=(3, 3),
            textcoords="offset points",
            fontsize=6,
            color=WRONG_COLOUR,
            zorder=6,
        )
    points = view.path_m[:, [i, j]]
    segments = np.stack([points[:-1], points[1:]], axis=1)
    line = LineCollection(segments, cmap="viridis", linewidths=2.0, zorder=7, gid="trajectory")
    line.set_array(0.5 * (view.times_s[:-1] + view.times_s[1:]))
    if view.times_s[-1] > 0:
        line.set_clim(0.0, view.times_s[-1])
    ax.add_collection(line)
    colourbar_source.append(line)
    inside = view.inside_zones()
    if inside.any():
        ax.scatter(
            points[inside, 0],
            points[inside, 1],
            s=9,
            color=INTRUSION_COLOUR,
            zorder=8,
            gid="intrusions",
        )
    ax.add_patch(
        Circle(
            view.goal_m[[i, j]],
            view.goal_radius_m,
            facecolor="none",
            edgecolor="#d4a017",
            linewidth=1.0,
            linestyle=":",
            zorder=4,
        )
    )
    ax.scatter(
        *view.goal_m[[i, j]],
        s=150,
        marker="*",
        color="#f2c200",
        edgecolors="black",
        linewidths=0.6,
        zorder=9,
        gid="goal",
    )
    ax.scatter(
        *view.start_m[[i, j]],
        s=70,
        marker="^",
        color="#2a9d2a",
        edgecolors="black",
        linewidths=0.6,
        zorder=9,
        gid="start",
    )
    rest = view.stuck_position()
    if rest is not None:
        ax.scatter(
            *rest[[i, j]],
            s=160,
            marker="o",
            facecolors="none",
            edgecolors=STUCK_COLOUR,
            linewidths=2.0,
            zorder=10,
            gid="stuck",
        )
    hit = view.result.get("collision_object")
    if view.result.get("outcome") == "collision":
        if hit is not None and 0 <= hit < len(view.radii_m):
            ax.add_patch(
                Circle(
                    centres[hit],
                    view.radii_m[hit],
                    facecolor="none",
                    edgecolor=INTRUSION_COLOUR,
                    linewidth=2.2,
                    zorder=9,
                    gid="collision-object",
                )
            )
        ax.scatter(
            *points[-1],
            s=110,
            marker="X",
            color=INTRUSION_COLOUR,
            edgecolors="black",
            linewidths=0.8,
            zorder=10,
            gid="collision",
        )
    size = view.size_m
    ax.add_patch(Rectangle((0, 0), size[i], size[j], fill=False, edgecolor="0.5", linewidth=0.8))
    ax.set_xlim(-1, size[i] + 1)
    ax.set_ylim(-1, size[j] + 1)
    ax.set_aspect("equal")
    ax.set_xlabel(f"{'xyz'[i]} (m)")
    ax.set_ylabel(f"{'xyz'[j]} (m)")


def _zone_handles(view: EpisodeView) -> list[Patch]:
    """A legend swatch per class that has true zones, in the zones' drawn colours and widths."""
    handles = []
    for c in TRUE_CLASSES:
        widths = sorted(
            {float(z) for k, z in zip(view.classes, view.zones_m) if k == c and np.isfinite(z)}
        )
        if not widths:
            continue
        face, edge = zone_colours(c)
        text = ", ".join(f"{w:g}" for w in widths)
        handles.append(
            Patch(
                facecolor=face,
                edgecolor=edge,
                linewidth=0.8,
                label=f"true {c} zone ({text} m)",
                gid=f"zone-legend:{c}",
            )
        )
    return handles


def _legend_handles(view: EpisodeView) -> list:
    handles = [
        Patch(facecolor=TRUE_COLOURS[c], edgecolor="black", linewidth=0.3, label=f"{c} object")
        for c in TRUE_CLASSES
    ]
    handles += _zone_handles(view)
    handles += [
        Line2D(
            [],
            [],
            color="black",
            marker="o",
            markersize=2.5,
            linestyle="none",
            label="final belief right",
        ),
        Line2D(
            [],
            [],
            color=WRONG_COLOUR,
            marker="x",
            markersize=6,
            markeredgewidth=1.6,
            linestyle="none",
            label="final belief wrong (label)",
        ),
        Line2D([], [], color="0.25", alpha=0.4, linewidth=0.8, label=f"plans ({len(view.plans)})"),
        Line2D(
            [],
            [],
            color="#2a9d2a",
            marker="^",
            markersize=7,
            linestyle="none",
            markeredgecolor="black",
            label="start",
        ),
        Line2D(
            [],
            [],
            color="#f2c200",
            marker="*",
            markersize=10,
            linestyle="none",
            markeredgecolor="black",
            label="goal",
        ),
        Line2D(
            [],
            [],
            color=INTRUSION_COLOUR,
            marker="o",
            markersize=3,
            linestyle="none",
            label="inside a true zone",
        ),
    ]
    since = view.result.get("stuck_since_s")
    if view.stuck_position() is not None:
        handles.append(
            Line2D(
                [],
                [],
                marker="o",
                markersize=9,
                markerfacecolor="none",
                markeredgecolor=STUCK_COLOUR,
                markeredgewidth=2.0,
                linestyle="none",
                label=f"stuck here from {since:.1f} s",
            )
        )
    if view.result.get("outcome") == "collision":
        handles.append(
            Line2D(
                [],
                [],
                color=INTRUSION_COLOUR,
                marker="X",
                markersize=9,
                linestyle="none",
                markeredgecolor="black",
                label="collision",
            )
        )
    return handles


def plot_episode(trace: object, *, scenario: Scenario | None = None) -> Figure:
    """Top view (x-y) and side view (x-z) of one episode.

    Args:
        trace: a ``navsim.episode.Trace``, its JSON document or the path of one.
        scenario: where zones, goal and volume come from when the trace does not record them
            (default: the paper's).

    Returns:
        A Figure with the two views (Axes titled "top view" and "side view") and a time
        colour bar. Artists carry gids: "objects", "zones", "trajectory", "plan:K",
        "belief-right", "belief-wrong", "intrusions", "start", "goal", on a collision
        "collision" (the contact point) and "collision-object", and where the drone ended
        stuck "stuck" (where it came to rest). The legend's zone swatches carry
        "zone-legend:CLASS" and the zones' own fill and outline colours.
    """
    view = episode_view(trace, scenario)
    size = view.size_m
    fig = Figure(figsize=(10.5, 9.0), layout="constrained")
    spans = [size[1] + 2.0, size[2] + 2.0]
    grid = fig.add_gridspec(2, 2, height_ratios=spans, width_ratios=[1.0, 0.3])
    top = fig.add_subplot(grid[0, 0])
    side = fig.add_subplot(grid[1, 0], sharex=top)
    lines: list = []
    _draw_view(top, view, (0, 1), colourbar_source=lines)
    _draw_view(side, view, (0, 2), colourbar_source=lines)
    top.set_title("top view", fontsize=9, loc="left")
    side.set_title("side view", fontsize=9, loc="left")
    top.tick_params(labelbottom=False)
    top.set_xlabel("")
    legend_ax = fig.add_subplot(grid[0, 1])
    legend_ax.axis("off")
    legend_ax.legend(handles=_legend_handles(view), loc="center left", fontsize=8, frameon=False)
    colour_ax = fig.add_subplot(grid[1, 1])
    colour_ax.set_box_aspect(0.12)
    fig.colorbar(lines[0], cax=colour_ax, orientation="horizontal", label="time (s)")
    fig.suptitle(outcome_text(view.result), fontsize=10)
    return fig


def label_colours(label_names: Sequence[str]) -> dict[str, str]:
    """A fill colour per label name: the true-class hues for id/ood/bg, purple for 'object'."""
    extra = iter(_EXTRA_LABEL_COLOURS * (1 + len(label_names) // len(_EXTRA_LABEL_COLOURS)))
    return {name: LABEL_COLOURS.get(name) or next(extra) for name in label_names}


def animation_times(view: EpisodeView, frames: int) -> np.ndarray:
    """``frames`` times evenly spread over the episode (at most one per control step + 1)."""
    frames = max(1, min(int(frames), len(view.step_times_s) + 1))
    return np.linspace(0.0, float(view.times_s[-1]), frames)


def animate_episode(
    trace: object,
    out_path: str | Path,
    *,
    frames: int = 40,
    fps: float = 6.0,
    scenario: Scenario | None = None,
    dpi: int = 72,
) -> Path:
    """Write an animated GIF of the top view: belief, plan and position over time.

    Objects are filled by the label believed at each moment (white: not seen yet) and edged by
    their true class, so a wrong belief shows as a fill that differs from its edge.

    Args:
        trace: a ``navsim.episode.Trace``, its JSON document or the path of one.
        out_path: the .gif file.
        frames: number of frames, evenly spaced in time (subsampled from the control steps).
        fps: frames per second of the GIF; the last frame is held for one second more.
        scenario: zones, goal, volume and sensing range where the trace lacks them.
        dpi: resolution (72 dpi gives about 400 x 430 pixels).

    Returns:
        The path written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image

    scenario = scenario or Scenario()
    view = episode_view(trace, scenario)
    colours = label_colours(view.label_names)
    size = view.size_m
    fig = Figure(figsize=(5.6, 6.0), dpi=dpi, layout="constrained")
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    xy = view.centres_m[:, :2]
    zoned = np.isfinite(view.zones_m)
    ax.add_collection(
        PatchCollection(
            [
                Circle(c, r + z)
                for c, r, z in zip(xy[zoned], view.radii_m[zoned], view.zones_m[zoned])
            ],
            facecolors=[TRUE_COLOURS[c] for c, z in zip(view.classes, zoned) if z],
            edgecolors="none",
            alpha=0.08,
        )
    )
    objects = PatchCollection(
        [Circle(c, max(r, 0.9)) for c, r in zip(xy, view.radii_m)],
        edgecolors=[TRUE_COLOURS.get(c, "#666666") for c in view.classes],
        linewidths=1.6,
        zorder=3,
    )
    ax.add_collection(objects)
    (plan_line,) = ax.plot([], [], color="black", linestyle="--", linewidth=1.0, zorder=4)
    (path_line,) = ax.plot([], [], color="#1a6fa3", linewidth=1.8, zorder=5)
    (drone,) = ax.plot(
        [], [], marker="o", color="#f2c200", markeredgecolor="black", markersize=7, zorder=6
    )
    sensing = Circle(
        (0, 0),
        scenario.perception.range_m,
        fill=False,
        edgecolor="#1a6fa3",
        linestyle=":",
        linewidth=0.8,
        zorder=2,
    )
    ax.add_patch(sensing)
    ax.scatter(*view.goal_m[:2], s=120, marker="*", color="#f2c200", edgecolors="black", zorder=6)
    ax.scatter(*view.start_m[:2], s=50, marker="^", color="#2a9d2a", edgecolors="black", zorder=6)
    ax.set_xlim(0, size[0])
    ax.set_ylim(0, size[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    handles = [
        Patch(facecolor=colours[n], edgecolor="0.3", label=f"believed {n}")
        for n in view.label_names
    ]
    handles.append(Patch(facecolor="white", edgecolor="0.3", label="not seen"))
    ax.legend(handles=handles, loc="lower left", fontsize=7, ncols=3, framealpha=0.85)
    title = ax.set_title("", fontsize=8)
    fig.suptitle(textwrap.fill(outcome_text(view.result), 72), fontsize=8)

    images = []
    for t in animation_times(view, frames):
        k = max(int(np.searchsorted(view.step_times_s, t, side="right")) - 1, 0)
        labels = view.step_labels[k]
        objects.set_facecolor([colours[view.label_names[x]] if x >= 0 else "white" for x in labels])
        plan_index = view.step_plans[k]
        plan = view.plans[plan_index] if 0 <= plan_index < len(view.plans) else None
        if plan is not None:
            plan_line.set_data(plan[:, 0], plan[:, 1])
        else:
            plan_line.set_data([], [])
        upto = view.times_s <= t + 1e-9
        path_line.set_data(view.path_m[upto, 0], view.path_m[upto, 1])
        here = view.path_m[np.flatnonzero(upto)[-1]]
        drone.set_data([here[0]], [here[1]])
        sensing.center = (here[0], here[1])
        seen = labels >= 0
        wrong = int(view.wrong(labels).sum())
        status = "hovering, no path" if plan is None and k > 0 else f"plan {plan_index + 1}"
        title.set_text(
            f"t = {t:5.1f} s   seen {int(seen.sum())}/{len(labels)}, "
            f"{wrong} believed wrong   {status}"
        )
        canvas.draw()
        images.append(Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy()))
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    frame_ms = max(20, int(round(1000.0 / fps)))
    durations = [frame_ms] * len(images)
    durations[-1] += 1000
    # one palette for every frame and no dithering: unchanged pixels stay identical between
    # frames, so the GIF stores little more than what moved
    reference = images[-1].quantize(colors=128, method=Image.Quantize.FASTOCTREE)
    palette = [im.quantize(palette=reference, dither=Image.Dither.NONE) for im in images]
    palette[0].save(
        out_path,
        save_all=True,
        append_images=palette[1:],
        duration=durations,
        loop=0,
        optimize=True,
        disposal=1,
    )
    return out_path


FORMATS = (".png", ".svg", ".pdf")
"""File types of the still picture (by suffix)."""


def save_episode_picture(
    trace: object, out_path: str | Path, *, scenario: Scenario | None = None
) -> Path:
    """Draw ``plot_episode`` and write it to ``out_path`` (.png at 150 dpi, .svg or .pdf).

    Raises:
        ValueError: for another suffix.
    """
    import matplotlib

    out_path = Path(out_path)
    if out_path.suffix.lower() not in FORMATS:
        raise ValueError(f"{out_path}: the picture must end in {', '.join(FORMATS)}")
    fig = plot_episode(trace, scenario=scenario)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    with matplotlib.rc_context({"svg.hashsalt": "navsim"}):
        fig.savefig(
            out_path, dpi=150, metadata={"Date": None} if out_path.suffix == ".svg" else None
        )
    return out_path


def plot_episode_file(
    trace_path: str | Path,
    out_path: str | Path,
    *,
    animate: str | Path | None = None,
    frames: int = 40,
    scenario: Scenario | None = None,
) -> list[Path]:
    """Read a trace JSON file and write its picture (and, with ``animate``, its GIF).

    Args:
        trace_path: a file written by ``navsim run --trace`` (or a ``Trace`` object).
        out_path: the picture, .png, .svg or .pdf.
        animate: an optional .gif path for the animation.
        frames: frames of the animation.
        scenario: zones, goal and volume where the trace does not record them.

    Returns:
        The files written.
    """
    doc = trace_document(trace_path)
    written = [save_episode_picture(doc, out_path, scenario=scenario)]
    if animate is not None:
        written.append(animate_episode(doc, animate, frames=frames, scenario=scenario))
    return written
