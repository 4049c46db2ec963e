"""The planner finds what the belief admits: a passage the old voxel inflation closed is flown."""

import dataclasses

import numpy as np
import pytest
from conftest import make_world

from navsim.agents import resolve_agent
from navsim.config import PlannerConfig, Scenario
from navsim.episode import Trace, run_episode, true_spheres
from navsim.world import ID

HOLE = np.array([40.0, 40.0, 10.0])


def wall_with_a_hole():
    """Id spheres of radius 1 (zone radius 4 m) every 5 m across the plane x = 40, but one.

    Neighbours 5 m apart leave no gap (the centre of four lies 3.54 m from each, and a row
    above the box closes its top edge); the missing sphere leaves one hole about ``HOLE``: 1 m
    to its four nearest neighbours' zones (5 m away), 3.07 m to the diagonal ones. The old
    rule blocked every 2 m cell whose centre lies within 4 + 1.73 m of a centre, so no cell
    there was free.
    """
    spheres = [((40.0, y, z), 1.0, ID) for y in np.arange(0, 81, 5.0) for z in np.arange(0, 26, 5.0)
               if not np.allclose((y, z), HOLE[1:])]  # fmt: skip
    return make_world(spheres)


def crossings(trace):
    """Where the flown trajectory crosses the plane x = 40 (y, z)."""
    p = np.array([s["p"] for s in trace.steps])
    k = np.flatnonzero((p[:-1, 0] < 40) & (p[1:, 0] >= 40))
    return [p[i] + (40 - p[i, 0]) / (p[i + 1, 0] - p[i, 0]) * (p[i + 1] - p[i]) for i in k]


def test_the_old_inflation_closes_the_hole_and_the_fine_lattice_flies_it():
    world = wall_with_a_hole()
    oracle = resolve_agent("oracle")
    coarse_only = Scenario(planner=PlannerConfig(fine_cells_m=()))
    stuck = run_episode(coarse_only, oracle, n_objects=world.n_objects, seed=0, world=world)
    assert stuck.outcome == "stuck" and stuck.stuck_cause == "no_path"
    assert stuck.truth_feasible is True  # the ground truth admits a path: the planner did not

    trace = Trace()
    flown = run_episode(Scenario(), oracle, n_objects=world.n_objects, seed=0, world=world,
                        trace=trace)  # fmt: skip
    assert flown.outcome == "goal" and flown.safe_mission and not flown.unsafe
    (crossing,) = crossings(trace)
    assert np.linalg.norm(crossing - HOLE) < 3.0  # through the hole (elsewhere the wall is shut)
    # re-derived from the trajectory: no sub-step of it came within a true zone
    centres, zones = true_spheres(world)
    p = np.array([s["p"] for s in trace.steps])
    assert (np.linalg.norm(p[:, None] - centres[None], axis=-1) - zones).min() > 0


def test_without_the_hole_the_drone_ends_stuck_with_a_proof():
    world = wall_with_a_hole()
    closed = dataclasses.replace(
        world,
        centres_m=np.vstack([world.centres_m, HOLE]),
        radii_m=np.append(world.radii_m, 1.0),
        classes=np.append(world.classes, ID).astype(np.int8),
        zones_m=np.append(world.zones_m, 3.0),
    )
    result = run_episode(Scenario(), resolve_agent("oracle"), n_objects=closed.n_objects, seed=0,
                         world=closed)  # fmt: skip
    assert result.truth_feasible is False
    assert result.outcome == "stuck" and result.stuck_cause == "no_path" and result.stuck_proven
    assert not result.unsafe


@pytest.mark.parametrize("fine", [(), (0.5,), (1.0, 0.5), (1.5, 0.5, 0.25)])
def test_fine_lattices_are_decreasing_and_finer_than_the_voxels(fine):
    assert PlannerConfig(fine_cells_m=fine).fine_cells_m == fine


@pytest.mark.parametrize("fine", [(2.0,), (0.5, 1.0), (1.0, 1.0), (0.0,), (-0.5,)])
def test_other_fine_lattices_are_refused(fine):
    with pytest.raises(ValueError, match="planner.fine_cells_m"):
        PlannerConfig(fine_cells_m=fine)
