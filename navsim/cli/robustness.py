"""``navsim robustness``: does B against A hold in every variant of a sweep?

Reads a results folder (``navsim.study.robustness``) and writes nothing unless asked for the
forest plot with ``--figure``. Every user error is one line, exit 2, checked before any output.
"""

from __future__ import annotations

import argparse
import json

from navsim.cli.argtypes import UsageError, check_output, int_list
from navsim.study.compare import DEFAULT_METRIC, RATE_METRICS

FIGURE_SUFFIXES = (".png", ".svg")


def add_parser(subparsers) -> None:
    """Register ``robustness`` on the top-level subparsers."""
    parser = subparsers.add_parser(
        "robustness",
        help="does a paired comparison of two agents hold in every variant of a sweep?",
        description=(
            "For every variant of a sweep (the base scenario first) and every N: agent B "
            "against agent A seed by seed as in navsim compare (the two rates, B - A with a "
            "95% Newcombe paired interval, the exact McNemar p), Holm-adjusted over all "
            "variants x N together, and Kendall's tau-b of every agent's rate against the "
            "base scenario's at the same N; then one verdict line per N. A folder without "
            "variants is its base alone. --figure draws the forest plot (PNG and SVG)."
        ),
    )
    parser.add_argument("out", metavar="OUT", help="a results folder written by navsim sweep")
    parser.add_argument(
        "--agents", required=True, metavar="A,B", help="the reference A and the compared B"
    )
    parser.add_argument(
        "--metric",
        choices=RATE_METRICS,
        default=DEFAULT_METRIC,
        help=f"the rate to compare (default: {DEFAULT_METRIC}); safe_mission and completed: "
        "higher is better, unsafe and collided: lower is better",
    )
    parser.add_argument("--objects", type=int_list, help="only these N values, e.g. 15,30")
    parser.add_argument("--json", action="store_true", help="print the rows as one JSON list")
    parser.add_argument(
        "--figure",
        metavar="FILE.png",
        help="write the forest plot to FILE.png and FILE.svg (default: no figure)",
    )
    parser.set_defaults(handler=_robustness)


def _robustness(args: argparse.Namespace) -> int:
    from navsim.cli.outputs import check_output_file
    from navsim.study.results import read_sweep
    from navsim.study.robustness import (
        format_robustness,
        json_rows,
        robustness,
        variants_of,
        verdicts,
    )
    from navsim.study.store import StoreMismatch, check_results_folder

    command = "navsim robustness"
    names = [a for a in args.agents.split(",") if a]
    if len(names) != 2 or names[0] == names[1]:
        raise UsageError(
            f"{command}: --agents: {args.agents!r}, expected A,B: two different agents"
        )
    if args.figure is not None:
        check_output(check_output_file, f"{command}: --figure", args.figure, FIGURE_SUFFIXES)
    try:
        check_results_folder(args.out)
    except StoreMismatch as exc:
        raise UsageError(f"{command}: {exc}") from None
    data = read_sweep(args.out)
    # every variant's episodes: ``all_episodes`` where read_sweep keeps the base's apart
    episodes = getattr(data, "all_episodes", None)
    if episodes is None:
        episodes = data.episodes
    if not variants_of(episodes):
        raise UsageError(f"{command}: {args.out}: no episodes, so no variant to compare")
    if args.objects is not None:
        held = sorted({int(n) for n in episodes["n_objects"]})
        absent = [n for n in args.objects if n not in held]
        if absent:
            raise UsageError(
                f"{command}: --objects: {', '.join(map(str, absent))} not in {args.out} "
                f"(its N values: {', '.join(map(str, held))})"
            )
    stored = list(dict.fromkeys([*(data.agents or []), *sorted(set(episodes["agent"]))]))
    unknown = [a for a in names if a not in stored]
    if unknown:
        raise UsageError(
            f"{command}: --agents: {', '.join(unknown)} not in {args.out} "
            f"(it holds: {', '.join(stored)})"
        )
    table = robustness(episodes, names[0], names[1], metric=args.metric, objects=args.objects)
    written = []
    if args.figure is not None:
        from navsim.figures.robustness import write_robustness_figure

        written = write_robustness_figure(table, args.figure)
    if args.json:
        print(json.dumps(json_rows(table)))
        return 0
    if table.empty:
        print(f"{command}: {args.out}: no seed that both {names[0]} and {names[1]} flew")
    else:
        print(format_robustness(table))
        print()
        print("\n".join(verdicts(table)))
    if written:
        print(f"figure: {', '.join(map(str, written))}")
    return 0
