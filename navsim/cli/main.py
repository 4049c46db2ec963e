"""The ``navsim`` command: thin parsing around the library; every error is one line, exit 2."""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

from navsim.cli.argtypes import (
    EXIT_INTERRUPTED,
    EXIT_USAGE,
    OneLineParser,
    UsageError,
    add_allow_large,
    check_output,
    check_work,
    int_list,
    non_negative_int,
    positive_float,
    positive_int,
    scenario_and_agent,
)
from navsim.cli.interrupts import ignore_interrupts

if TYPE_CHECKING:
    import pandas as pd

    from navsim.study.results import SweepData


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
    add_allow_large(run)
    run.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    from navsim.cli.outputs import check_output_file
    from navsim.episode import Trace, generated_world, run_episode

    if args.trace:
        check_output(check_output_file, "navsim run: --trace", args.trace, (".json",))
    if args.plot:
        from navsim.figures.episode import FORMATS

        check_output(check_output_file, "navsim run: --plot", args.plot, FORMATS)
    scenario, _, agent = scenario_and_agent("navsim run", args.scenario, args.agent)
    check_work("run", scenario, [args.objects], workers=1, allow=args.allow_large,
               source=args.scenario or "default scenario")  # fmt: skip
    from navsim.kernels import announce

    announce()
    try:
        generated_world(scenario, args.objects, args.seed)  # cached: the episode flies this one
    except ValueError as exc:  # a world that cannot be drawn names the parameter that decides it
        raise UsageError(f"navsim run: {args.scenario or 'default scenario'}: {exc}") from None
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
    try:
        result = run_episode(
            scenario, agent, n_objects=args.objects, seed=args.seed, trace=trace, world=world,
            on_plan=checker,
        )  # fmt: skip
    except MemoryError as exc:
        print(f"navsim run: out of memory: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 1
    if args.trace:
        trace.write(args.trace)
    if args.plot:
        from navsim.figures.episode import plot_episode_file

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
        allow_abbrev=False,  # the resume command it prints repeats the flags as given
    )
    sweep.add_argument(
        "scenario", nargs="?", help="scenario TOML file (default: the shipped paper.toml)"
    )
    sweep.add_argument(
        "--agents",
        help="comma-separated agents of the scenario, or perception models (a name or a .toml "
        "path) to add as agents named after the model",
    )
    sweep.add_argument(
        "--objects",
        type=_objects,
        nargs="+",
        metavar="N",
        help="N values, comma- or space-separated: 15,30 or 15 30",
    )
    sweep.add_argument("--seeds", type=positive_int, help="run seeds 0..K-1")
    sweep.add_argument(
        "--vary",
        action="append",
        metavar="SECTION.FIELD=V1,V2",
        help="also run the scenario with this field at each value (repeatable; replaces the "
        "file's [sweep.vary] entry of the same field), e.g. perception.range_m=20,30,40; each "
        "variant is stored under its own hash and named by what it changes",
    )
    sweep.add_argument(
        "--vary-mode",
        choices=["grid", "one-at-a-time"],
        help="combine the varied fields as a full grid (default) or one at a time about the "
        "base scenario",
    )
    sweep.add_argument(
        "--jobs", type=positive_int, help="worker processes (default: all cores, at most one "
        "per episode); 1 runs in this process",
    )  # fmt: skip
    sweep.add_argument(
        "--backend", choices=["loky", "dask"], default="loky",
        help="loky: local processes (default); dask: an existing cluster (--scheduler)",
    )  # fmt: skip
    sweep.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://127.0.0.1:8786")
    sweep.add_argument("--out", help="output folder (default: results/<scenario>-<timestamp>)")
    sweep.add_argument(
        "--resume",
        action="store_true",
        help="continue the newest folder under results/ that holds this scenario's results",
    )
    sweep.add_argument(
        "--recompute",
        action="store_true",
        help="delete every row of --out and run the whole grid again (also for a folder "
        "written by another navsim version)",
    )
    sweep.add_argument(
        "--episode-timeout",
        type=positive_float,
        metavar="S",
        help="wall-clock limit per episode in seconds: an episode past it is stopped and "
        "stored as an error (loky backend)",
    )
    add_allow_large(sweep)
    sweep.add_argument("--no-progress", action="store_true", help="no progress bar")
    sweep.add_argument(
        "--no-figures", action="store_true", help="tables only: no figures, no report.html"
    )
    _add_until_arguments(sweep)
    sweep.set_defaults(handler=_sweep)

    report = subparsers.add_parser(
        "report",
        help="rebuild the CSVs, tables, figures and report.html of a results folder "
        "(also a partial one)",
        description=(
            "Rebuild, from OUT's store, episodes.csv, summary.csv, timings.csv and "
            "comparison.csv, print the summary, causes and comparison tables, and redraw "
            "OUT/figures and OUT/report.html (not with --no-figures)."
        ),
    )
    report.add_argument("out", help="a results folder written by navsim sweep")
    report.add_argument(
        "--no-figures", action="store_true", help="tables only: no figures, no report.html"
    )
    report.set_defaults(handler=_report)


