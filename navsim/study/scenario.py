"""Scenario files: every parameter of a study in one strict TOML file.

A scenario file has the sections of ``navsim.config`` (``[world]``, ``[drone]``,
``[perception]``, ``[planner]``, ``[scoring]``), each optional and holding only the fields it
changes, plus the study itself:

    name = "paper"
    [sweep]
    objects = [15, 30, 60]      # N values
    seeds = 40                  # seeds 0 .. seeds-1
    baseline = "oracle"         # agent for the paired relative-time figure
    compare_to = "mine"         # optional: also compare every agent against these (a name or
                                # a list); the baseline is always a reference
    compare_pairs = [["a", "b"]]  # optional: and these pairs, b against a
    [agents]                    # agent name -> perception model (shipped name or path)
    oracle = "oracle"
    mine = "models/mine.toml"   # relative to this file

Unknown keys, values of the wrong type and values outside a field's domain (``navsim.config``)
are errors that name the file and the field; so are a ``name`` or an agent name that breaks the
rule of model names (letters, digits, ``.``, ``_``, ``-``, starting with a letter or digit).
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
import types
import typing
from dataclasses import MISSING, dataclass, field, fields, is_dataclass, replace
from importlib import resources
from pathlib import Path

from navsim.agents import Agent
from navsim.config import (
    HASH_OMIT_AT_DEFAULT,
    DroneConfig,
    PerceptionConfig,
    PlannerConfig,
    Scenario,
    ScoringConfig,
    WorldConfig,
    name_problem,
)
from navsim.perception.files import ModelFileError, parse_detection_table
from navsim.perception.library import UnknownModelError, is_path, resolve_model
from navsim.perception.model import range_coverage_problem

SCENARIO_DIR = Path(str(resources.files("navsim.scenarios")))
"""The shipped scenarios: the package data ``navsim.scenarios`` (the repository's ``scenarios/``,
installed with navsim by a wheel, ``pip install .`` or an editable install)."""

DEFAULT_SCENARIO = SCENARIO_DIR / "paper.toml"

SECTIONS: dict[str, type] = {
    "world": WorldConfig,
    "drone": DroneConfig,
    "perception": PerceptionConfig,
    "planner": PlannerConfig,
    "scoring": ScoringConfig,
}
TOP_LEVEL = {"name", "description", "sweep", "agents", *SECTIONS}
SWEEP_KEYS = {"objects", "seeds", "baseline", "compare_to", "compare_pairs"}
AGENT_KEYS = ("model", "perception", "detection")
"""Keys of an agent given as a table: its model, and optionally its own sensor."""


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message is one line naming file and field."""


