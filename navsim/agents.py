"""Agents: a name, the perception model it sees through, and that model's label policy."""

from __future__ import annotations

from dataclasses import dataclass

from navsim.config import PerceptionConfig
from navsim.perception.library import UnknownModelError, resolve_model
from navsim.perception.model import PerceptionModel


@dataclass(frozen=True)
class Agent:
    """An agent of a study: its name keys its random streams, its model sets what it sees.

    Attributes:
        name: keys the agent's random streams.
        model: the perception model and label policy.
        perception: the agent's own sensor (field of view, occlusion, ...) where a scenario
            gives it one; None: the scenario's ``[perception]``.
    """

    name: str
    model: PerceptionModel
    perception: PerceptionConfig | None = None


def resolve_agent(name: str) -> Agent:
    """The agent seeing through the perception model ``name``: a model name or a ``.toml`` path.

    Names are the shipped models (``scenarios/perception``), the built-in ``oracle`` and the
    user models (``navsim.perception.library``). The agent is named after the model, so a file
    and its copy under another path fly identical episodes.

    Raises:
        ValueError: for an unknown name, listing the known ones; ``ModelFileError`` (a
            ValueError) for a file that is missing or invalid, one line per problem.
    """
    try:
        model = resolve_model(name)
    except UnknownModelError as exc:
        known = ", ".join(exc.known)
        raise ValueError(
            f"unknown agent {name!r} (known: {known}; or a path to a .toml model file)"
        ) from None
    return Agent(name=model.name, model=model)
