"""``navsim check-planner``: the voxel A* against OMPL on generated worlds.

Exit codes: 0 when every A* path is valid under OMPL's checker and no verdict is ``disagree``;
1 otherwise; 2 for bad input or a missing OMPL (one line on stderr).
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from navsim.cli.argtypes import (
    UsageError,
    add_allow_large,
    check_work,
    non_negative_int,
    positive_float,
    positive_int,
)

EXIT_FAILED = 1


def add_parser(subparsers) -> None:
    """Register the ``check-planner`` subcommand."""
    from navsim.planner.check import PLANNERS

    check = subparsers.add_parser(
        "check-planner",
        help="check the voxel A* against an OMPL planner on generated worlds",
        description=(
            "For K worlds per N, solve start -> goal in the believed free space twice: with the "
            "voxel A* plus shortening, and with an optimizing OMPL planner whose checker tests "
            "the inflated spheres analytically. Reports feasibility agreement, A*/OMPL length "
            "ratios and whether every A* path is valid under OMPL's checker. Exit 1 when an A* "
            "path is invalid or A* misses a path the voxels must contain."
        ),
    )
    check.add_argument("--worlds", type=positive_int, default=50, help="worlds per N (default: 50)")
    check.add_argument(
        "--objects",
        type=non_negative_int,
        nargs="+",
        default=[15, 60, 240],
        metavar="N",
        help="numbers of objects (default: 15 60 240)",
    )
    check.add_argument(
        "--agent",
        default="oracle",
        help="whose belief: the oracle's is the ground truth (default: oracle)",
    )
    check.add_argument(
        "--planner", choices=PLANNERS, default="bitstar", help="OMPL planner (default: bitstar)"
    )
    check.add_argument(
        "--time-limit",
        type=positive_float,
        default=1.0,
        metavar="S",
        help="OMPL's planning time per solve in seconds (default: 1)",
    )
    check.add_argument(
        "--seed",
        type=non_negative_int,
        default=0,
        help="first world seed; worlds use seeds SEED .. SEED+K-1 (default: 0)",
    )
    check.add_argument(
        "--json", action="store_true", help="print settings, summaries and queries as JSON"
    )
    check.add_argument(
        "--no-progress", action="store_true", help="no progress bar (on stderr) while checking"
    )
    add_allow_large(check)
    check.set_defaults(handler=_check_planner)


def _check_planner(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from navsim.agents import resolve_agent
    from navsim.config import Scenario
    from navsim.kernels import CHECK_MODULES, announce, drop_stale
    from navsim.planner import check
    from navsim.planner.check import space  # noqa: F401 (its kernels, for drop_stale)

    drop_stale()  # before any kernel loads: none made from other sources
    scenario = Scenario()
    check_work("check-planner", scenario, args.objects, workers=1, allow=args.allow_large)
    try:
        check.load_ompl()
    except check.OmplMissingError as exc:
        raise UsageError(f"navsim check-planner: {exc}") from None
    try:
        resolve_agent(args.agent)
    except ValueError as exc:
        raise UsageError(f"navsim check-planner: --agent: {exc}") from None
    seeds = range(args.seed, args.seed + args.worlds)
    settings = {
        "agent": args.agent,
        "planner": args.planner,
        "time_limit_s": args.time_limit,
        "worlds": args.worlds,
        "seeds": [seeds.start, seeds.stop - 1],
        "objects": list(args.objects),
    }
    if not args.json:
        print(
            f"check-planner: {args.agent}'s belief, OMPL {args.planner} {args.time_limit:g} s, "
            f"{args.worlds} worlds per N (seeds {seeds.start}..{seeds.stop - 1})"
        )
        print(_HEADER, flush=True)
    announce(CHECK_MODULES)
    summaries, queries = [], []
    for n in args.objects:
        bar = tqdm(
            total=args.worlds, desc=f"N={n}: worlds", unit="world", file=sys.stderr,
            leave=False, disable=args.no_progress, dynamic_ncols=True,
        )  # fmt: skip
        with bar:
            checks = check.check_worlds(
                scenario, n, seeds, agent=args.agent, planner=args.planner,
                time_limit_s=args.time_limit, on_world=lambda _seed, bar=bar: bar.update(1),
            )  # fmt: skip
        summary = check.summarize(n, checks)
        summaries.append(summary)
        queries.extend(checks)
        if not args.json:
            print(format_row(summary), flush=True)
    if not args.json:
        print(_LEGEND)
    failures = [q for q in queries if q.astar_valid is False or q.verdict == "disagree"]
    if args.json:
        document = {
            "settings": settings,
            "summaries": [s.to_dict() for s in summaries],
            "queries": [q.to_dict() for q in queries],
            "failed": bool(failures),
        }
        print(json.dumps(document))
    elif failures:
        listed = ", ".join(
            f"N={q.n_objects} seed={q.seed} "
            f"({'A* path invalid' if q.astar_valid is False else 'A* missed a path'})"
            for q in failures[:10]
        )
        print(f"FAIL: {len(failures)} queries: {listed}")
    else:
        print("PASS: every A* path is valid under OMPL's checker; no disagreement")
    return EXIT_FAILED if failures else 0


_COLUMNS = (
    ("N", 5),
    ("both", 5),
    ("neither", 7),
    ("consv", 5),
    ("(goal)", 6),
    ("disagr", 6),
    ("unkn", 4),
    ("inside", 6),
    ("agree", 6),
    ("A*bad", 7),
    ("escape", 6),
    ("A*/OMPL q25", 11),
    ("q50", 6),
    ("q75", 6),
    ("w/o margin q50", 14),
)
_LEGEND = (
    "consv: A* no path, OMPL one in F but none in F_2m (the voxel margin); (goal): of those, "
    "goal voxel blocked; unkn: OMPL none, no proof; inside: start or goal in a believed sphere; "
    "agree = (both + neither) / decided; ratios: A* length / OMPL length over 'both'; "
    "w/o margin: A* / OMPL in F_m"
)
_HEADER = " ".join(f"{name:>{width}}" for name, width in _COLUMNS)


def format_row(summary) -> str:
    """One table line for a `CheckSummary` (ratios: A* length / OMPL length)."""

    def number(value: float) -> str:
        return "-" if not math.isfinite(value) else f"{value:.3f}"

    c = summary.counts
    q1, q2, q3 = summary.ratio_quartiles
    cells = (
        summary.n_objects,
        c["both"],
        c["neither"],
        c["conservative"],
        f"({summary.conservative_goal_voxel})",
        c["disagree"],
        c["unknown"],
        c["endpoint_inside"],
        number(summary.agreement),
        f"{summary.astar_invalid}/{summary.astar_paths}",
        summary.escapes,
        number(q1),
        number(q2),
        number(q3),
        number(summary.ratio_m_quartiles[1]),
    )
    return " ".join(f"{cell!s:>{width}}" for cell, (_, width) in zip(cells, _COLUMNS, strict=True))
