"""The ``navsim`` command: thin parsing around the library; every error is one line, exit 2."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

EXIT_USAGE = 2


class UsageError(Exception):
    """Bad input from the user: printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and raise instead of exiting."""

    def error(self, message: str) -> None:  # noqa: D102
        raise UsageError(f"{self.prog}: {message}")


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return value


def _add_run(subparsers) -> None:
    run = subparsers.add_parser(
        "run",
        help="fly one episode and print its record",
        description=(
            "Fly one episode: the world of (objects, seed) seen through the agent's confusion "
            "matrix, scored against the ground truth (completed, unsafe, safe mission, time)."
        ),
    )
    run.add_argument("--agent", default="oracle", help="agent / perception model (default: oracle)")
    run.add_argument(
        "--objects", type=_non_negative_int, default=60, help="number of objects N (default: 60)"
    )
    run.add_argument(
        "--seed", type=_non_negative_int, default=0, help="episode seed, an integer >= 0"
    )
    run.add_argument("--json", action="store_true", help="print the record as one JSON object")
    run.add_argument(
        "--trace", metavar="FILE", help="write per-control-step states, labels and plans (JSON)"
    )
    run.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    from navsim.agents import resolve_agent
    from navsim.config import Scenario
    from navsim.episode import Trace, run_episode

    try:
        agent = resolve_agent(args.agent)
    except ValueError as exc:
        raise UsageError(f"navsim run: --agent: {exc}") from None
    trace = Trace() if args.trace else None
    result = run_episode(Scenario(), agent, n_objects=args.objects, seed=args.seed, trace=trace)
    if trace is not None:
        trace.write(args.trace)
    if args.json:
        print(json.dumps(result.to_dict()))
    else:
        print(format_result(result.to_dict()))
    return 0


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
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``navsim`` console script; returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if getattr(args, "handler", None) is None:
            parser.print_help()
            return EXIT_USAGE
        return args.handler(args)
    except UsageError as exc:
        print(str(exc), file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