@dataclass(frozen=True)
class ScenarioFile:
    """A loaded scenario file.

    Attributes:
        path: the file.
        text: its exact contents (stored with the results).
        scenario: the simulation parameters.
        agents: agent name -> perception model, in file order (all the file defines).
        run_agents: the agents a sweep runs (all, or an ``--agents`` subset), in order.
        objects: the N values of the sweep.
        seeds: number of seeds (0 .. seeds-1).
        baseline: the agent that relative times are measured against, or None.
        compare_to: agents that every agent is compared against besides the baseline
            (``navsim.study.compare``), in file order.
        compare_pairs: (A, B) pairs compared as well, B against A.
        added_agents: agents that ``--agents`` added to the file's own (name -> the model
            reference as given); they are in ``agents`` and in the content hash too.
    """

    path: Path
    text: str
    scenario: Scenario
    agents: dict[str, Agent]
    run_agents: tuple[str, ...]
    objects: tuple[int, ...]
    seeds: int
    baseline: str | None
    compare_to: tuple[str, ...] = ()
    compare_pairs: tuple[tuple[str, str], ...] = ()
    added_agents: dict[str, str] = field(default_factory=dict)

    @property
    def content_hash(self) -> str:
        """SHA-256 of everything that decides an episode's outcome.

        Covers every simulation parameter and every agent's model (labels, matrix, counts,
        policy, sampling), not the grid of N and seeds, so a sweep can be extended in place.
        """
        payload = {
            "scenario": _plain(self.scenario),
            "agents": {name: _model_identity(agent) for name, agent in self.agents.items()},
        }
        text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def load_scenario(path: str | Path) -> ScenarioFile:
    """Read and validate a scenario file.

    Raises:
        ScenarioError: one line, ``FILE: FIELD: problem``.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"{path}: cannot read: not UTF-8 text") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None

    def fail(field: str, problem: str) -> typing.NoReturn:
        raise ScenarioError(f"{path}: {field}: {problem}")

    for key in data:
        if key not in TOP_LEVEL:
            fail(key, f"unknown key (expected one of {', '.join(sorted(TOP_LEVEL))})")
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name:
        fail("name", f"expected a non-empty string, got {name!r}")
    problem = name_problem(name)
    if problem is not None:
        stem = "" if "name" in data else " (the file's stem: the file gives no name)"
        fail("name", f"name {problem}{stem}")
    if not isinstance(data.get("description", ""), str):
        fail("description", "expected a string")

    sections = {}
    for section, cls in SECTIONS.items():
        table = data.get(section, {})
        if not isinstance(table, dict):
            fail(section, "expected a table")
        sections[section] = _build(cls, table, section, fail)
    try:
        scenario = Scenario(name=name, **sections)
        scenario.drone.substeps  # noqa: B018 - raises on a timestep that does not divide dt
    except ValueError as exc:
        fail(_field_of(str(exc)), str(exc))

    sweep = data.get("sweep", {})
    if not isinstance(sweep, dict):
        fail("sweep", "expected a table")
    for key in sweep:
        if key not in SWEEP_KEYS:
            fail(f"sweep.{key}", f"unknown key (expected one of {', '.join(sorted(SWEEP_KEYS))})")
    objects = sweep.get("objects", [15, 30, 60])
    problem = _grid_problem(objects, sweep.get("seeds", 10))
    if problem is not None:
        fail(f"sweep.{problem[0]}", problem[1])
    seeds = sweep.get("seeds", 10)

    agent_table = data.get("agents")
    if not isinstance(agent_table, dict) or not agent_table:
        fail("agents", "expected a table of agent name = perception model (name or path)")
    agents = {}
    for agent_name, entry in agent_table.items():
        problem = name_problem(agent_name)
        if problem is not None:
            fail(f"agents.{agent_name}", f"an agent's name {problem}")
        agents[agent_name] = _agent(
            path, agent_name, entry, data.get("perception", {}), scenario.perception, fail
        )
    baseline = sweep.get("baseline", "oracle" if "oracle" in agents else None)
    if baseline is not None and baseline not in agents:
        fail(
            "sweep.baseline", f"expected one of the agents ({', '.join(agents)}), got {baseline!r}"
        )
    compare_to, pairs = _references(sweep, agents, fail)
    return ScenarioFile(
        path=path,
        text=text,
        scenario=scenario,
        agents=agents,
        run_agents=tuple(agents),
        objects=tuple(int(n) for n in objects),
        seeds=int(seeds),
        baseline=baseline,
        compare_to=compare_to,
        compare_pairs=pairs,
    )


def _references(
    sweep: dict, agents: dict, fail
) -> tuple[tuple[str, ...], tuple[tuple[str, str], ...]]:
    """The ``[sweep] compare_to`` agents and ``compare_pairs``, checked against the agents."""
    compare_to = sweep.get("compare_to", [])
    if isinstance(compare_to, str):
        compare_to = [compare_to]
    if not isinstance(compare_to, list) or not all(isinstance(a, str) for a in compare_to):
        fail("sweep.compare_to", f"expected an agent name or a list of them, got {compare_to!r}")
    unknown = [a for a in compare_to if a not in agents]
    if unknown or len(set(compare_to)) != len(compare_to):
        fail(
            "sweep.compare_to",
            f"expected distinct agents of the file ({', '.join(agents)}), got {compare_to!r}",
        )
    pairs = sweep.get("compare_pairs", [])
    shape = "a list of [A, B] pairs of two different agents of the file"
    if not isinstance(pairs, list):
        fail("sweep.compare_pairs", f"expected {shape}, got {pairs!r}")
    for pair in pairs:
        if (
            not isinstance(pair, list)
            or len(pair) != 2
            or not all(isinstance(a, str) and a in agents for a in pair)
            or pair[0] == pair[1]
        ):
            fail("sweep.compare_pairs", f"expected {shape} ({', '.join(agents)}), got {pair!r}")
    return tuple(compare_to), tuple((a, b) for a, b in pairs)


def _agent(
    path: Path,
    name: str,
    entry: object,
    perception: dict,
    scenario_sensor: PerceptionConfig,
    fail,
) -> Agent:
    """One ``[agents]`` entry: a model reference, or a table with the agent's own sensor.

    The table form is ``{ model = REF, perception = {...}, detection = {...} }``: ``perception``
    overrides fields of the scenario's [perception] for this agent only, and ``detection``
    replaces the model's [detection] table (same format). Both are optional.
    """
    field = f"agents.{name}"
    overrides: dict = {}
    if isinstance(entry, dict):
        for key in entry:
            if key not in AGENT_KEYS:
                fail(f"{field}.{key}", f"unknown key (expected one of {', '.join(AGENT_KEYS)})")
        overrides, entry = entry, entry.get("model")
        field_of_model = f"{field}.model"
    else:
        field_of_model = field
    if not isinstance(entry, str) or not entry:
        fail(field_of_model, f"expected a model name or path, got {entry!r}")
    ref = entry
    if is_path(ref) and not Path(ref).is_absolute():
        ref = str(path.parent / ref)
    try:
        model = resolve_model(ref)
    except ValueError as exc:
        fail(field_of_model, str(exc).splitlines()[0])
    if "detection" in overrides:
        try:
            detection, edges = parse_detection_table(
                overrides["detection"], label=str(path), prefix=f"{field}."
            )
        except ModelFileError as exc:
            raise ScenarioError(exc.messages[0]) from None
        model = replace(model, detection=detection, detection_bins_m=edges)
    sensor = None
    if "perception" in overrides:
        table = overrides["perception"]
        if not isinstance(table, dict):
            fail(f"{field}.perception", "expected a table of [perception] fields")
        prefix = f"{field}.perception"

        def fail_here(where: str, problem: str) -> typing.NoReturn:
            fail(prefix + where.removeprefix("perception"), problem)

        sensor = _build(PerceptionConfig, {**perception, **table}, "perception", fail_here)
    agent = Agent(name=name, model=model, perception=sensor)
    problem = range_coverage_problem(model, (sensor or scenario_sensor).range_m)
    if problem is not None:
        fail(field, problem)
    return agent


def with_overrides(
    spec: ScenarioFile,
    *,
    agents: list[str] | None = None,
    objects: list[int] | None = None,
    seeds: int | None = None,
) -> ScenarioFile:
    """The same scenario on a narrower or wider grid (``--agents``, ``--objects``, ``--seeds``).

    Each ``agents`` entry is an agent of the scenario, which is selected, or a perception model
    (a name, or a path relative to the working directory), which is added as an agent named
    after the model: its name keys its random streams, exactly as a scenario agent's does.

    Raises:
        ScenarioError: for an entry that is neither, or an added model whose name is already
            another agent of the scenario.
    """
    run_agents, all_agents, added = spec.run_agents, spec.agents, dict(spec.added_agents)
    if agents is not None:
        if not agents or not all(agents) or len(set(agents)) != len(agents):
            raise ScenarioError(f"--agents: expected one or more distinct names, got {agents!r}")
        all_agents, run_agents = dict(spec.agents), []
        for ref in agents:
            if ref not in all_agents:
                agent = _added_agent(spec, ref)
                if agent.name in all_agents:
                    raise ScenarioError(
                        f"--agents: {ref} is the model {agent.name!r}, which is already the "
                        f"name of an agent of {spec.path}: refer to that agent by its name"
                    )
                all_agents[agent.name] = agent
                added[agent.name] = ref
                ref = agent.name
            if ref in run_agents:
                raise ScenarioError(f"--agents: {ref!r} is named twice")
            run_agents.append(ref)
        run_agents = tuple(run_agents)
    problem = _grid_problem(
        list(objects) if objects is not None else list(spec.objects),
        seeds if seeds is not None else spec.seeds,
    )
    if problem is not None:
        raise ScenarioError(f"--{problem[0]}: {problem[1]}")
    return replace(
        spec,
        agents=all_agents,
        run_agents=run_agents,
        objects=tuple(objects) if objects is not None else spec.objects,
        seeds=seeds if seeds is not None else spec.seeds,
        added_agents=added,
    )


def _added_agent(spec: ScenarioFile, ref: str) -> Agent:
    """The agent ``--agents`` adds for the model ``ref`` (a name or a path)."""
    try:
        model = resolve_model(ref)
    except UnknownModelError:
        raise ScenarioError(
            f"--agents: {ref!r} is neither an agent of {spec.path} (its agents: "
            f"{', '.join(spec.agents)}) nor a perception model (navsim perception list; or a "
            "path to a .toml model file)"
        ) from None
    except ValueError as exc:
        raise ScenarioError(f"--agents: {str(exc).splitlines()[0]}") from None
    problem = range_coverage_problem(model, spec.scenario.perception.range_m)
    if problem is not None:
        raise ScenarioError(f"--agents: {ref}: {problem}")
    return Agent(name=model.name, model=model)


def _build(cls: type, table: dict, section: str, fail) -> object:
    known = {f.name: f for f in fields(cls)}
    hints = typing.get_type_hints(cls)
    values = {}
    for key, value in table.items():
        if key not in known:
            fail(f"{section}.{key}", f"unknown key (expected one of {', '.join(known)})")
        values[key] = _coerce(value, hints[key], f"{section}.{key}", fail)
    missing = [
        f.name for f in known.values() if f.default is MISSING and f.default_factory is MISSING
    ]
    for key in missing:
        if key not in values:
            fail(f"{section}.{key}", "required")
    try:
        return cls(**values)
    except ValueError as exc:
        fail(_field_of(str(exc), section), str(exc))


def _coerce(value: object, hint: object, field: str, fail) -> object:
    origin = typing.get_origin(hint)
    if hint is bool:
        if not isinstance(value, bool):
            fail(field, f"expected true or false, got {value!r}")
        return value
    if hint is int:
        if not _is_int(value):
            fail(field, f"expected an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            fail(field, f"expected a number, got {value!r}")
        try:
            number = float(value)
        except OverflowError:
            fail(field, "expected a number, got an integer beyond every float (about 1.8e308)")
        if math.isnan(number):
            fail(field, f"expected a number, got {value!r}")
        return number
    if hint is str:
        if not isinstance(value, str):
            fail(field, f"expected a string, got {value!r}")
        return value
    if origin is tuple and typing.get_args(hint)[-1] is Ellipsis:
        if not isinstance(value, list):
            fail(field, f"expected a list of numbers, got {value!r}")
        return tuple(_coerce(v, typing.get_args(hint)[0], field, fail) for v in value)
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, list) or len(value) != len(args):
            fail(field, f"expected a list of {len(args)} numbers, got {value!r}")
        return tuple(_coerce(v, a, field, fail) for v, a in zip(value, args))
    if origin in (typing.Union, types.UnionType):
        for arg in typing.get_args(hint):
            if arg is type(None):
                continue
            return _coerce(value, arg, field, fail)
    fail(field, f"unsupported value {value!r}")


def _grid_problem(objects: object, seeds: object) -> tuple[str, str] | None:
    """(field, problem) for an invalid N list or seed count, else None.

    N values must be distinct: a repeated N would run (and count) its episodes twice.
    """
    if (
        not isinstance(objects, list)
        or not objects
        or not all(_is_int(n) and n >= 0 for n in objects)
    ):
        return "objects", f"expected a non-empty list of integers >= 0, got {objects!r}"
    if len(set(objects)) != len(objects):
        return "objects", f"expected distinct N values, got {objects!r}"
    if not _is_int(seeds) or seeds < 1:
        return "seeds", f"expected an integer >= 1, got {seeds!r}"
    return None


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _field_of(message: str, section: str | None = None) -> str:
    """The ``section.field`` a config ValueError names, e.g. 'drone.dt_s'."""
    for word in message.replace("=", " ").split():
        if "." in word and word.split(".")[0] in SECTIONS:
            return word.rstrip(":,")
    return section or "scenario"


def _plain(obj: object) -> object:
    """Nested plain data of a config; opt-in fields at their default are left out.

    Such a field (``HASH_OMIT_AT_DEFAULT``) at its default simulates exactly what the code did
    before the field existed, so leaving it out keeps the content hash, and the stores keyed
    by it, of every scenario that does not use it.
    """
    if is_dataclass(obj):
        return {
            f.name: _plain(getattr(obj, f.name))
            for f in fields(obj)
            if not (f.metadata.get(HASH_OMIT_AT_DEFAULT) and getattr(obj, f.name) == f.default)
        }
    if isinstance(obj, tuple | list):
        return [_plain(v) for v in obj]
    return obj


def _model_identity(agent: Agent) -> dict:
    """What of a model decides its episodes; the opt-in sensing tables only where present."""
    model = agent.model
    identity = {
        "labels": list(model.labels),
        "matrix": model.matrix.tolist(),
        "counts": None if model.counts is None else model.counts.tolist(),
        "clearance_m": list(model.clearance_m),
        "sample": getattr(model, "sample", "fixed"),
        "prior": getattr(model, "prior", None),
    }
    if model.detection is not None:
        identity["detection"] = model.detection.tolist()
        identity["detection_bins_m"] = model.detection_bins_m
    if model.range_matrices is not None:
        identity["range_matrices"] = model.range_matrices.tolist()
        identity["range_bins_m"] = model.range_bins_m
    if agent.perception is not None:
        identity["perception"] = _plain(agent.perception)
    return identity
