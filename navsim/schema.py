"""JSON Schemas of navsim's files, and checking a parsed file against one in one-line messages.

A schema here is the one statement of a file's structure, types and per-field ranges: an editor
reads it (Taplo / Even Better TOML, through a file's ``#:schema`` directive) and navsim checks
every file against it before anything else. Each node's ``description`` is both what the editor
shows for the field and what a message says was expected::

    FILE: FIELD: what is wrong, expected DESCRIPTION

Rules that relate numbers to each other (a row sums to 1, start and goal lie inside the volume)
are beyond what a JSON Schema states; they stay code, run after the schema passes.

The schemas are JSON Schema draft 7, the newest draft that Taplo implements.
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

DRAFT = "http://json-schema.org/draft-07/schema#"

FLOAT_MAX = sys.float_info.max
"""The largest finite double: the bound that keeps ``inf`` out of a number without a maximum."""

DOMAIN = "domain"
"""Dataclass field metadata key: the field's ``Domain`` (``navsim.config``)."""

MAX_SHOWN = 60
"""Longest value quoted in a message; a longer one is cut with ``...``."""


@dataclass(frozen=True)
class Domain:
    """The values a number or a name may take, and the words that say so.

    One declaration serves both the Python check (``contains``, used where a config is built)
    and the schema (``keywords``). A number is finite unless a bound says otherwise; a bound
    is closed unless ``low_open`` / ``high_open``.

    Attributes:
        words: the domain in words, e.g. ``positive and finite``.
        low, high: the bounds, or None for none (then only finiteness).
        low_open, high_open: whether a bound itself is outside.
        choices: the allowed values instead of bounds (strings).
    """

    words: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] | None = None

    def contains(self, value: object) -> bool:
        """Whether ``value`` lies in the domain (a number: finite and within the bounds)."""
        if self.choices is not None:
            return value in self.choices
        try:
            number = float(value)
        except (TypeError, ValueError, OverflowError):
            return False
        if not math.isfinite(number):
            return False
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        if self.high is not None:
            return not (value >= self.high if self.high_open else value > self.high)
        return True

    def keywords(self) -> dict:
        """The JSON Schema keywords of the domain (bounds, or ``enum``), with its words."""
        if self.choices is not None:
            return {"enum": list(self.choices), "description": self.words}
        out: dict = {}
        if self.low is None:
            out["minimum"] = -FLOAT_MAX
        else:
            out["exclusiveMinimum" if self.low_open else "minimum"] = self.low
        if self.high is None:
            out["maximum"] = FLOAT_MAX
        else:
            out["exclusiveMaximum" if self.high_open else "maximum"] = self.high
        out["description"] = self.words
        return out


POSITIVE = Domain("positive and finite", low=0.0, low_open=True)
"""(0, inf): a length, time or speed that must be there."""

NON_NEGATIVE = Domain(">= 0 and finite", low=0.0)
"""[0, inf): a margin or standoff that may be zero."""

FINITE = Domain("a finite number")
"""Any finite number."""

PROBABILITY = Domain("a probability in [0, 1]", low=0.0, high=1.0)


def choice(values: Sequence[str]) -> Domain:
    """The domain of a string that is one of ``values``."""
    return Domain(f"one of {', '.join(values)}", choices=tuple(values))


def number(domain: Domain = FINITE, *, integer: bool = False, description: str = "") -> dict:
    """The schema of one number in ``domain`` (``description`` replaces the domain's words)."""
    node = {"type": "integer" if integer else "number", **domain.keywords()}
    words = domain.words
    if not words.startswith(("a ", "an ")):
        words = f"{'an integer' if integer else 'a number'}, {words}"
    node["description"] = description or words
    return node


def string(description: str, *, pattern: str | None = None) -> dict:
    """The schema of a non-empty string (one that is not only spaces), optionally a pattern."""
    node = {"type": "string", "pattern": pattern or r"\S", "description": description}
    return node


def table(
    properties: Mapping[str, dict],
    description: str,
    *,
    required: Sequence[str] = (),
    closed: bool = True,
) -> dict:
    """The schema of a TOML table with these keys (``closed``: no others)."""
    node: dict = {"type": "object", "description": description, "properties": dict(properties)}
    if required:
        node["required"] = list(required)
    if closed:
        node["additionalProperties"] = False
    return node


def problems(
    data: object, schema: Mapping, *, columns: callable | None = None
) -> list[tuple[str, str]]:
    """Every way ``data`` (a parsed TOML file) breaks ``schema``, as (field, problem) pairs.

    The pairs come in the order of the file (by the position of the field named), one per
    problem: a missing key, an unknown key, a value of the wrong type or outside its range.
    ``problem`` reads ``what is wrong, expected DESCRIPTION``.

    Args:
        data: the parsed file.
        schema: its JSON Schema (draft 7).
        columns: optional ``columns(path) -> names or None``: names for the list indices of a
            field (a confusion-matrix row's label names), e.g. ``rows.ood[ood]``.
    """
    from jsonschema import Draft7Validator  # imported where a file is checked, not at start

    found: dict[tuple[str, str], tuple] = {}
    nans = _nan_paths(data)
    for path in nans:  # TOML writes nan, JSON has none: the schema is asked with None there
        text = f"nan, expected {_words(_node_at(schema, path))}"
        found[(field_name(path, columns), text)] = _position(data, path)
    for error in Draft7Validator(schema).iter_errors(_without_nan(data)):
        for path, text in _explain(error, schema):
            if tuple(path) not in nans:
                field = field_name(path, columns)
                found.setdefault((field, text), _position(data, path))
    return [key for key, _ in sorted(found.items(), key=lambda item: item[1])]


