"""The same detector without its background/unknown split: a three-way model as two classes.

A three-way head labels a detection known (``id``), unknown (``ood``) or background (``bg``). The
two-class detector it would be without that split calls every detection it keeps an object:

    P_collapsed[c, object] = P[c, id] + P[c, ood]      for every true class c
    P_collapsed[c, none]   = P[c, bg]

(counts likewise), and flies the two-class policy: one class-agnostic standoff for every
object (the paper's 12 m, ``TWO_CLASS_POLICY_M``), nothing else avoided. Flying a head against
its own collapse isolates what the three-way split buys a drone, with the detector's errors
held fixed: the collapse makes the same object/background mistakes and only loses the
known/unknown distinction (a 3 m approach to believed knowns).

A Dirichlet model stays a Dirichlet model over the collapsed counts with the same prior. (The
object entry of a row drawn from the source's Dirichlet(counts + prior) would follow
Beta(c_id + c_ood + 2 prior, c_bg + prior); the collapse draws from Beta(c_id + c_ood + prior,
c_bg + prior), the same posterior a two-class detector with those counts would have.)
"""

from __future__ import annotations

import numpy as np

from navsim.perception.files import format_provenance, label_kind
from navsim.perception.model import TWO_CLASS_LABELS, TWO_CLASS_POLICY_M, PerceptionModel

MERGED = {"object": ("id", "ood"), "none": ("bg",)}
"""Two-class label -> the three-way labels it merges."""

OBJECT_CLEARANCES = ("two-class", "source-ood", "source-id")
"""Named choices of the object clearance: the paper's class-agnostic two-class standoff
(12 m), or the clearance the source model keeps from what it calls unknown / known. A number
of metres is also accepted."""

DIGITS = 12
"""Decimals a collapsed probability keeps: sums of typed table entries lose float noise."""


def rule_text(clearance: str) -> str:
    """The ``rule`` recorded in a collapsed model's provenance, for a clearance choice."""
    return (
        "labels merged: object = id + ood, none = bg (the columns of P summed for every true "
        f"class, counts likewise); policy: object {clearance}, none traversable"
    )


def object_clearance_m(model: PerceptionModel, choice: str | float) -> tuple[float, str]:
    """The collapsed model's object clearance in metres, and how the rule names it.

    Args:
        model: the three-way source model.
        choice: one of ``OBJECT_CLEARANCES`` or a clearance in metres (>= 0).

    Raises:
        ValueError: for an unknown choice, a negative number, or a source label that is
            traversable.
    """
    if isinstance(choice, int | float) and not isinstance(choice, bool):
        if not (np.isfinite(choice) and choice >= 0):
            raise ValueError(f"expected a clearance in metres >= 0, got {choice!r}")
        return float(choice), f"{float(choice):g} m (chosen)"
    if choice == "two-class":
        metres = TWO_CLASS_POLICY_M["object"]
        return metres, f"{metres:g} m (the paper's class-agnostic two-class standoff)"
    if choice in ("source-ood", "source-id"):
        label = choice.removeprefix("source-")
        metres = model.clearance_m[model.labels.index(label)]
        if metres is None:
            raise ValueError(f"the source model's {label!r} label is traversable, not a clearance")
        return metres, f"{metres:g} m (the source model's {label} clearance)"
    raise ValueError(
        f"expected one of {', '.join(OBJECT_CLEARANCES)} or metres >= 0, got {choice!r}"
    )


def provenance_table(
    model: PerceptionModel,
    object_clearance: str | float = "two-class",
    source_sha256: str | None = None,
) -> dict[str, str]:
    """The ``[provenance]`` table of ``model``'s collapse (kind ``derived``)."""
    _, clearance = object_clearance_m(model, object_clearance)
    table = {"kind": "derived", "source_model": model.name, "rule": rule_text(clearance)}
    if source_sha256:
        table["source_sha256"] = source_sha256
    if model.provenance:
        table["source_provenance"] = model.provenance
    return table


def collapse(
    model: PerceptionModel,
    *,
    name: str,
    object_clearance: str | float = "two-class",
    description: str | None = None,
    source_sha256: str | None = None,
) -> PerceptionModel:
    """The two-class detector a three-way model would be without the bg/unknown split.

    Args:
        model: a three-way (id / ood / bg, in any column order) model.
        name: the collapsed model's name (its file's stem).
        object_clearance: see ``object_clearance_m`` (default: the paper's 12 m).
        description: one line (default: says what it was collapsed from).
        source_sha256: SHA-256 of the source model's file, recorded in the provenance.

    Returns:
        A model with labels (object, none): columns summed as ``MERGED`` says, rounded to
        ``DIGITS`` decimals, counts summed exactly, the source's sampling rule and prior.

    Raises:
        ValueError: for a model that is not three-way, or a bad ``object_clearance``.
    """
    if label_kind(model.labels) != "three-way":
        raise ValueError(
            f"model {model.name!r} has labels {list(model.labels)}, expected a three-way "
            "model (id, ood, bg) to collapse"
        )
    metres, _ = object_clearance_m(model, object_clearance)

    def merged(table: np.ndarray) -> np.ndarray:
        return np.column_stack(
            [
                sum(table[:, model.labels.index(label)] for label in MERGED[two])
                for two in TWO_CLASS_LABELS
            ]
        )

    matrix = np.round(merged(model.matrix), DIGITS)  # rows still sum to 1 within 1e-12
    counts = None if model.counts is None else merged(model.counts)
    return PerceptionModel(
        name=name,
        labels=TWO_CLASS_LABELS,
        matrix=matrix,
        clearance_m=(metres, None),
        description=description
        or f"{model.name} collapsed to two classes (object = id + ood, none = bg)",
        provenance=format_provenance(provenance_table(model, object_clearance, source_sha256)),
        counts=counts,
        sample=model.sample,
        prior=model.prior,
    )
