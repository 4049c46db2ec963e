"""What every ``navsim`` subcommand shares: the usage error, exit codes, argument types.

Each argument type rejects bad input in one line; a ``UsageError`` is printed as one line and
ends the command with ``EXIT_USAGE``.
"""

from __future__ import annotations

import argparse
import math

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


class UsageError(Exception):
    """Bad input from the user: printed as one line, exit code 2."""


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and raise instead of exiting."""

    def error(self, message: str) -> None:  # noqa: D102
        raise UsageError(f"{self.prog}: {message}")


def check_output(check, *args) -> object:
    """Run an output check of ``navsim.cli.outputs``; its refusal becomes a UsageError."""
    from navsim.cli.outputs import OutputError

    try:
        return check(*args)
    except OutputError as exc:
        raise UsageError(str(exc)) from None


def add_allow_large(parser: argparse.ArgumentParser) -> None:
    """The ``--allow-large`` flag of every command that flies episodes (``check_work``)."""
    parser.add_argument(
        "--allow-large",
        action="store_true",
        help="start even where the planner grid, N or the memory needed exceeds the checks",
    )


def check_work(
    command: str, scenario, objects, *, workers: int, allow: bool, source: object = None
) -> None:
    """Refuse, in one line, worlds that cannot be drawn and work too large to start.

    Every command that flies episodes calls it before any work starts, with the N values it
    will fly and the episodes that run at the same time. An N whose objects no draw can place
    (``navsim.world.placement_problem``) is always refused; work too large for the checks of
    ``navsim.study.budget`` unless ``allow``. ``source`` names the scenario in the message
    (its file; default its name).
    """
    from navsim.world import placement_problem

    drawn = [scenario.world.drawn(n) for n in objects]  # world.objects_scale: N x scale
    for n in sorted(set(drawn)):
        problem = placement_problem(scenario.world, scenario.scoring, n,
                                    drone_radius_m=scenario.drone.radius_m)  # fmt: skip
        if problem is not None:
            raise UsageError(f"navsim {command}: {source or scenario.name}: {problem} (N = {n})")
    if allow:
        return
    from navsim.study.budget import work_problem

    problem = work_problem(scenario, drawn, workers=workers)
    if problem is not None:
        raise UsageError(f"navsim {command}: {problem}")


def non_negative_int(text: str) -> int:
    """An integer >= 0 (seeds, object counts)."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1 (job counts, seed counts, frames)."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0 (seconds, priors)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return value


def int_list(text: str) -> list[int]:
    """Comma-separated integers >= 0, e.g. ``15,30,60``."""
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        values = []
    if not values or any(v < 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated integers >= 0, got {text!r}")
    return values


def scenario_and_agent(command: str, scenario_file: str | None, ref: str) -> tuple:
    """The scenario of ``--scenario`` (default: the built-in one), its file, and ``--agent``.

    ``ref`` is an agent of the scenario file or a perception model (name or path); the agent's
    model must cover the sensing range. Returns (scenario, the loaded file or None, agent).

    Raises:
        UsageError: ``COMMAND: ...`` for a bad file, agent or model (a model file's every
            problem on a line of its own).
    """
    from navsim.agents import resolve_agent
    from navsim.config import Scenario
    from navsim.perception.model import range_coverage_problem

    scenario, spec, agents = Scenario(), None, {}
    if scenario_file:
        from navsim.study.scenario import ScenarioError, load_scenario

        try:
            spec = load_scenario(scenario_file)
        except ScenarioError as exc:
            raise UsageError(f"{command}: {exc}") from None
        scenario, agents = spec.scenario, spec.agents
    try:
        agent = agents.get(ref) or resolve_agent(ref)
    except ValueError as exc:
        raise UsageError(f"{command}: --agent: {exc}") from None  # a line per problem
    sensor = scenario.perception if agent.perception is None else agent.perception
    problem = range_coverage_problem(agent.model, sensor.range_m)
    if problem is not None:
        raise UsageError(f"{command}: --agent: {problem}")
    return scenario, spec, agent