def _objects(text: str) -> list[int]:
    """One --objects word: an integer or comma-separated integers, all >= 0."""
    try:
        return int_list(text)
    except argparse.ArgumentTypeError:
        hint = " (the scenario file goes before --objects)" if text.endswith(".toml") else ""
        raise argparse.ArgumentTypeError(
            f"expected integers >= 0, comma- or space-separated, got {text!r}{hint}"
        ) from None


def _sweep(args: argparse.Namespace) -> int:
    from navsim.study.scenario import (
        DEFAULT_SCENARIO,
        ScenarioError,
        load_scenario,
        parse_vary,
        with_overrides,
    )
    from navsim.study.store import StoreMismatch, check_folder
    from navsim.study.sweep import BackendError, grid, run_sweep, worker_count

    if args.backend == "dask" and not args.scheduler:
        raise UsageError("navsim sweep: --backend dask needs --scheduler ADDRESS")
    if args.backend != "dask" and args.scheduler is not None:
        raise UsageError("navsim sweep: --scheduler: only meaningful with --backend dask")
    if args.backend == "dask" and args.episode_timeout is not None:
        raise UsageError("navsim sweep: --episode-timeout: needs --backend loky (local workers)")
    if args.resume and args.out:
        raise UsageError(
            "navsim sweep: --resume and --out: give one (--resume picks the folder itself)"
        )
    try:
        spec = load_scenario(args.scenario or DEFAULT_SCENARIO)
        spec = with_overrides(
            spec,
            agents=None if args.agents is None else args.agents.split(","),
            objects=[n for word in args.objects for n in word] if args.objects else None,
            seeds=args.seeds,
            vary=[parse_vary(text) for text in args.vary] if args.vary else None,
            vary_mode=args.vary_mode,
        )
        variants = spec.variants
    except ScenarioError as exc:
        raise UsageError(f"navsim sweep: {exc}") from None
    until = _until_runner(args)  # None without --until-halfwidth
    if until is not None:
        spec = with_overrides(spec, seeds=min(args.seed_block, args.max_seeds))  # first block
    out = _sweep_folder(args, spec)
    try:
        check_folder(out, spec.content_hash, recompute=args.recompute)
    except StoreMismatch as exc:
        raise UsageError(f"navsim sweep: {exc}") from None
    episodes = len(grid(spec))
    workers = 1 if args.backend == "dask" else worker_count(args.jobs, episodes)
    for variant in variants:
        where = spec.path if variant.name == "base" else f"{spec.path} (variant {variant.name})"
        check_work("sweep", variant.scenario, spec.objects, workers=workers,
                   allow=args.allow_large, source=where)  # fmt: skip
    if args.backend == "dask":
        _check_scheduler(args.scheduler)
    times = f" x {len(variants)} variants" if len(variants) > 1 else ""
    if until is None:
        seeds_text = f"{spec.seeds} seeds{times} = {episodes} episodes"
    else:
        most = len(spec.run_agents) * len(spec.objects) * args.max_seeds * len(variants)
        seeds_text = (
            f"up to {args.max_seeds} seeds in blocks of {args.seed_block}{times} = at most {most} "
            f"episodes, until every {args.halfwidth_metric} half-width <= {args.until_halfwidth:g}"
        )
    print(
        f"navsim sweep: {spec.scenario.name} ({spec.path}): {len(spec.run_agents)} agents x "
        f"N {list(spec.objects)} x {seeds_text} -> {out}",
        file=sys.stderr,
    )
    from navsim.cli.interrupts import StopOnInterrupt, resume_command

    resume = resume_command(args.argv, out, drop=("--resume", "--recompute"))
    below_bar = "" if args.no_progress else "\n"  # the progress bar's line has no newline
    guard = StopOnInterrupt(
        notice=f"{below_bar}navsim sweep: stopping (every finished episode is kept in the store)",
        again="navsim sweep: still stopping: closing the store",
    )
    with guard:
        try:
            outcome = (run_sweep if until is None else until)(
                spec, out, jobs=args.jobs, backend=args.backend, scheduler=args.scheduler,
                progress=not args.no_progress, command=" ".join(["navsim", *args.argv]),
                episode_timeout_s=args.episode_timeout, recompute=args.recompute,
            )  # fmt: skip
            status = _write_report(out, figures=not (args.no_figures or outcome.interrupted))
        except (StoreMismatch, BackendError) as exc:
            raise UsageError(f"navsim sweep: {exc}") from None
        except KeyboardInterrupt:
            print(f"navsim sweep: interrupted; resume with: {resume}", file=sys.stderr)
            return EXIT_INTERRUPTED
    rate = outcome.ran / outcome.elapsed_s if outcome.elapsed_s > 0 else 0.0
    print(
        f"ran {outcome.ran} episodes in {outcome.elapsed_s:.1f} s ({rate:.1f}/s) on "
        f"{_workers_text(outcome.workers)}, {outcome.skipped} already in the store, "
        f"{_errors_text(outcome)} -> {out}",
        file=sys.stderr,
    )
    if outcome.interrupted:
        print(
            f"interrupted: {outcome.skipped + outcome.ran} of {outcome.total} episodes are in "
            f"the store; resume with: {resume}",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    if outcome.errors:
        print(
            f"navsim sweep: {outcome.errors} episodes failed (status 'error' in "
            f"{out}/episodes.csv, with their tracebacks or why their worker was lost)",
            file=sys.stderr,
        )
        return 1
    return status


SCHEDULER_PROBE_S = 5.0
"""How long ``navsim sweep --backend dask`` waits for its scheduler to answer before refusing
it (the sweep's own connection then waits ``navsim.study.sweep.DASK_CONNECT_TIMEOUT_S``)."""


def _check_scheduler(address: str) -> None:
    """Refuse, within ``SCHEDULER_PROBE_S``, a --scheduler where no Dask scheduler answers.

    A Dask client retries a refused connection until its timeout, so without this an address
    where nothing listens would hold the sweep for the sweep's whole connect timeout.
    """
    import asyncio

    try:
        from distributed.comm import connect
    except ImportError:
        return  # run_sweep says what to install

    async def handshake() -> None:
        comm = await connect(address, timeout=SCHEDULER_PROBE_S)
        await comm.close()

    try:
        asyncio.run(handshake())
    except (ValueError, TypeError) as exc:
        raise UsageError(
            f"navsim sweep: --scheduler {address}: not a Dask address ({_first_line(exc)}), "
            "expected e.g. tcp://127.0.0.1:8786"
        ) from None
    except (OSError, TimeoutError) as exc:
        raise UsageError(
            f"navsim sweep: --scheduler {address}: cannot connect: {_first_line(exc)}, expected "
            "the address of a running Dask scheduler"
        ) from None


def _first_line(exc: BaseException) -> str:
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def _add_until_arguments(sweep: argparse.ArgumentParser) -> None:
    """--until-halfwidth and its options (``navsim.study.adaptive``; imported only when used)."""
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

    from navsim.study.adaptive import (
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
            f"({widest['agent']}, N={widest['n_objects']}"
            + (f", {widest['variant']}" if "variant" in widest.index else "")
            + f"), target {target:g}: {verdict}",
            file=sys.stderr,
        )

    return partial(
        sweep_until_halfwidth, halfwidth=target, metric=metric, block=args.seed_block,
        max_seeds=args.max_seeds, on_block=progress,
    )  # fmt: skip


def _workers_text(workers: int) -> str:
    return "the Dask cluster" if workers == 0 else f"{workers} worker{'s' * (workers > 1)}"


def _errors_text(outcome) -> str:
    parts = [
        f"{outcome.crashed} lost with their worker" if outcome.crashed else "",
        f"{outcome.timed_out} past --episode-timeout" if outcome.timed_out else "",
    ]
    detail = ", ".join(p for p in parts if p)
    return f"{outcome.errors} errors" + (f" ({detail})" if detail else "")


def _sweep_folder(args: argparse.Namespace, spec) -> str:
    """The output folder: --out, the newest matching one (--resume), or a new timestamped one."""
    import time

    from navsim.cli.outputs import check_output_folder
    from navsim.study.store import newest_store_folder
    from navsim.study.sweep import RESULTS_DIR

    if args.resume:
        found = newest_store_folder(RESULTS_DIR, spec.content_hash)
        if found is None:
            raise UsageError(
                f"navsim sweep: --resume: no folder in {RESULTS_DIR}/ holds results of "
                f"{spec.scenario.name!r} with these parameters and agents: run without --resume"
            )
        return str(found)
    out = args.out or str(RESULTS_DIR / f"{spec.scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}")
    check_output(check_output_folder, "navsim sweep: --out", out)
    return out


def _report(args: argparse.Namespace) -> int:
    from navsim.cli.outputs import check_output_folder
    from navsim.study.store import StoreMismatch, check_results_folder

    try:
        check_results_folder(args.out)
    except StoreMismatch as exc:
        raise UsageError(f"navsim report: {exc}") from None
    check_output(check_output_folder, "navsim report: OUT", args.out)
    return _write_report(args.out, figures=not args.no_figures)


def _write_report(out: str, *, figures: bool = True) -> int:
    from navsim.figures.html import write_html_report
    from navsim.figures.sweep import write_sweep_figures
    from navsim.study.report import format_causes, format_summary, write_exports
    from navsim.study.results import read_sweep

    data = read_sweep(out)
    write_exports(out, data.all_episodes, data.variant_summary, data.agents)
    written = ["episodes.csv", "summary.csv", "timings.csv"]
    if not data.summary.empty:
        print(format_summary(data.summary))
        print("\nWhy missions ended and why they were unsafe (rates over all worlds):")
        print(format_causes(data.summary))
    if len(data.variants) > 1 and not data.variant_summary.empty:
        from navsim.study.report import format_variants

        print(f"\nSafe-mission rate in each of the {len(data.variants)} variants (base first):")
        print(format_variants(data.variant_summary))
    comparisons = _write_comparisons(out, data)
    written.append("comparison.csv")
    if figures and not data.summary.empty:
        write_sweep_figures(out, data=data)
        write_html_report(out, data=data, comparisons=comparisons)
        written += ["figures/", "report.html"]
    every = data.all_episodes
    errors = int((every["status"] != "ok").sum()) if len(every) else 0
    print(
        f"{len(every) - errors} episodes ({errors} errors) in {out}: {', '.join(written)}",
        file=sys.stderr,
    )
    return 0


def _write_comparisons(out: str, data: SweepData) -> pd.DataFrame:
    """Write OUT/comparison.csv and print its safe-mission tables; returns the table.

    The comparisons are every agent against the baseline and the ``compare_to`` agents, and the
    ``compare_pairs``, for every metric (``navsim.study.compare.sweep_data_comparisons``).
    """
    from navsim.study.compare import (
        format_sweep_comparisons,
        sweep_data_comparisons,
        write_comparison_csv,
    )

    table = sweep_data_comparisons(data)
    write_comparison_csv(out, table)
    if not table.empty:
        print()
        print(format_sweep_comparisons(table))
    return table


def format_result(record: dict) -> str:
    """A short human-readable summary of one episode record."""

    def metres(value: float | None) -> str:
        return "-" if value is None else f"{value:.2f} m"

    verdict = "SAFE MISSION" if record["safe_mission"] else "not a safe mission"
    ended = record["outcome"]
    if ended == "stuck":
        proof = "proven: the belief holds no path" if record["stuck_proven"] else "not proven"
        how = "at rest without a path" if record["stuck_cause"] == "no_path" else "no progress"
        ended = f"stuck ({how} from {record['stuck_since_s']:.1f} s; {proof})"
    why = []
    if record["collided"]:
        why.append(f"collision: {record['collision_cause']}")
    if record["intruded"]:
        causes = ", ".join(
            f"{cause} {record[f'time_in_zones_{cause}_s']:.2f} s"
            for cause in ("unseen", "misclassified", "late", "trapped", "tracking")
            if record[f"time_in_zones_{cause}_s"] > 0
        )
        why.append(f"first intrusion: {record['intrusion_cause']}; inside by cause: {causes}")
    if record["truth_feasible"]:
        feasible = (
            f"admits a path ({record['truth_path_m']:.1f} m, keeping "
            f"{record['truth_margin_m']:.2f} m outside every true zone)"
        )
    elif record["truth_feasible"] is None:
        feasible = "is undecided (no path found, none ruled out)"
    else:
        feasible = "admits no path (proven)"
    lines = [
        f"{record['agent']}  N={record['n_objects']}  seed={record['seed']}: "
        f"{ended} after {record['time_s']:.1f} s  ({verdict})",
        f"  unsafe {record['unsafe']} (collision {record['collided']}, "
        f"zone intrusion {record['intruded']}: deepest {record['max_intrusion_m']:.2f} m, "
        f"{record['time_in_zones_s']:.2f} s inside)",
        *(f"  why: {reason}" for reason in why),
        f"  flew {record['path_length_m']:.1f} m ({record['escape_time_s']:.1f} s on ways out); "
        f"{record['replans']} plans ({record['plan_failures']} without a path); "
        f"{record['labels_drawn']} labels drawn, {record['belief_changes']} belief changes",
        f"  the ground truth {feasible}",
        f"  closest surface: id {metres(record['min_dist_id_m'])}, "
        f"ood {metres(record['min_dist_ood_m'])}, bg {metres(record['min_dist_bg_m'])}",
        f"  wall {record['wall_s'] * 1e3:.1f} ms (planner {record['planner_s'] * 1e3:.1f} ms)",
    ]
    return "\n".join(lines)


COMMANDS = {
    "run": ("navsim.cli.main", "_add_run"),
    "sweep": ("navsim.cli.main", "_add_sweep"),
    "report": ("navsim.cli.main", "_add_sweep"),
    "check-planner": ("navsim.cli.check", "add_parser"),
    "perception": ("navsim.cli.perception", "add_parser"),
    "plot": ("navsim.cli.figures", "add_parsers"),
    "plot-episode": ("navsim.cli.figures", "add_parsers"),
    "render": ("navsim.cli.figures", "add_parsers"),
    "view": ("navsim.cli.figures", "add_parsers"),
    "compare": ("navsim.cli.compare", "add_parser"),
    "robustness": ("navsim.cli.robustness", "add_parser"),
    "estimate": ("navsim.cli.estimate", "add_parser"),
    "schema": ("navsim.cli.schema", "add_parser"),
}
"""Each subcommand, and the module and function that register it (with the others it shares a
function with). A command line naming one registers only that one: a command imports what it
runs and no more (``navsim run`` neither OMPL nor pandas); ``navsim --help`` registers all."""


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The command-line parser: every subcommand, or only ``command``'s (one of ``COMMANDS``)."""
    parser = OneLineParser(
        prog="navsim",
        description=(
            "What a detector's open-set mistakes do to a drone's missions: closed-loop "
            "episodes in MuJoCo driven by a confusion matrix over known / unknown / background."
        ),
    )
    from navsim import __version__

    parser.add_argument(
        "--version", action="version", version=f"navsim {__version__}",
        help="print navsim's version and exit",
    )  # fmt: skip
    subparsers = parser.add_subparsers(
        dest="command", metavar="COMMAND", parser_class=OneLineParser
    )
    registrars = [COMMANDS[command]] if command in COMMANDS else COMMANDS.values()
    for registrar in dict.fromkeys(registrars):  # in order, each once
        module, function = registrar
        getattr(importlib.import_module(module), function)(subparsers)
    return parser


def _command(argv: Sequence[str]) -> str | None:
    """The subcommand a command line names (its first word that is not an option), or None."""
    for word in argv:
        if not word.startswith("-"):
            return word
        if word == "--":
            return None
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``navsim`` console script; returns the exit code.

    Bad input is one line on stderr and exit 2; Ctrl-C, at any moment from the parser's
    construction on, is one line and exit 130; a closed output pipe (``navsim perception list
    | head``) ends the command quietly. None of them prints a traceback. Called as the process's
    entry point (``argv`` None), the command then ignores SIGINT: what is left is the
    interpreter's exit (atexit handlers, worker shutdown), which a Ctrl-C must not turn into
    an "Exception ignored" traceback.
    """
    try:
        return _main(argv)
    finally:
        if argv is None:
            ignore_interrupts()


def _main(argv: Sequence[str] | None) -> int:
    command = "navsim"
    try:
        argv = list(sys.argv[1:] if argv is None else argv)
        parser = build_parser(_command(argv))
        args = parser.parse_args(argv)
        args.argv = argv
        if getattr(args, "handler", None) is None:
            parser.print_help()
            return EXIT_USAGE
        command = f"navsim {args.command}"
        return args.handler(args)
    except UsageError as exc:
        print(str(exc), file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # the reader is gone: point stdout at /dev/null so that the interpreter's final flush
        # does not fail again (the recipe of Python's signal documentation)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


if __name__ == "__main__":
    sys.exit(main())
