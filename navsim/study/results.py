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
from navsim.study.scenario import BASE_VARIANT
from navsim.study.store import ResultStore, manifest_variants


@dataclass
class SweepData:
    """A sweep's store read back: episodes, the summary and what the manifest says.

    For a sweep with ``[sweep.vary]`` variants, ``episodes`` and ``summary`` are the base
    scenario's (what every table and figure of a plain sweep shows), and ``all_episodes`` and
    ``variant_summary`` hold every variant, with a ``variant`` column (``base`` first, then the
    variants in the order stored) and one column per varied field holding its value. Without
    variants, ``all_episodes`` is ``episodes`` and ``variant_summary`` is ``summary``.
    """

    episodes: pd.DataFrame
    summary: pd.DataFrame
    manifest: dict[str, str]
    agents: list[str] | None = None
    baseline: str | None = None
    labels: dict[str, str] = field(default_factory=dict)
    all_episodes: pd.DataFrame | None = None
    variant_summary: pd.DataFrame | None = None
    variants: list[str] = field(default_factory=lambda: [BASE_VARIANT])

    def __post_init__(self) -> None:
        if self.all_episodes is None:
            self.all_episodes = self.episodes
        if self.variant_summary is None:
            self.variant_summary = self.summary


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
    variants = manifest_variants(manifest)
    if not variants:
        summary = summarize(episodes, agents=agents or None, baseline=baseline)
        return SweepData(episodes, summary, manifest, agents, baseline, model_labels(episodes))
    every = label_variants(episodes, manifest)
    names = list(dict.fromkeys(v["name"] for v in variants.values()))
    per_variant = []
    leading = list(every.columns[: _leading(every)])  # variant, then the varied fields
    for name in names:
        rows = every[every["variant"] == name]
        table = summarize(rows, agents=agents or None, baseline=baseline)
        if len(table):
            for column in reversed(leading):
                table.insert(0, column, rows[column].iloc[0])
        per_variant.append(table)
    base = every[every["variant"] == BASE_VARIANT].drop(columns=leading)
    base = base.reset_index(drop=True)
    summary = summarize(base, agents=agents or None, baseline=baseline)
    return SweepData(
        base, summary, manifest, agents, baseline, model_labels(every), every,
        pd.concat(per_variant, ignore_index=True), names,
    )  # fmt: skip


def label_variants(episodes: pd.DataFrame, manifest: dict[str, str]) -> pd.DataFrame:
    """``episodes`` with a leading ``variant`` column and one column per varied field.

    Rows are ordered by variant (base first, then in the manifest's order), then as given.
    """
    variants = manifest_variants(manifest)
    if not variants:
        return episodes
    fields = list(dict.fromkeys(k for v in variants.values() for k in v.get("values", {})))
    hashes = episodes["scenario_hash"]
    columns = {"variant": hashes.map({h: v["name"] for h, v in variants.items()})}
    for key in fields:
        values = {h: _cell(v.get("values", {}).get(key)) for h, v in variants.items()}
        columns[key] = hashes.map(values)
    labelled = pd.concat([pd.DataFrame(columns), episodes], axis=1)
    rank = {v["name"]: i for i, v in enumerate(variants.values())}
    order = labelled["variant"].map(rank).fillna(len(rank))
    return labelled.iloc[order.argsort(kind="stable")].reset_index(drop=True)


def _cell(value: object) -> object:
    """A varied field's value as a table cell: lists as their TOML text."""
    if isinstance(value, list):
        return "[" + ", ".join(str(v) for v in value) + "]"
    return value


def _leading(labelled: pd.DataFrame) -> int:
    """How many columns ``label_variants`` put before the store's own (variant + fields)."""
    return list(labelled.columns).index("scenario_hash")
