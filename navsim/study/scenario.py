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

import copy
import hashlib
import itertools
import json
import tomllib
import typing
from dataclasses import dataclass, field, fields, is_dataclass, replace
from functools import cache, cached_property
from importlib import resources
from pathlib import Path

from navsim import schema
from navsim.agents import Agent
from navsim.config import (
    HASH_OMIT_AT_DEFAULT,
    NAME_PATTERN,
    DroneConfig,
    PerceptionConfig,
    PlannerConfig,
    Scenario,
    ScoringConfig,
    WorldConfig,
    name_problem,
)
from navsim.perception.files import ModelFileError, detection_schema, parse_detection_table
from navsim.perception.library import UnknownModelError, is_path, resolve_model
from navsim.perception.model import range_coverage_problem

SCENARIO_DIR = Path(str(resources.files("navsim.scenarios")))
"""The shipped scenarios: the package data ``navsim.scenarios`` (the repository's ``scenarios/``,
installed with navsim by a wheel, ``pip install .`` or an editable install)."""

DEFAULT_SCENARIO = SCENARIO_DIR / "paper.toml"
SCENARIO_SCHEMA_FILE = SCENARIO_DIR / "schemas" / "scenario.schema.json"
"""The shipped JSON Schema of scenario files (``scenario_schema()`` as text)."""

