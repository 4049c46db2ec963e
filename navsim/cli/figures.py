"""``navsim plot``, ``plot-episode``, ``render`` and ``view``: the pictures of a study.

Registered on the top-level parser by ``add_parsers``; every user error is one line, exit 2
(``navsim.cli.UsageError``). Heavy imports (matplotlib, mujoco) happen inside the handlers, and
``render`` chooses the OpenGL backend before mujoco is imported.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from navsim.cli.argtypes import (
    UsageError,
    add_allow_large,
    check_output,
    check_work,
    non_negative_int,
    positive_int,
)
from navsim.cli.outputs import check_output_file, check_output_folder

if TYPE_CHECKING:
    from navsim.agents import Agent


def add_parsers(subparsers) -> None:
    """Register ``plot``, ``plot-episode``, ``render`` and ``view`` on the top-level subparsers."""
    plot = subparsers.add_parser(
        "plot",
        help="draw the sweep figures of a results folder (PNG + SVG) and its report.html",
        description=(
            "Draw the safety/efficiency plane (unsafe rate against completion rate per agent "
            "and N over --objects-range), the safe-mission rate against N (oracle dashed as "
            "the upper bound) and completion, unsafe rate and median time against N, from "
            "OUT's results store; write each as PNG and SVG into OUT/figures and the one-file "
            "report OUT/report.html, or both into --out-dir (which a subset chosen with "
            "--agents or --objects-range needs: the sweep's own figures and report stay, and "
            "a --out-dir of OUT or OUT/figures is refused for a subset unless --force)."
        ),
    )
    plot.add_argument("out", metavar="OUT", help="a results folder written by navsim sweep")
    plot.add_argument("--agents", help="comma-separated agents to show (default: all)")
    plot.add_argument(
        "--objects-range",
        default="30:90",
        metavar="LO:HI",
        help="N range of the safety/efficiency plane, inclusive (default: 30:90, the paper's)",
    )
    plot.add_argument(
        "--out-dir",
        metavar="DIR",
        help="where the figures and their report.html go (default: OUT/figures and "
        "OUT/report.html; required with --agents or another --objects-range)",
    )
    plot.add_argument("--no-html", action="store_true", help="do not write report.html")
    plot.add_argument(
        "--force",
        action="store_true",
        help="let a subset's figures and report replace the sweep's own (a --out-dir of OUT "
        "or OUT/figures)",
    )
    plot.set_defaults(handler=_plot)

    episode = subparsers.add_parser(
        "plot-episode",
        help="draw one episode from its trace: top and side views (and an animated GIF)",
        description=(
            "Draw an episode written by `navsim run --trace FILE`: top (x-y) and side (x-z) "
            "views with objects by true class and true zones, the final beliefs (wrong ones "
            "marked), the trajectory coloured by time, every plan, start, goal, zone intrusions "
            "and the collision point."
        ),
    )
    episode.add_argument("trace", metavar="TRACE", help="a trace JSON file (navsim run --trace)")
    episode.add_argument(
        "--out", required=True, metavar="FILE", help="the picture (.png/.svg/.pdf)"
    )
    episode.add_argument(
        "--animate", metavar="FILE.gif", help="also write the belief and the plan over time"
    )
    episode.add_argument(
        "--frames", type=positive_int, default=40, help="frames of the GIF (default: 40)"
    )
    episode.set_defaults(handler=_plot_episode)

    render = subparsers.add_parser(
        "render",
        help="render one episode in MuJoCo offscreen with a chase camera (.mp4, .gif, .png)",
        description=(
            "Fly one episode (as navsim run) and render it in MuJoCo's offscreen renderer "
            "with a chase camera: objects by true class (id blue, ood red, bg translucent "
            "grey), the goal green, the flown path yellow. MUJOCO_GL picks the OpenGL backend "
            "(default: egl with an NVIDIA GPU, else osmesa, which needs libosmesa6)."
        ),
    )
    _episode_arguments(render)
    render.add_argument(
        "--out", required=True, metavar="FILE", help="FILE.mp4, FILE.gif or FILE.png"
    )
    render.add_argument(
        "--frames",
        type=positive_int,
        help="frames over the episode (default: 150, or 1 for .png: the last moment)",
    )
    render.add_argument("--width", type=positive_int, default=640, help="pixels (default: 640)")
    render.add_argument("--height", type=positive_int, default=480, help="pixels (default: 480)")
    render.add_argument(
        "--fps", type=float, default=25.0, help="frames per second of a video (default: 25)"
    )
    render.set_defaults(handler=_render)

    view = subparsers.add_parser(
        "view",
        help="replay one episode in MuJoCo's interactive viewer (needs a display)",
        description="Fly one episode (as navsim run) and replay it in a loop in MuJoCo's viewer.",
    )
    _episode_arguments(view)
    view.add_argument(
        "--speed", type=float, default=2.0, help="simulated seconds per second (default: 2)"
    )
    view.set_defaults(handler=_view)


def _episode_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--agent", default="oracle", help="agent / perception model (default: oracle)"
    )
    parser.add_argument(
        "--objects", type=non_negative_int, default=60, help="number of objects N (default: 60)"
    )
    parser.add_argument("--seed", type=non_negative_int, default=0, help="episode seed, >= 0")
    add_allow_large(parser)


def _plot(args: argparse.Namespace) -> int:
    from navsim.figures.sweep import PLANE_RANGE, parse_objects_range, write_sweep_figures
    from navsim.study.results import read_sweep
    from navsim.study.store import StoreMismatch, check_results_folder

    try:
        check_results_folder(args.out)
    except StoreMismatch as exc:
        raise UsageError(f"navsim plot: {exc}") from None
    try:
        objects_range = parse_objects_range(args.objects_range)
    except ValueError as exc:
        raise UsageError(f"navsim plot: --objects-range: {exc}") from None
    agents = None if args.agents is None else args.agents.split(",")
    if agents is not None and (not all(agents) or len(set(agents)) != len(agents)):
        raise UsageError(
            f"navsim plot: --agents: expected one or more distinct names, got {agents!r}"
        )
    data = read_sweep(args.out)
    stored = list(data.summary.get("agent", []))
    unknown = [a for a in agents or () if a not in stored]
    if unknown:
        raise UsageError(
            f"navsim plot: --agents: {', '.join(unknown)} not in {args.out} "
            f"(its agents: {', '.join(dict.fromkeys(stored)) or 'none yet'})"
        )
    if (agents is not None or objects_range != PLANE_RANGE) and args.out_dir is None:
        raise UsageError(
            "navsim plot: --agents or --objects-range draws a subset: give --out-dir DIR for "
            f"its figures and report ({args.out}/figures and {args.out}/report.html stay the "
            "whole sweep's)"
        )
    subset = agents is not None or objects_range != PLANE_RANGE
    if subset and args.out_dir is not None and not args.force:
        own = {Path(args.out).resolve(), (Path(args.out) / "figures").resolve()}
        if Path(args.out_dir).resolve() in own:
            raise UsageError(
                f"navsim plot: --out-dir {args.out_dir}: a subset would replace the sweep's own "
                f"figures or report in {args.out}; give another folder, or --force"
            )
    if args.out_dir is not None:
        check_output(check_output_folder, "navsim plot: --out-dir", args.out_dir)
    written = write_sweep_figures(
        args.out, agents=agents, objects_range=objects_range, out_dir=args.out_dir, data=data
    )
    if not args.no_html:
        from navsim.figures.html import write_html_report

        written.append(
            write_html_report(
                args.out,
                agents=agents,
                objects_range=objects_range,
                folder=args.out_dir,
                data=data,
            )  # fmt: skip
        )
    for path in written:
        print(path)
    return 0


def _plot_episode(args: argparse.Namespace) -> int:
    from navsim.figures.episode import (
        FORMATS,
        animate_episode,
        save_episode_picture,
        trace_document,
    )

    check_output(check_output_file, "navsim plot-episode: --out", args.out, FORMATS)
    if args.animate:
        check_output(check_output_file, "navsim plot-episode: --animate", args.animate, (".gif",))
    not_a_trace = f"navsim plot-episode: {args.trace}: not a trace written by navsim run --trace"
    try:
        doc = trace_document(args.trace)
    except OSError as exc:
        raise UsageError(f"navsim plot-episode: {args.trace}: {exc.strerror or exc}") from None
    except ValueError as exc:  # also json.JSONDecodeError and UnicodeDecodeError
        raise UsageError(f"{not_a_trace} ({type(exc).__name__}: {exc})") from None
    problem = trace_problem(doc)
    if problem is not None:
        raise UsageError(f"{not_a_trace}: {problem}; expected {TRACE_SHAPE}")
    try:
        written = [save_episode_picture(doc, args.out)]
        if args.animate:
            written.append(animate_episode(doc, args.animate, frames=args.frames))
    except (ValueError, KeyError, TypeError, IndexError, AttributeError) as exc:
        raise UsageError(f"{not_a_trace} ({type(exc).__name__}: {exc})") from None
    for path in written:
        print(path)
    return 0


TRACE_SHAPE = 'a JSON object with a non-empty "steps" list of objects holding t, p, v, a, labels'
"""What ``plot-episode`` needs of a trace, as its refusal says it (``navsim.episode.Trace``)."""

_STEP_FIELDS = ("t", "p", "v", "a", "labels")


def trace_problem(doc: object) -> str | None:
    """Why a JSON document cannot be drawn as a trace, in a few words; None if it can.

    Checks the shape ``navsim.figures.episode.episode_view`` reads (containers and the step
    fields), so that a JSON file of another kind is refused in one line before any drawing.
    """
    kinds = {dict: "an object", list: "a list", str: "a string", bool: "a boolean"}

    def kind(value: object) -> str:
        return kinds.get(type(value), "a number" if isinstance(value, int | float) else "null")

    if not isinstance(doc, dict):
        return f"the document is {kind(doc)}"
    steps = doc.get("steps")
    if not isinstance(steps, list) or not steps:
        return 'no "steps"' if steps is None else f'"steps" is {kind(steps)} without steps'
    for i, step in enumerate(steps):
        if not isinstance(step, dict):
            return f"step {i} is {kind(step)}"
        missing = [f for f in _STEP_FIELDS if f not in step]
        if missing:
            return f"step {i} has no {', '.join(missing)}"
    for key, container in (("world", dict), ("result", dict), ("labels", list), ("plans", list)):
        if key in doc and not isinstance(doc[key], container):
            return f'"{key}" is {kind(doc[key])}'
    if not all(isinstance(plan, dict) for plan in doc.get("plans", [])):
        return '"plans" holds something other than objects'
    return None


def _resolve(command: str, name: str) -> Agent:
    """The agent of ``--agent``, checked against the default scenario these commands fly."""
    from navsim.agents import resolve_agent
    from navsim.config import Scenario
    from navsim.perception.model import range_coverage_problem

    try:
        agent = resolve_agent(name)
    except ValueError as exc:
        raise UsageError(f"navsim {command}: --agent: {str(exc).splitlines()[0]}") from None
    problem = range_coverage_problem(agent.model, Scenario().perception.range_m)
    if problem is not None:
        raise UsageError(f"navsim {command}: --agent: {problem}")
    return agent


def _render(args: argparse.Namespace) -> int:
    from navsim.figures.render import (
        VIDEO_SUFFIXES,
        RenderUnavailable,
        configure_gl,
        render_episode,
    )

    check_output(check_output_file, "navsim render: --out", args.out, VIDEO_SUFFIXES)
    if args.width < 16 or args.height < 16:
        raise UsageError("navsim render: --width and --height must be at least 16 pixels")
    if not args.fps > 0:
        raise UsageError(f"navsim render: --fps must be positive, got {args.fps}")
    from navsim.config import Scenario

    scenario = Scenario()
    check_work("render", scenario, [args.objects], workers=1, allow=args.allow_large)
    try:
        configure_gl()
    except RenderUnavailable as exc:
        raise UsageError(f"navsim render: {exc}") from None
    agent = _resolve("render", args.agent)
    from tqdm import tqdm

    from navsim.kernels import announce

    announce()
    print(f"navsim render: flying {args.agent} N={args.objects} seed={args.seed}", file=sys.stderr)
    bar = tqdm(desc="frames", unit="frame", file=sys.stderr, leave=False, dynamic_ncols=True)

    def drawn(done: int, total: int) -> None:
        bar.total = total
        bar.update(done - bar.n)

    try:
        with bar:
            result = render_episode(
                scenario, agent, n_objects=args.objects, seed=args.seed, out=args.out,
                frames=args.frames, width=args.width, height=args.height, fps=args.fps,
                on_frame=drawn,
            )  # fmt: skip
    except RenderUnavailable as exc:
        raise UsageError(f"navsim render: {exc}") from None
    record = result.record
    print(
        f"{result.path}: {result.frames} frames {result.width}x{result.height} "
        f"(MUJOCO_GL={result.backend}); {record['agent']} N={record['n_objects']} "
        f"seed={record['seed']}: {record['outcome']} after {record['time_s']:.1f} s",
        file=sys.stderr,
    )
    return 0


def _view(args: argparse.Namespace) -> int:
    from navsim.config import Scenario
    from navsim.figures.render import RenderUnavailable, has_display, view_episode

    scenario = Scenario()
    check_work("view", scenario, [args.objects], workers=1, allow=args.allow_large)
    if not has_display():
        raise UsageError(
            "navsim view: no display here (DISPLAY and WAYLAND_DISPLAY are unset): the viewer "
            "needs a desktop; use navsim render --out FILE.mp4 instead"
        )
    if not args.speed > 0:
        raise UsageError(f"navsim view: --speed must be positive, got {args.speed}")
    agent = _resolve("view", args.agent)
    try:
        view_episode(scenario, agent, n_objects=args.objects, seed=args.seed, speed=args.speed)
    except RenderUnavailable as exc:
        raise UsageError(f"navsim view: {exc}") from None
    return 0
