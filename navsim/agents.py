"""Agents: a name, the perception model it sees through, and that model's label policy."""

from __future__ import annotations

from dataclasses import dataclass

from navsim.perception.model import BUILTIN_MODELS, PerceptionModel


@dataclass(frozen=True)
class Agent:
    """An agent of a study: its name keys its random streams, its model sets what it sees."""

    name: str
    model: PerceptionModel


def resolve_agent(name: str) -> Agent:
    """The built-in agent called ``name``.

    Raises:
        ValueError: for an unknown name, listing the known ones.
    """
    factory = BUILTIN_MODELS.get(name)
    if factory is None:
        known = ", ".join(sorted(BUILTIN_MODELS))
        raise ValueError(f"unknown agent {name!r} (known: {known})")
    return Agent(name=name, model=factory())
