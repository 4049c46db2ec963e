"""``navsim estimate``: the probability of a rare event, by Monte Carlo or importance sampling.

Every user error is one line, exit 2, found before any episode flies (``navsim.study.estimate``
does the work). With ``--out`` the episodes are kept in ``OUT/estimate.sqlite`` and a rerun
reads them back, so an interrupted estimate resumes where it stopped.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from navsim.cli.argtypes import (
    UsageError,
    add_allow_large,
    check_output,
    check_work,
    non_negative_int,
    positive_float,
    positive_int,
    scenario_and_agent,
)

COMMAND = "navsim estimate"


def add_parser(subparsers) -> None:
    """Register ``estimate`` on the top-level subparsers."""
    from navsim.study.estimate import ELITE, EVENTS, FLOOR, METHODS, SMOOTHING

    parser = subparsers.add_parser(
        "estimate",
        help="the probability of a rare event (unsafe, collision, not completed), with fewer "
        "episodes by importance sampling",
        description=(
            "Estimate the probability that an agent's episode at N objects has an event, over "
            "worlds and perception drawn as a sweep draws them. mc: plain Monte Carlo (Wilson "
            "interval). is: episodes whose labels are drawn from --proposal (a model file of "
            "the same labels), each weighed by its exact likelihood ratio (normal interval of "
            "the weighted mean). ce: the cross-entropy method learns that proposal first, in "
            "rounds whose elite came closest to the event (for unsafe: the smallest margin to "
            "a true zone), then importance-samples with it. split: per seed, the flight whose "
            "every label is right and a random share of those with one mistake, each weighed "
            "by its exact probability (first-mistake splitting; --episodes counts seeds, every "
            "flight is counted in the episodes used). Prints the probability, its 95% "
            "interval, the episodes used, the effective sample size and how many plain Monte "
            "Carlo episodes the same interval would take."
        ),
    )
    parser.add_argument(
        "scenario", nargs="?", metavar="SCENARIO",
        help="scenario TOML whose parameters to fly (default: the built-in defaults, which are "
        "scenarios/paper.toml's)",
    )  # fmt: skip
    parser.add_argument(
        "--agent", required=True,
        help="agent of SCENARIO, or a perception model name or .toml path",
    )  # fmt: skip
    parser.add_argument("--objects", type=non_negative_int, required=True, help="N")
    parser.add_argument("--event", choices=EVENTS, required=True, help="the event")
    parser.add_argument("--method", choices=METHODS, default="mc", help="default: mc")
    parser.add_argument(
        "--proposal", metavar="MODEL", help="is: the proposal, a model of the agent's labels"
    )
    budget = parser.add_mutually_exclusive_group(required=True)
    budget.add_argument(
        "--episodes", type=positive_int,
        help="the estimate's own episodes (after ce's rounds); split: seeds, each flying its "
        "spine and the branches it picks",
    )  # fmt: skip
    budget.add_argument(
        "--until-rel-halfwidth", type=positive_float, metavar="R",
        help="fly batches until the 95%% half-width is at most R x the estimate "
        "(and an event was seen); with --max-episodes",
    )  # fmt: skip
    parser.add_argument(
        "--max-episodes", type=positive_int, default=20_000,
        help="the most episodes of the estimate's own under --until-rel-halfwidth "
        "(default: 20000)",
    )  # fmt: skip
    parser.add_argument(
        "--within", type=positive_float, metavar="METRES", default=math.inf,
        help="tilt only the draws of objects this close to the drone (default: every draw)",
    )  # fmt: skip
    parser.add_argument(
        "--once", action="store_true",
        help="tilt only until the first tilted draw that errs (a miss or a mislabel), then draw "
        "from the model",
    )  # fmt: skip
    parser.add_argument(
        "--defensive", type=_share, default=0.0, metavar="D",
        help="draw each episode from D x the model + (1 - D) x the proposal, which bounds every "
        "weight by 1 / D (default: 0, the proposal alone)",
    )  # fmt: skip
    parser.add_argument("--rounds", type=positive_int, default=5, help="ce: most rounds (5)")
    parser.add_argument(
        "--round-episodes", type=positive_int, default=200, help="ce: episodes per round (200)"
    )
    parser.add_argument(
        "--elite", type=_fraction, default=ELITE, help=f"ce: elite fraction ({ELITE})"
    )
    parser.add_argument(
        "--smoothing", type=_fraction, default=SMOOTHING,
        help=f"ce: the new proposal's weight in the next ({SMOOTHING})",
    )  # fmt: skip
    parser.add_argument(
        "--floor", type=_fraction, default=FLOOR,
        help=f"ce: keep the proposal at least this fraction of the model's probability ({FLOOR})",
    )  # fmt: skip
    parser.add_argument(
        "--first-seed", type=non_negative_int, default=0,
        help="the first episode seed (default: 0); seeds, and so worlds, follow on from it",
    )  # fmt: skip
    parser.add_argument("--jobs", type=positive_int, default=1, help="worker processes (1)")
    parser.add_argument(
        "--out", metavar="FOLDER", help="keep the episodes in FOLDER/estimate.sqlite (resumes)"
    )
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")
    add_allow_large(parser)
    parser.set_defaults(handler=_estimate)


def _in_unit(*, zero: bool, one: bool):
    """An argument type: a number in the unit interval, with or without its ends."""
    words = f"{'[' if zero else '('}0, 1{']' if one else ')'}"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not ((0 <= value if zero else 0 < value) and (value <= 1 if one else value < 1)):
            raise argparse.ArgumentTypeError(f"expected a number in {words}, got {text!r}")
        return value

    return parse


_fraction = _in_unit(zero=False, one=True)
_share = _in_unit(zero=True, one=False)


def _estimate(args: argparse.Namespace) -> int:
    from navsim.agents import resolve_agent
    from navsim.perception.proposal import ProposalError, proposal_problem, tilt_for
    from navsim.study.estimate import EstimateStore, Runner, estimate, format_estimate
    from navsim.study.scenario import content_hash_of

    scenario, spec, agent = scenario_and_agent(COMMAND, args.scenario, args.agent)
    if spec is not None:
        identity = spec.content_hash
    else:
        identity = content_hash_of(scenario, {agent.name: agent})
    proposal = None
    if args.method == "is":
        if args.proposal is None:
            raise UsageError(f"{COMMAND}: --method is: expected --proposal MODEL")
        try:
            model = resolve_agent(args.proposal).model
        except ValueError as exc:
            raise UsageError(f"{COMMAND}: --proposal: {str(exc).splitlines()[0]}") from None
        try:
            proposal = tilt_for(agent.model, model, within_m=args.within, once=args.once)
        except ProposalError as exc:
            raise UsageError(f"{COMMAND}: --proposal: {args.proposal}: {exc}") from None
    elif args.proposal is not None:
        raise UsageError(f"{COMMAND}: --proposal: only with --method is")
    if args.method == "split":
        from navsim.study.estimate import split_problem

        problem = split_problem(agent.model)
        if problem is not None:
            raise UsageError(f"{COMMAND}: --agent: {problem}")
        for flag, value in (("--within", math.isfinite(args.within)), ("--once", args.once),
                            ("--defensive", args.defensive > 0)):  # fmt: skip
            if value:
                raise UsageError(f"{COMMAND}: {flag}: not with --method split (no proposal)")
    if args.method == "ce":
        problem = proposal_problem(agent.model, agent.model)
        if problem is not None:
            raise UsageError(f"{COMMAND}: --agent: {problem}")
        if agent.model.range_matrices is not None:
            raise UsageError(
                f"{COMMAND}: --method ce: the model {agent.model.name!r} has range-binned rows, "
                "which ce does not tilt; expected a model without, or --method is"
            )
    check_work("estimate", scenario, [args.objects], workers=args.jobs, allow=args.allow_large,
               source=args.scenario or "default scenario")  # fmt: skip
    store = None
    if args.out:
        from navsim.cli.outputs import check_output_folder

        out = check_output(check_output_folder, f"{COMMAND}: --out", args.out)
        out.mkdir(parents=True, exist_ok=True)
        store = EstimateStore(out)
    from navsim.kernels import announce

    announce()

    def progress(done: int) -> None:
        if not args.json:
            print(f"{COMMAND}: {done:,} episodes", file=sys.stderr, flush=True)

    runner = Runner(
        scenario, agent, args.objects, args.event, identity=identity, store=store,
        jobs=args.jobs, within_m=args.within, once=args.once, defensive=args.defensive,
        on_batch=progress,
    )  # fmt: skip
    try:
        result = estimate(
            runner, args.method, episodes=args.episodes,
            until_rel_halfwidth=args.until_rel_halfwidth, max_episodes=args.max_episodes,
            proposal=proposal, rounds=args.rounds, round_episodes=args.round_episodes,
            elite=args.elite, smoothing=args.smoothing, floor=args.floor,
            first_seed=args.first_seed,
        )  # fmt: skip
    finally:
        if store is not None:
            store.close()
    if args.json:
        print(json.dumps({"agent": agent.name, "objects": args.objects, **result.to_dict()}))
    else:
        print(format_estimate(result, agent=agent.name, n_objects=args.objects))
    return 0
