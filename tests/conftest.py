from pathlib import Path

import numpy as np
import pytest

from navsim.config import Scenario, WorldConfig
from navsim.world import BG, ID, OOD, World

TESTS = Path(__file__).parent
SCENARIO_CORPUS = TESTS / "scenarios"
"""Scenario files of the tests: the malformed corpus, small.toml and the models they use."""
SMALL = SCENARIO_CORPUS / "small.toml"


def one_episode_store(out: Path) -> Path:
    """``out``: a finished sweep folder of one oracle episode of small.toml (N = 0, seed 0)."""
    from navsim.study.scenario import load_scenario, with_overrides
    from navsim.study.sweep import run_sweep

    spec = with_overrides(load_scenario(SMALL), agents=["oracle"], objects=[0], seeds=1)
    assert run_sweep(spec, out, jobs=1, progress=False).errors == 0
    return out


FIXTURES = TESTS / "fixtures"


@pytest.fixture
def scenario() -> Scenario:
    return Scenario()


def make_world(objects, config: WorldConfig | None = None, zones=None) -> World:
    """A hand-built world from (centre, radius, class) triples; zones default to the paper's."""
    config = config or WorldConfig()
    paper_zone = {ID: 3.0, OOD: 12.0, BG: np.nan}
    centres = np.array([o[0] for o in objects], dtype=float).reshape(-1, 3)
    radii = np.array([o[1] for o in objects], dtype=float)
    classes = np.array([o[2] for o in objects], dtype=np.int8)
    zone_values = zones if zones is not None else [paper_zone[int(c)] for c in classes]
    return World(
        config=config,
        centres_m=centres,
        radii_m=radii,
        classes=classes,
        zones_m=np.array(zone_values, dtype=float),
    )
