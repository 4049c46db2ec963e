"""``navsim compare``: paired tests of agents in a results folder (``navsim.study.compare``)."""

from __future__ import annotations

import argparse
import json

from navsim.cli.argtypes import UsageError, int_list
from navsim.study.compare import DEFAULT_METRIC, METRICS, against_first, compare, format_comparison


def add_parser(subparsers) -> None:
    """Register ``compare`` on the top-level subparsers."""
    parser = subparsers.add_parser(
        "compare",
        help="paired tests between agents of a results folder: is B safer, or faster, than A?",
        description=(
            "Compare agents of a sweep seed by seed (every agent at a seed flies the same "
            "world): per N, over the seeds both flew, the two rates, B - A with a 95% "
            "interval for paired proportions (Newcombe's hybrid score method), the exact "
            "McNemar test on the discordant seeds and Holm-adjusted p-values over every row. "
            "--metric time compares completion times over the seeds both completed: the "
            "median of B's time / A's with a 95% bootstrap interval and an exact sign test."
        ),
    )
    parser.add_argument("out", metavar="OUT", help="a results folder written by navsim sweep")
    who = parser.add_mutually_exclusive_group()
    who.add_argument(
        "--agents",
        metavar="A,B[,C...]",
        help="every agent against the first (default: every agent against the scenario's baseline)",
    )
    who.add_argument(
        "--pairs", metavar="A:B[,C:D...]", help="explicit pairs, B compared against A in each"
    )
    parser.add_argument(
        "--metric",
        choices=METRICS,
        default=DEFAULT_METRIC,
        help=f"what to compare (default: {DEFAULT_METRIC})",
    )
    parser.add_argument("--objects", type=int_list, help="only these N values, e.g. 15,30")
    parser.add_argument(
        "--variant",
        metavar="NAME",
        help="in a sweep with [sweep.vary] variants, compare within this one, e.g. "
        "perception.range_m=20.0 (default: base, the scenario as its file gives it)",
    )
    parser.add_argument("--json", action="store_true", help="one JSON object per row")
    parser.set_defaults(handler=_compare)


def _compare(args: argparse.Namespace) -> int:
    from navsim.study.compare import json_rows
    from navsim.study.results import read_sweep
    from navsim.study.store import StoreMismatch, check_results_folder

    try:
        check_results_folder(args.out)
    except StoreMismatch as exc:
        raise UsageError(f"navsim compare: {exc}") from None
    data = read_sweep(args.out)
    if args.variant is not None:
        if args.variant not in data.variants:
            raise UsageError(
                f"navsim compare: --variant: {args.variant!r} not in {args.out} (its variants: "
                f"{', '.join(data.variants)})"
            )
        every = data.all_episodes
        if "variant" in every.columns:
            data.episodes = every[every["variant"] == args.variant].reset_index(drop=True)
    stored = (data.agents or sorted(set(data.episodes["agent"]))) if len(data.episodes) else []
    if args.objects is not None:
        held = sorted({int(n) for n in data.episodes["n_objects"]}) if len(data.episodes) else []
        absent = [n for n in args.objects if n not in held]
        if absent:
            raise UsageError(
                f"navsim compare: --objects: {', '.join(map(str, absent))} not in {args.out} "
                f"(its N values: {', '.join(map(str, held)) or 'none, no episodes'})"
            )
    pairs = _pairs(args, stored, data.baseline)
    table = compare(data.episodes, pairs, metric=args.metric, objects=args.objects)
    if args.json:
        for row in json_rows(table):
            print(json.dumps(row))
        return 0
    if table.empty:
        print(f"navsim compare: {args.out}: no seed that both agents of a pair flew")
        return 0
    print(format_comparison(table))
    return 0


def _pairs(args: argparse.Namespace, stored: list[str], baseline: str | None) -> list:
    """The (A, B) pairs the arguments ask for, each agent checked against the store."""

    def known(names: list[str], flag: str) -> list[str]:
        unknown = [n for n in names if n not in stored]
        if unknown:
            raise UsageError(
                f"navsim compare: {flag}: {', '.join(unknown)} not in {args.out} "
                f"(it holds: {', '.join(stored) or 'no episodes'})"
            )
        return names

    if args.pairs is not None:
        pairs = []
        for item in args.pairs.split(","):
            parts = item.split(":")
            if len(parts) != 2 or not all(parts) or parts[0] == parts[1]:
                raise UsageError(
                    f"navsim compare: --pairs: {item!r}, expected A:B with two different agents"
                )
            pairs.append(tuple(known(parts, "--pairs")))
        return pairs
    if args.agents is not None:
        names = [a for a in args.agents.split(",") if a]
        if len(names) < 2 or len(set(names)) != len(names):
            raise UsageError(
                f"navsim compare: --agents: {args.agents!r}, expected two or more distinct agents"
            )
        return against_first(known(names, "--agents"))
    if baseline is None or baseline not in stored or len(stored) < 2:
        raise UsageError(
            f"navsim compare: {args.out}: no baseline agent to compare against, "
            "expected --agents A,B or --pairs A:B"
        )
    return against_first([baseline, *(a for a in stored if a != baseline)])
