"""Perception: confusion-matrix models and the label sampler that turns them into belief."""

from navsim.perception.model import (
    BUILTIN_MODELS,
    THREE_WAY_LABELS,
    TWO_CLASS_LABELS,
    PerceptionModel,
    oracle,
    three_way,
    two_class,
)
from navsim.perception.sampler import UNSEEN, LabelSampler

__all__ = [
    "BUILTIN_MODELS",
    "THREE_WAY_LABELS",
    "TWO_CLASS_LABELS",
    "UNSEEN",
    "LabelSampler",
    "PerceptionModel",
    "oracle",
    "three_way",
    "two_class",
]
