"""Named random streams: one integer seed, independent generators per purpose.

Every stream is a ``np.random.Generator`` built from a ``SeedSequence`` whose entropy is the
episode seed and whose spawn key names the purpose, so that a stream never depends on what else
ran before it, in which order, or on which worker.
"""

from __future__ import annotations

import functools
import hashlib

import numpy as np

_WORLD = 0
_PERCEPTION = 1
_OBJECT = 2
_MIXTURE = 3
_SPLIT = 4
_SHIFT = 5


def as_generator(rng: int | np.random.Generator | None) -> np.random.Generator:
    """Return ``rng`` as a Generator (an int seeds a fresh one; None draws OS entropy)."""
    if isinstance(rng, np.random.Generator):
        return rng
    return np.random.default_rng(rng)


@functools.lru_cache(maxsize=256)
def name_key(name: str) -> tuple[int, ...]:
    """A stable 128-bit key for a name, as four 32-bit words (independent of PYTHONHASHSEED)."""
    digest = hashlib.blake2b(name.encode("utf-8"), digest_size=16).digest()
    return tuple(int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4))


def _sequence(seed: int, *key: int) -> np.random.SeedSequence:
    if seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed}")
    return np.random.SeedSequence(entropy=seed, spawn_key=key)


def _generator(sequence: np.random.SeedSequence) -> np.random.Generator:
    """``np.random.default_rng(sequence)``, built directly (the same PCG64 stream, less work)."""
    return np.random.Generator(np.random.PCG64(sequence))


def world_rng(seed: int, n_objects: int) -> np.random.Generator:
    """The stream that places the N objects of the world of (seed, N); shared by all agents."""
    return _generator(_sequence(seed, _WORLD, n_objects))


def episode_rng(seed: int, n_objects: int, agent: str) -> np.random.Generator:
    """An agent's episode-level stream (e.g. drawing its confusion matrix from a posterior)."""
    return _generator(_sequence(seed, _PERCEPTION, n_objects, *name_key(agent)))


def object_rng(seed: int, n_objects: int, agent: str, index: int) -> np.random.Generator:
    """The label stream of object ``index`` as seen by ``agent``: order- and worker-independent."""
    return _generator(_sequence(seed, _OBJECT, n_objects, *name_key(agent), index))


def mixture_rng(seed: int, n_objects: int, agent: str) -> np.random.Generator:
    """The stream that picks an importance-sampled episode's mixture component (estimate)."""
    return _generator(_sequence(seed, _MIXTURE, n_objects, *name_key(agent)))


def split_rng(seed: int, n_objects: int, agent: str) -> np.random.Generator:
    """The stream that picks which branches a splitting estimate flies (estimate)."""
    return _generator(_sequence(seed, _SPLIT, n_objects, *name_key(agent)))


def split_shift(seed: int, n_objects: int, agent: str, draw: int, label: int) -> float:
    """The shift in [0, 1) of a splitting estimate's branch (its mistake ``label`` at ``draw``)."""
    return float(
        _generator(_sequence(seed, _SHIFT, n_objects, *name_key(agent), draw, label)).random()
    )
