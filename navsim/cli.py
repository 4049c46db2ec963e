"""The ``navsim`` command: thin parsing around the library; every error is one line, exit 2."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

from navsim.argtypes import int_list, non_negative_int, positive_int

if TYPE_CHECKING:
    from navsim.plots import SweepData

EXIT_USAGE = 2


class UsageError(Exception):
    """Bad input from the user: printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and raise instead of exiting."""

    def error(self, message: str) -> None:  # noqa: D102
        raise UsageError(f"{self.prog}: {message}")


def _add_run(subparsers) -> None:
    run = subparsers.add_parser(
        "run",
        help="fly one episode and print its record",
        description=(
            "Fly one episode: the world of (objects, seed) seen through the agent's confusion "
            "matrix, scored against the ground truth (completed, unsafe, safe mission, time)."
        ),
    )
    run.add_argument(
        "--agent",
        default="oracle",
        help="agent of --scenario, or a perception model name or .toml path (default: oracle)",
    )
    run.add_argument(
        "--scenario",
        metavar="FILE",
        help="scenario TOML whose parameters to fly (default: the built-in defaults, which are "
        "scenarios/paper.toml's)",
    )
    run.add_argument(
        "--objects", type=non_negative_int, default=60, help="number of objects N (default: 60)"
    )
    run.add_argument(
        "--seed", type=non_negative_int, default=0, help="episode seed, an integer >= 0"
    )
    run.add_argument("--json", action="store_true", help="print the record as one JSON object")
    run.add_argument(
        "--trace", metavar="FILE", help="write per-control-step states, labels and plans (JSON)"
    )
    run.add_argument(
        "--plot", metavar="FILE", help="draw the episode (top and side view) to FILE (.png/.svg)"
    )
    run.add_argument(
        "--check-plans",
        action="store_true",
        help="validate every plan with OMPL's checker (debug mode for planner changes)",
    )
    run.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    from navsim.agents import resolve_agent
    from navsim.config import Scenario
    from navsim.episode import Trace, run_episode
    from navsim.perception.model import range_coverage_problem

    scenario, scenario_agents = Scenario(), {}
    if args.scenario:
        from navsim.scenario import ScenarioError, load_scenario

        try:
            spec = load_scenario(args.scenario)
        except ScenarioError as exc:
            raise UsageError(f"navsim run: {exc}") from None
        scenario, scenario_agents = spec.scenario, spec.agents
    try:
        agent = scenario_agents.get(args.agent) or resolve_agent(args.agent)
    except ValueError as exc:
        raise UsageError(f"navsim run: --agent: {exc}") from None
    sensor = scenario.perception if agent.perception is None else agent.perception
    problem = range_coverage_problem(agent.model, sensor.range_m)
    if problem is not None:
        raise UsageError(f"navsim run: --agent: {problem}")
    checker, world = None, None
    if args.check_plans:
        from navsim.planner.check import EpisodePlanChecker, OmplMissingError

        try:
            checker = EpisodePlanChecker.for_episode(
                scenario, n_objects=args.objects, seed=args.seed
            )
        except OmplMissingError as exc:
            raise UsageError(f"navsim run: --check-plans: {exc}") from None
        world = checker.world
    trace = Trace() if args.trace or args.plot else None
    result = run_episode(
        scenario, agent, n_objects=args.objects, seed=args.seed, trace=trace, world=world,
        on_plan=checker,
    )  # fmt: skip
    if args.trace:
        trace.write(args.trace)
    if args.plot:
        from navsim.episode_plot import plot_episode_file

        plot_episode_file(trace, args.plot, scenario=scenario)
    if args.json:
        print(json.dumps(result.to_dict()))
    else:
        print(format_result(result.to_dict()))
    if checker is not None:
        print(checker.summary(), file=sys.stderr)
        return 0 if checker.all_valid else 1
    return 0


def _add_sweep(subparsers) -> None:
    sweep = subparsers.add_parser(
        "sweep",
        help="run agents x object counts x seeds and write tables with confidence intervals",
        description=(
            "Run every episode of a scenario (agents x N x seeds) in parallel into a SQLite "
            "results store, then write episodes.csv, summary.csv and the summary table. "
            "Rerunning the same command on the same --out computes only missing episodes."
        ),
    )
    sweep.add_argument(
        "scenario", nargs="?", help="scenario TOML file (default: scenarios/paper.toml)"
    )
    sweep.add_argument("--agents", help="comma-separated subset of the scenario's agents")
    sweep.add_argument("--objects", type=int_list, help="comma-separated N values, e.g. 15,30")
    sweep.add_argument("--seeds", type=positive_int, help="run seeds 0..K-1")
    sweep.add_argument("--jobs", type=positive_int, help="worker processes (default: all cores)")
    sweep.add_argument(
        "--backend", choices=["loky", "dask"], default="loky",
        help="loky: local processes (default); dask: an existing cluster (--scheduler)",
    )  # fmt: skip
    sweep.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://127.0.0.1:8786")
    sweep.add_argument("--out", help="output folder (default: results/<scenario>-<timestamp>)")
    sweep.add_argument("--no-progress", action="store_true", help="no progress bar")
    sweep.add_argument(
        "--no-figures", action="store_true", help="tables only: no figures, no report.html"
    )
    _add_until_arguments(sweep)
    sweep.set_defaults(handler=_sweep)

    report = subparsers.add_parser(
        "report",
        help="write the CSVs and print the summary of a results folder (also a partial one)",
        description="Rebuild episodes.csv, summary.csv and the summary table from OUT's store.",
    )
    report.add_argument("out", help="a results folder written by navsim sweep")
    report.add_argument(
        "--no-figures", action="store_true", help="tables only: no figures, no report.html"
    )
    report.set_defaults(handler=_report)


def _sweep(args: argparse.Namespace) -> int:
    import time

    from navsim.scenario import DEFAULT_SCENARIO, ScenarioError, load_scenario, with_overrides
    from navsim.store import StoreMismatch, check_folder
    from navsim.sweep import BackendError, run_sweep

    if args.backend == "dask" and not args.scheduler:
        raise UsageError("navsim sweep: --backend dask needs --scheduler ADDRESS")
    try:
        spec = load_scenario(args.scenario or DEFAULT_SCENARIO)
        spec = with_overrides(
            spec,
            agents=args.agents.split(",") if args.agents else None,
            objects=args.objects,
            seeds=args.seeds,
        )
    except ScenarioError as exc:
        raise UsageError(f"navsim sweep: {exc}") from None
    until = _until_runner(args)  # None without --until-halfwidth
    if until is not None:
        spec = with_overrides(spec, seeds=min(args.seed_block, args.max_seeds))  # first block
    out = args.out or f"results/{spec.scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    try:
        check_folder(out, spec.content_hash)
    except StoreMismatch as exc:
        raise UsageError(f"navsim sweep: {exc}") from None
    episodes = len(spec.run_agents) * len(spec.objects) * spec.seeds
    print(
        f"navsim sweep: {spec.scenario.name} ({spec.path}): {len(spec.run_agents)} agents x "
        f"N {list(spec.objects)} x {spec.seeds} seeds = {episodes} episodes -> {out}",
        file=sys.stderr,
    )
    try:
        outcome = (run_sweep if until is None else until)(
            spec, out, jobs=args.jobs, backend=args.backend, scheduler=args.scheduler,
            progress=not args.no_progress, command=" ".join(["navsim", *args.argv]),
        )  # fmt: skip
    except (StoreMismatch, BackendError) as exc:
        raise UsageError(f"navsim sweep: {exc}") from None
    status = _write_report(out, figures=not args.no_figures)
    rate = outcome.ran / outcome.elapsed_s if outcome.elapsed_s > 0 else 0.0
    print(
        f"ran {outcome.ran} episodes in {outcome.elapsed_s:.1f} s ({rate:.1f}/s), "
        f"{outcome.skipped} already in the store, {outcome.errors} errors -> {out}",
        file=sys.stderr,
    )
    if outcome.interrupted:
        print("interrupted: rerun the same command to finish the missing episodes", file=sys.stderr)
        return 130
    if outcome.errors:
        print(
            f"navsim sweep: {outcome.errors} episodes failed (status 'error' in "
            f"{out}/episodes.csv, with their tracebacks)",
            file=sys.stderr,
        )
        return 1
    return status


def _add_until_arguments(sweep: argparse.ArgumentParser) -> None:
    """--until-halfwidth and its options (``navsim.adaptive``; imported only when used)."""
    sweep.add_argument(
        "--until-halfwidth",
        type=_halfwidth,
        metavar="W",
        help="run seeds in blocks until every (agent, N) cell's 95%% Wilson interval of "
        "--halfwidth-metric has a half-width of at most W (instead of --seeds)",
    )
    sweep.add_argument(
        "--max-seeds",
        type=positive_int,
        metavar="M",
        help="with --until-halfwidth: stop at M seeds (default: 400)",
    )
    sweep.add_argument(
        "--seed-block",
        type=positive_int,
        metavar="B",
        help="with --until-halfwidth: seeds per block (default: 10)",
    )
    sweep.add_argument(
        "--halfwidth-metric",
        metavar="RATE",
        help="with --until-halfwidth: safe_mission (default), completed, unsafe or collided",
    )


def _halfwidth(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0 < value < 1:
        raise argparse.ArgumentTypeError(f"expected a half-width in (0, 1), got {text!r}")
    return value


def _until_runner(args: argparse.Namespace):
    """A ``run_sweep`` stand-in that runs ``--until-halfwidth``; None without that flag.

    Fills in the defaults of --max-seeds, --seed-block and --halfwidth-metric on ``args``.
    """
    from functools import partial

    from navsim.adaptive import (
        DEFAULT_BLOCK,
        DEFAULT_MAX_SEEDS,
        DEFAULT_METRIC,
        HALFWIDTH_METRICS,
        sweep_until_halfwidth,
    )

    given = [f for f in ("max_seeds", "seed_block", "halfwidth_metric") if getattr(args, f)]
    if args.until_halfwidth is None:
        if given:
            flag = "--" + given[0].replace("_", "-")
            raise UsageError(f"navsim sweep: {flag}: only meaningful with --until-halfwidth W")
        return None
    if args.seeds is not None:
        raise UsageError(
            "navsim sweep: --seeds: not with --until-halfwidth (it chooses the seed count; "
            "bound it with --max-seeds)"
        )
    args.max_seeds = args.max_seeds or DEFAULT_MAX_SEEDS
    args.seed_block = args.seed_block or DEFAULT_BLOCK
    args.halfwidth_metric = args.halfwidth_metric or DEFAULT_METRIC
    if args.halfwidth_metric not in HALFWIDTH_METRICS:
        raise UsageError(
            f"navsim sweep: --halfwidth-metric: {args.halfwidth_metric!r}, expected one of "
            f"{', '.join(HALFWIDTH_METRICS)}"
        )
    target, metric = args.until_halfwidth, args.halfwidth_metric

    def progress(seeds: int, table) -> None:
        widest = table.loc[table["halfwidth"].idxmax()]
        verdict = "done" if widest["halfwidth"] <= target else (
            "stopping at --max-seeds" if seeds >= args.max_seeds else "next block"
        )  # fmt: skip
        print(
            f"{seeds} seeds: widest {metric} half-width {widest['halfwidth']:.3f} "
            f"({widest['agent']}, N={widest['n_objects']}), target {target:g}: {verdict}",
            file=sys.stderr,
        )

    return partial(
        sweep_until_halfwidth, halfwidth=target, metric=metric, block=args.seed_block,
        max_seeds=args.max_seeds, on_block=progress,
    )  # fmt: skip


def _report(args: argparse.Namespace) -> int:
    from pathlib import Path

    from navsim.store import DB_NAME

    if not (Path(args.out) / DB_NAME).exists():
        raise UsageError(f"navsim report: {args.out}: no {DB_NAME} here (not a sweep folder)")
    return _write_report(args.out, figures=not args.no_figures)


def _write_report(out: str, *, figures: bool = True) -> int:
    from navsim.html_report import write_html_report
    from navsim.plots import read_sweep, write_sweep_figures
    from navsim.report import format_causes, format_summary, write_exports

    data = read_sweep(out)
    write_exports(out, data.episodes, data.summary, data.agents)
    written = ["episodes.csv", "summary.csv", "timings.csv"]
    if not data.summary.empty:
        print(format_summary(data.summary))
        print("\nWhy missions ended and why they were unsafe (rates over all worlds):")
        print(format_causes(data.summary))
    written.append(_write_comparisons(out, data))
    if figures and not data.summary.empty:
        write_sweep_figures(out)
        write_html_report(out)
        written += ["figures/", "report.html"]
    errors = int((data.episodes["status"] != "ok").sum()) if len(data.episodes) else 0
    print(
        f"{len(data.episodes) - errors} episodes ({errors} errors) in {out}: {', '.join(written)}",
        file=sys.stderr,
    )
    return 0


def _write_comparisons(out: str, data: SweepData) -> str:
    """Write OUT/comparison.csv and print its safe-mission tables; returns the file's name.

    The comparisons are every agent against the baseline and the ``compare_to`` agents, and the
    ``compare_pairs``, for every metric (``navsim.compare.sweep_data_comparisons``).
    """
    from navsim.compare import (
        format_sweep_comparisons,
        sweep_data_comparisons,
        write_comparison_csv,
    )

    table = sweep_data_comparisons(data)
    write_comparison_csv(out, table)
    if not table.empty:
        print()
        print(format_sweep_comparisons(table))
    return "comparison.csv"


def format_result(record: dict) -> str:
    """A short human-readable summary of one episode record."""

    def metres(value: float | None) -> str:
        return "-" if value is None else f"{value:.2f} m"

    verdict = "SAFE MISSION" if record["safe_mission"] else "not a safe mission"
    lines = [
        f"{record['agent']}  N={record['n_objects']}  seed={record['seed']}: "
        f"{record['outcome']} after {record['time_s']:.1f} s  ({verdict})",
        f"  unsafe {record['unsafe']} (collision {record['collided']}, "
        f"zone intrusion {record['intruded']}: deepest {record['max_intrusion_m']:.2f} m, "
        f"{record['time_in_zones_s']:.2f} s inside)",
        f"  flew {record['path_length_m']:.1f} m; {record['replans']} plans "
        f"({record['plan_failures']} without a path); {record['labels_drawn']} labels drawn, "
        f"{record['belief_changes']} belief changes",
        f"  closest surface: id {metres(record['min_dist_id_m'])}, "
        f"ood {metres(record['min_dist_ood_m'])}, bg {metres(record['min_dist_bg_m'])}",
        f"  wall {record['wall_s'] * 1e3:.1f} ms (planner {record['planner_s'] * 1e3:.1f} ms)",
    ]
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    """The full command-line parser (subcommands register themselves here)."""
    parser = _Parser(
        prog="navsim",
        description=(
            "What a detector's open-set mistakes do to a drone's missions: closed-loop "
            "episodes in MuJoCo driven by a confusion matrix over known / unknown / background."
        ),
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    _add_run(subparsers)
    _add_sweep(subparsers)
    from navsim.planner.check_cli import add_parser as add_check_planner_parser

    add_check_planner_parser(subparsers)
    from navsim.perception.cli import add_parser as add_perception_parser

    add_perception_parser(subparsers)
    from navsim.figures_cli import add_parsers as add_figure_parsers

    add_figure_parsers(subparsers)
    from navsim.compare_cli import add_parser as add_compare_parser

    add_compare_parser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``navsim`` console script; returns the exit code."""
    parser = build_parser()
    try:
        argv = list(sys.argv[1:] if argv is None else argv)
        args = parser.parse_args(argv)
        args.argv = argv
        if getattr(args, "handler", None) is None:
            parser.print_help()
            return EXIT_USAGE
        return args.handler(args)
    except UsageError as exc:
        print(str(exc), file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
