"""A sweep folder read back: its episodes, their summary and what its manifest says.

The one way every table, figure and report reads a results store, in the agent order the
stored scenario declares (then the agents ``navsim sweep --agents`` added).
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from navsim.study.report import summarize
from navsim.study.store import ResultStore


@dataclass
class SweepData:
    """A sweep's store read back: episodes, the summary and what the manifest says."""

    episodes: pd.DataFrame
    summary: pd.DataFrame
    manifest: dict[str, str]
    agents: list[str] | None = None
    baseline: str | None = None
    labels: dict[str, str] = field(default_factory=dict)


def scenario_order(scenario_text: str) -> tuple[list[str] | None, str | None]:
    """The agent order and relative-time baseline a stored scenario text declares.

    Returns:
        (agents in file order, baseline agent); (None, None) for text that is not TOML.
    """
    try:
        data = tomllib.loads(scenario_text)
    except tomllib.TOMLDecodeError:
        return None, None
    agents = list(data.get("agents", {})) or None
    default = "oracle" if agents and "oracle" in agents else None
    return agents, data.get("sweep", {}).get("baseline", default)


def added_agents(manifest: dict[str, str]) -> list[str]:
    """The agents ``navsim sweep --agents`` added to the scenario's own, in the order given."""
    try:
        added = json.loads(manifest.get("added_agents") or "{}")
    except json.JSONDecodeError:
        return []
    return list(added) if isinstance(added, dict) else []


def model_labels(episodes: pd.DataFrame) -> dict[str, str]:
    """Legend text per agent: its name, with its perception model where the two differ."""
    if episodes.empty or "model" not in episodes:
        return {}
    labels = {}
    for agent, models in episodes.groupby("agent")["model"]:
        names = sorted({m for m in models if isinstance(m, str)})
        labels[agent] = agent if names in ([], [agent]) else f"{agent} ({', '.join(names)})"
    return labels


def read_sweep(out_folder: str | Path) -> SweepData:
    """Read a sweep folder's store and summarize it in the scenario's agent order.

    Raises:
        FileNotFoundError: where the folder holds no results store.
    """
    store = ResultStore(out_folder)
    try:
        manifest = store.manifest()
        episodes = store.episodes()
    finally:
        store.close()
    agents, baseline = scenario_order(manifest.get("scenario_text", ""))
    if agents is not None:  # then the agents `--agents` added, in the order given
        agents += [a for a in added_agents(manifest) if a not in agents]
    if agents is not None and len(episodes):
        stored = set(episodes["agent"])
        agents = [a for a in agents if a in stored] + sorted(stored - set(agents))
    summary = summarize(episodes, agents=agents or None, baseline=baseline)
    return SweepData(episodes, summary, manifest, agents, baseline, model_labels(episodes))