SECTIONS: dict[str, type] = {
    "world": WorldConfig,
    "drone": DroneConfig,
    "perception": PerceptionConfig,
    "planner": PlannerConfig,
    "scoring": ScoringConfig,
}
DEFAULT_OBJECTS = (15, 30, 60)
"""The N values of a scenario file whose [sweep] gives none."""
DEFAULT_SEEDS = 10
"""The seed count of a scenario file whose [sweep] gives none."""
BASE_VARIANT = "base"
"""The name of the scenario as its file gives it, among its ``[sweep.vary]`` variants."""
VARY_MODES = ("grid", "one-at-a-time")
"""How ``[sweep.vary]`` combines its keys: every combination, or one key at a time about the
base scenario (the other keys at the base's values)."""


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message is one line naming file and field."""


NAME_WORDS = "letters, digits, '.', '_' or '-', starting with a letter or digit"
NAME_REGEX = f"^{NAME_PATTERN.pattern}$"


def _field_schema(f, hint: object) -> dict:
    """The schema of one config field: its type from the hint, its range from its domain."""
    domain = f.metadata.get(schema.DOMAIN, schema.FINITE)
    default = f.default
    if hint is bool:
        node = {"type": "boolean", "description": "true or false"}
    elif hint is str:
        node = {"type": "string", **domain.keywords()}
    elif hint in (int, float):
        node = schema.number(domain, integer=hint is int)
    else:  # a tuple of numbers
        args = typing.get_args(hint)
        node = {"type": "array", "items": schema.number(domain)}
        if args[-1] is Ellipsis:
            node["description"] = f"a list of numbers, each {domain.words}"
        else:
            node.update(minItems=len(args), maxItems=len(args))
            node["description"] = f"a list of {len(args)} numbers, each {domain.words}"
        default = list(default)
    node["default"] = default
    return node


def section_schema(section: str) -> dict:
    """The schema of one scenario section (``[world]``, ``[drone]``, ...), from its dataclass."""
    cls = SECTIONS[section]
    hints = typing.get_type_hints(cls)
    properties = {f.name: _field_schema(f, hints[f.name]) for f in fields(cls)}
    return schema.table(properties, f"a table of [{section}] fields")


def _vary_schema() -> dict:
    """``[sweep.vary]``: per varied field a list of values (quoted or as nested tables)."""

    def values(node: dict) -> dict:
        return {
            "type": "array",
            "items": node,
            "minItems": 1,
            "uniqueItems": True,
            "description": f"a non-empty list of distinct values, each {node['description']}",
        }

    sections = {name: section_schema(name) for name in SECTIONS}
    flat = {
        f"{name}.{key}": node
        for name, section in sections.items()
        for key, node in section["properties"].items()
    }
    nested = {
        name: schema.table(
            {key: values(node) for key, node in section["properties"].items()},
            f"a table of {name} fields = [values]",
        )
        for name, section in sections.items()
    }
    one_each = {
        name: schema.table(section["properties"], f"a table of {name} fields = value")
        for name, section in sections.items()
    }
    together = schema.table(
        {
            "name": schema.string(f"a variant's name: {NAME_WORDS}", pattern=NAME_REGEX),
            **flat,
            **one_each,
        },
        "a variant that sets every field it names at once (one value each)",
        closed=True,
    )
    return schema.table(
        {
            "mode": {**schema.choice(VARY_MODES).keywords(), "type": "string", "default": "grid"},
            "together": {
                "type": "array",
                "items": together,
                "description": "[[sweep.vary.together]] tables",
            },
            **{key: values(node) for key, node in flat.items()},
            **nested,
        },
        'a table of "section.field" = [values]',
    )


def _agent_schema() -> dict:
    model = schema.string(
        "a perception model: a name (navsim perception list) or a path to a .toml model file "
        "(relative to the scenario file)"
    )
    own = schema.table(
        {
            "model": model,
            "perception": schema.table(
                section_schema("perception")["properties"],
                "a table of [perception] fields this agent flies with instead",
            ),
            "detection": detection_schema(),
        },
        "a table: model, and optionally the agent's own perception and detection",
        required=["model"],
    )
    return {
        "if": {"type": "object"},
        "then": own,
        "else": model,
        "description": "a perception model (name or path), or a table with model = ...",
    }


@cache
def scenario_schema() -> dict:
    """The JSON Schema (draft 7) of a scenario file, from the config dataclasses.

    It states every key, type and per-field range (``navsim.config``'s domains); what relates
    fields (start and goal inside the volume, an agent named by ``baseline`` existing, a model
    file existing) is checked by ``load_scenario`` after it.
    """
    agent_name = f"an agent's name: {NAME_WORDS}"
    agents = {
        "type": "array",
        "items": schema.string("an agent of the file"),
        "uniqueItems": True,
        "description": "a list of distinct agents of the file",
    }
    sweep = schema.table(
        {
            "objects": {
                "type": "array",
                "items": {"type": "integer", "minimum": 0, "description": "an integer >= 0"},
                "minItems": 1,
                "uniqueItems": True,
                "description": "a non-empty list of distinct integers >= 0 (the N values)",
                "default": list(DEFAULT_OBJECTS),
            },
            "seeds": {
                "type": "integer",
                "minimum": 1,
                "description": "an integer >= 1 (seeds 0 .. seeds-1)",
                "default": DEFAULT_SEEDS,
            },
            "baseline": schema.string("the agent relative times are measured against"),
            "compare_to": {
                "if": {"type": "string"},
                "then": schema.string("an agent name or a list of them"),
                "else": {**agents, "description": "an agent name or a list of them"},
                "description": "an agent name or a list of them",
            },
            "compare_pairs": {
                "type": "array",
                "items": {
                    **agents,
                    "minItems": 2,
                    "maxItems": 2,
                    "description": "a pair [A, B] of two different agents of the file",
                },
                "description": "a list of [A, B] pairs of two different agents of the file",
            },
            "vary": _vary_schema(),
        },
        "a table: objects, seeds, baseline, compare_to, compare_pairs, vary",
    )
    properties = {
        "name": schema.string(f"a name: {NAME_WORDS}", pattern=NAME_REGEX),
        "description": {"type": "string", "description": "a string"},
        **{name: section_schema(name) for name in SECTIONS},
        "sweep": sweep,
        "agents": {
            "type": "object",
            "minProperties": 1,
            "propertyNames": {"pattern": NAME_REGEX, "description": agent_name},
            "additionalProperties": _agent_schema(),
            "description": "a table of agent name = perception model (name or path)",
        },
    }
    node = schema.table(properties, "a navsim scenario file", required=["agents"])
    return {"$schema": schema.DRAFT, "title": "navsim scenario file", **node}


@dataclass(frozen=True)
class Variant:
    """The scenario with some fields changed: one entry of a ``[sweep.vary]`` grid.

    Attributes:
        name: ``BASE_VARIANT``, or what it changes, ``perception.range_m=20.0`` (several
            changes joined by ``,`` in the order of the grid's keys).
        changes: (dotted field, value) pairs it sets; empty for the base.
        values: every varied field's value in this variant (the base's where it sets none).
        scenario: the simulation parameters.
        agents: agent name -> agent, their own sensors rebuilt with the changed fields.
        content_hash: ``ScenarioFile.content_hash`` of this variant; rows of the variant are
            stored under it, so the base and its variants never mix in one folder.
    """

    name: str
    changes: tuple[tuple[str, object], ...]
    values: dict[str, object]
    scenario: Scenario
    agents: dict[str, Agent]
    content_hash: str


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
        vary: the ``[sweep.vary]`` grid (or ``--vary``): (dotted field, values) per key, in
            order; empty for a sweep of the scenario alone.
        vary_mode: one of ``VARY_MODES``.
        data: the parsed file, from which each variant is rebuilt and validated.
        vary_source: where ``vary`` came from, for messages: ``sweep.vary`` or ``--vary``.
        together: the ``[[sweep.vary.together]]`` variants: (name or None, (field, value)...)
            each, a variant that sets all its fields at once.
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
    vary: tuple[tuple[str, tuple[object, ...]], ...] = ()
    vary_mode: str = "grid"
    data: dict = field(default_factory=dict, compare=False, repr=False)
    vary_source: str = "sweep.vary"
    together: tuple[tuple[str | None, tuple[tuple[str, object], ...]], ...] = ()

    @property
    def varied(self) -> bool:
        """Whether the sweep has variants besides the base (``vary`` or ``together``)."""
        return bool(self.vary or self.together)

    @property
    def content_hash(self) -> str:
        """SHA-256 of everything that decides an episode's outcome.

        Covers every simulation parameter and every agent's model (labels, matrix, counts,
        policy, sampling), not the grid of N, seeds and variants, so a sweep can be extended in
        place; each variant has its own (``Variant.content_hash``).
        """
        return content_hash_of(self.scenario, self.agents)

    @cached_property
    def variants(self) -> tuple[Variant, ...]:
        """The base scenario, then every variant of ``vary`` that differs from all before it.

        A combination whose content hash equals the base's (it sets the base's own values)
        or an earlier variant's is that one and is not listed again.

        Built once per ``ScenarioFile`` (each variant re-reads the file's data and models);
        ``with_overrides`` makes a new one.

        Raises:
            ScenarioError: a value the scenario file would refuse, naming the key and value.
        """
        return _variants(self)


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
    spec = _parse(path, text, data)
    spec.variants  # noqa: B018 - every variant is validated when the file is read
    return spec


def _parse(path: Path, text: str, data: dict) -> ScenarioFile:
    """The scenario file of the parsed TOML ``data`` (``load_scenario`` without the reading)."""

    def fail(field: str, problem: str) -> typing.NoReturn:
        raise ScenarioError(f"{path}: {field}: {problem}")

    problems = schema.problems(data, scenario_schema())
    if problems:
        fail(*problems[0])
    name = data.get("name", path.stem)
    problem = name_problem(name)
    if problem is not None:  # the file's stem, which the schema cannot see
        fail("name", f"name {problem} (the file's stem: the file gives no name)")

    sections = {}
    for section, cls in SECTIONS.items():
        sections[section] = _build(cls, data.get(section, {}), section, fail)
    try:
        scenario = Scenario(name=name, **sections)
        scenario.drone.substeps  # noqa: B018 - raises on a timestep that does not divide dt
    except ValueError as exc:
        fail(_field_of(str(exc)), str(exc))

    sweep = data.get("sweep", {})
    objects = sweep.get("objects", list(DEFAULT_OBJECTS))
    seeds = sweep.get("seeds", DEFAULT_SEEDS)
    agents = {}
    for agent_name, entry in data["agents"].items():
        agents[agent_name] = _agent(
            path, agent_name, entry, data.get("perception", {}), scenario.perception, fail
        )
    baseline = sweep.get("baseline", "oracle" if "oracle" in agents else None)
    if baseline is not None and baseline not in agents:
        fail(
            "sweep.baseline", f"expected one of the agents ({', '.join(agents)}), got {baseline!r}"
        )
    compare_to, pairs = _references(sweep, agents, fail)
    vary, mode, together = _vary_table(sweep.get("vary", {}), "sweep.vary", fail)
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
        vary=vary,
        vary_mode=mode,
        together=together,
        data=data,
    )


def _vary_table(table: object, where: str, fail) -> tuple[tuple, str, tuple]:
    """The (dotted field, values) pairs, mode and joint variants of a ``[sweep.vary]`` table.

    Keys may be written quoted (``"perception.range_m" = [...]``) or as TOML's nested tables
    (``perception.range_m = [...]`` unquoted); ``mode`` is one of ``VARY_MODES``. Each
    ``[[sweep.vary.together]]`` table is one more variant that sets all its fields at once
    (one value each, and an optional ``name``), returned as (name or None, (field, value)...).
    Only the shape is checked here; the values when the variants are built
    (``ScenarioFile.variants``).
    """
    if not isinstance(table, dict):
        fail(where, 'expected a table of "section.field" = [values]')
    mode = table.get("mode", "grid")
    if mode not in VARY_MODES:
        fail(f"{where}.mode", f"expected one of {', '.join(VARY_MODES)}, got {mode!r}")
    vary = []
    for key, values in _dotted(table, ("mode", "together"), where, fail):
        if not isinstance(values, list) or not values:
            fail(f"{where}.{key}", f"expected a non-empty list of values, got {values!r}")
        if any(values.count(v) > 1 for v in values):
            fail(f"{where}.{key}", f"expected distinct values, got {values!r}")
        vary.append((key, tuple(values)))
    entries = table.get("together", [])
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        fail(f"{where}.together", "expected [[sweep.vary.together]] tables")
    together = []
    for k, entry in enumerate(entries):
        here = f"{where}.together[{k}]"
        name = entry.get("name")
        if name is not None and (not isinstance(name, str) or name_problem(name) is not None):
            fail(f"{here}.name", f"a variant's name {name_problem(str(name)) or 'must be text'}")
        changes = tuple(_dotted(entry, ("name",), here, fail))
        if not changes:
            fail(here, "expected at least one section.field = value")
        together.append((name, changes))
    return tuple(vary), mode, tuple(together)


def _dotted(table: dict, skip: tuple[str, ...], where: str, fail) -> list[tuple[str, object]]:
    """The table's (section.field, value) pairs, each naming a field of a scenario section."""
    flat: list[tuple[str, object]] = []
    for key, value in table.items():
        if key in skip:
            continue
        if isinstance(value, dict) and "." not in key:  # perception.range_m = [...] unquoted
            flat += [(f"{key}.{inner}", v) for inner, v in value.items()]
        else:
            flat.append((key, value))
    for key, _ in flat:
        section, _, name = key.partition(".")
        known = {f.name for f in fields(SECTIONS[section])} if section in SECTIONS else set()
        if name not in known:
            fail(
                f"{where}.{key}",
                "unknown field (expected section.field of a scenario file, e.g. "
                f"perception.range_m; sections: {', '.join(SECTIONS)})",
            )
    return flat


def content_hash_of(scenario: Scenario, agents: dict[str, Agent]) -> str:
    """What the episodes of these agents in this scenario depend on, hashed (SHA-256 hex)."""
    payload = {
        "scenario": _plain(scenario),
        "agents": {name: _model_identity(agent) for name, agent in agents.items()},
    }
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _variants(spec: ScenarioFile) -> tuple[Variant, ...]:
    keys = [key for key, _ in spec.vary]
    keys += [k for _, changes in spec.together for k, _ in changes if k not in keys]
    keys = list(dict.fromkeys(keys))
    base_values = {key: _field_value(spec.scenario, key) for key in keys}
    base = Variant(BASE_VARIANT, (), base_values, spec.scenario, spec.agents, spec.content_hash)
    if not spec.vary and not spec.together:
        return (base,)
    grid = [key for key, _ in spec.vary]
    if not spec.vary:
        combos = []
    elif spec.vary_mode == "grid":
        combos = [
            tuple(zip(grid, values)) for values in itertools.product(*(v for _, v in spec.vary))
        ]
    else:
        combos = [((key, value),) for key, values in spec.vary for value in values]
    named = [(None, changes) for changes in combos] + list(spec.together)
    found, seen = [base], {base.content_hash}
    for given, changes in named:
        variant = _variant(spec, changes, base_values, name=given)
        if given is not None and given in {v.name for v in found}:
            where = "--vary" if spec.vary_source == "--vary" else f"{spec.path}: sweep.vary"
            raise ScenarioError(f"{where}: together: the name {given!r} is another variant's")
        if variant.content_hash not in seen:
            seen.add(variant.content_hash)
            found.append(variant)
    return tuple(found)


def _variant(
    spec: ScenarioFile, changes, base_values: dict[str, object], *, name: str | None = None
) -> Variant:
    """``spec`` with ``changes`` applied to its file and validated as the file would be.

    Named ``name``, else by what it changes from the base.
    """
    data = copy.deepcopy(spec.data)
    data.get("sweep", {}).pop("vary", None)
    for key, value in changes:
        section, _, field_name = key.partition(".")
        table = data.setdefault(section, {})
        if not isinstance(table, dict):
            break  # the base's own parse refused this already
        table[field_name] = value
    shown = ", ".join(f"{k} = {_toml_text(v)}" for k, v in changes)
    try:
        parsed = _parse(spec.path, spec.text, data)
    except ScenarioError as exc:
        problem = str(exc).removeprefix(f"{spec.path}: ")
        if spec.vary_source == "--vary":
            raise ScenarioError(f"--vary: {shown}: {problem}") from None
        raise ScenarioError(f"{spec.path}: sweep.vary: {shown}: {problem}") from None
    agents = {**parsed.agents, **{name: spec.agents[name] for name in spec.added_agents}}
    applied = tuple(
        (key, _field_value(parsed.scenario, key))
        for key, _ in changes
        if _field_value(parsed.scenario, key) != base_values[key]
    )
    name = name or ",".join(f"{key}={_toml_text(value)}" for key, value in applied)
    values = {**base_values, **dict(applied)}
    return Variant(
        name, applied, values, parsed.scenario, agents, content_hash_of(parsed.scenario, agents)
    )


def _field_value(scenario: Scenario, key: str) -> object:
    section, _, name = key.partition(".")
    return getattr(getattr(scenario, section), name)


def _toml_text(value: object) -> str:
    """A field's value as a scenario file writes it: ``20.0``, ``true``, ``rk4``, ``[1.0, 0.5]``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_toml_text(v) for v in value) + "]"
    return str(value)


def parse_vary(text: str) -> tuple[str, tuple[object, ...]]:
    """``--vary KEY=V1,V2,...``: the dotted field and its values, each read as a TOML value.

    A value that is not TOML (``rk4``) is taken as a string; commas inside brackets belong to a
    list value (``planner.fine_cells_m=[1.0],[1.0,0.5]``).

    Raises:
        ScenarioError: without ``=`` or without values.
    """
    key, sep, rest = text.partition("=")
    if not sep or not key.strip() or not rest.strip():
        raise ScenarioError(
            f"--vary: expected SECTION.FIELD=VALUE[,VALUE...], e.g. perception.range_m=20,30, "
            f"got {text!r}"
        )
    words, depth, start = [], 0, 0
    for i, char in enumerate(rest + ","):
        depth += {"[": 1, "]": -1}.get(char, 0)
        if char == "," and depth == 0:
            words.append(rest[start:i].strip())
            start = i + 1
    values = []
    for word in words:
        if not word:
            raise ScenarioError(f"--vary: {key.strip()}: an empty value in {rest!r}")
        try:
            values.append(tomllib.loads(f"v = {word}")["v"])
        except tomllib.TOMLDecodeError:
            values.append(word)
    return key.strip(), tuple(values)


def _references(
    sweep: dict, agents: dict, fail
) -> tuple[tuple[str, ...], tuple[tuple[str, str], ...]]:
    """The ``[sweep] compare_to`` agents and ``compare_pairs``, checked against the agents."""
    compare_to = sweep.get("compare_to", [])
    if isinstance(compare_to, str):
        compare_to = [compare_to]
    unknown = [a for a in compare_to if a not in agents]
    if unknown:
        fail(
            "sweep.compare_to",
            f"{unknown[0]!r}, expected agents of the file ({', '.join(agents)})",
        )
    pairs = sweep.get("compare_pairs", [])
    for pair in pairs:
        if not all(a in agents for a in pair):
            fail(
                "sweep.compare_pairs",
                f"{pair!r}, expected agents of the file ({', '.join(agents)})",
            )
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
        overrides, entry = entry, entry["model"]
        field_of_model = f"{field}.model"
    else:
        field_of_model = field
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
    vary: list[tuple[str, tuple[object, ...]]] | None = None,
    vary_mode: str | None = None,
) -> ScenarioFile:
    """The same scenario on another grid: ``--agents``, ``--objects``, ``--seeds``, ``--vary``.

    ``vary`` keys replace the file's own ``[sweep.vary]`` entries of the same field and add the
    others after them; every resulting variant is validated as a scenario file's would be.

    Each ``agents`` entry is an agent of the scenario, which is selected, or a perception model
    (a name, or a path relative to the working directory), which is added as an agent named
    after the model: its name keys its random streams, exactly as a scenario agent's does.

    Raises:
        ScenarioError: for an entry that is neither, or an added model whose name is already
            another agent of the scenario; for a ``vary`` key or value a file would refuse.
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
    grid = dict(spec.vary)
    if vary is not None or vary_mode is not None:

        def fail(field: str, problem: str) -> typing.NoReturn:
            raise ScenarioError(f"--vary: {field.removeprefix('vary.')}: {problem}")

        table = {**grid, **dict(vary or [])}
        checked, mode, _ = _vary_table(
            {**{k: list(v) for k, v in table.items()}, "mode": vary_mode or spec.vary_mode},
            "vary",
            fail,
        )
        grid = dict(checked)
    else:
        mode = spec.vary_mode
    changed = replace(
        spec,
        agents=all_agents,
        run_agents=run_agents,
        objects=tuple(objects) if objects is not None else spec.objects,
        seeds=seeds if seeds is not None else spec.seeds,
        added_agents=added,
        vary=tuple(grid.items()),
        vary_mode=mode,
        vary_source="--vary" if vary else spec.vary_source,
    )
    if vary is not None or vary_mode is not None or agents is not None:
        changed.variants  # noqa: B018 - validates every variant now, as a file's would be
    return changed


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
    """The config ``cls`` of a section ``table`` the schema passed (its relations checked)."""
    hints = typing.get_type_hints(cls)
    values = {key: _convert(value, hints[key]) for key, value in table.items()}
    try:
        return cls(**values)
    except ValueError as exc:
        fail(_field_of(str(exc), section), str(exc))


def _convert(value: object, hint: object) -> object:
    """A TOML value the schema passed as the field's Python type: floats, tuples."""
    if hint is float:
        return float(value)
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        element = args[0]
        return tuple(_convert(v, element) for v in value)
    return value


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