def _explain(error, schema: Mapping) -> list[tuple[list, str]]:
    """(data path, problem) for one jsonschema error; ``required`` and unknown keys per key."""
    path = list(error.absolute_path)
    node = error.schema if isinstance(error.schema, dict) else {}
    keyword = error.validator
    if keyword == "required":
        out = []
        for key in error.validator_value:
            if isinstance(error.instance, dict) and key not in error.instance:
                described = node.get("properties", {}).get(key) or _node_at(schema, path + [key])
                out.append((path + [key], f"missing, expected {_words(described)}"))
        return out
    if keyword == "additionalProperties":
        known = list(node.get("properties", {}))
        patterns = list(node.get("patternProperties", {}))
        unknown = [
            key
            for key in error.instance
            if key not in known and not any(re.search(p, key) for p in patterns)
        ]
        expected = f"expected one of {', '.join(known)}" if known else "expected no other keys"
        return [(path + [key], f"unknown key, {expected}") for key in unknown]
    if "propertyNames" in error.schema_path:
        return [(path + [error.instance], f"{_shown(error.instance)}, expected {_words(node)}")]
    if keyword in ("minItems", "maxItems"):
        what = f"{len(error.instance)} entries"
    else:
        what = _shown(error.instance)
    described = node if "description" in node else _node_at(schema, path)
    return [(path, f"{what}, expected {_words(described)}")]


def _words(node: object) -> str:
    if isinstance(node, dict) and node.get("description"):
        return node["description"]
    return "what the schema allows"


def _node_at(schema: Mapping, path: Sequence) -> dict:
    """The schema node that describes the data at ``path``.

    Followed through ``properties``, ``items`` and the conditional branches (``allOf``,
    ``then``, ``else``), taking the first node that says more than a description.
    """
    node: object = schema
    for key in path:
        candidates = [_child(branch, key) for branch in _branches(node) if isinstance(branch, dict)]
        found = [c for c in candidates if isinstance(c, dict) and c]
        detailed = [c for c in found if set(c) - {"description", "default"}]
        node = (detailed or found or [{}])[0]
    return node if isinstance(node, dict) else {}


def _branches(node: object) -> list:
    """``node`` and the subschemas that apply to the same data under a condition."""
    if not isinstance(node, dict):
        return []
    out = [node]
    for sub in node.get("allOf", []):
        out += _branches(sub)
    for key in ("then", "else"):
        out += _branches(node.get(key))
    return out


def _child(node: dict, key: object) -> object:
    """The subschema of ``node`` for the entry ``key`` (a list index or a table key)."""
    if isinstance(key, int):
        items = node.get("items")
        return items[key] if isinstance(items, list) and key < len(items) else items
    inner = node.get("properties", {}).get(key)
    if inner is None:
        for pattern, candidate in node.get("patternProperties", {}).items():
            if re.search(pattern, str(key)):
                return candidate
        additional = node.get("additionalProperties")
        inner = additional if isinstance(additional, dict) else None
    return inner


def field_name(path: Sequence, columns: callable | None = None) -> str:
    """The field at ``path`` as messages name it: ``rows.ood[ood]`` for ["rows", "ood", 1].

    List indices are shown as the names ``columns(path to the list)`` gives, else as numbers.
    """
    out = ""
    for depth, key in enumerate(path):
        if isinstance(key, int):
            names = columns(list(path[:depth])) if columns else None
            out += f"[{names[key] if names and key < len(names) else key}]"
        else:
            out += f".{key}" if out else str(key)
    return out or "file"


def _position(data: object, path: Sequence) -> tuple:
    """Where the field at ``path`` is in the file: the positions of its keys, in order."""
    out = []
    node = data
    for key in path:
        if isinstance(node, dict):
            keys = list(node)
            out.append(keys.index(key) if key in keys else len(keys))
            node = node.get(key)
        elif isinstance(node, list) and isinstance(key, int):
            out.append(key)
            node = node[key] if key < len(node) else None
        else:
            out.append(0)
            node = None
    return tuple(out)


def _shown(value: object) -> str:
    text = repr(value)
    return text if len(text) <= MAX_SHOWN else text[: MAX_SHOWN - 3] + "..."


def _nan_paths(data: object, path: tuple = ()) -> set[tuple]:
    """The paths of every NaN in ``data``."""
    if isinstance(data, float) and math.isnan(data):
        return {path}
    if isinstance(data, dict):
        return {p for key, value in data.items() for p in _nan_paths(value, (*path, key))}
    if isinstance(data, list):
        return {p for i, value in enumerate(data) for p in _nan_paths(value, (*path, i))}
    return set()


def _without_nan(data: object) -> object:
    """``data`` with None for every NaN (which no number schema accepts)."""
    if isinstance(data, float) and math.isnan(data):
        return None
    if isinstance(data, dict):
        return {key: _without_nan(value) for key, value in data.items()}
    if isinstance(data, list):
        return [_without_nan(value) for value in data]
    return data
