"""Ground-truth feasibility: witnesses checked by closed-form geometry, proofs on tight worlds."""

import numpy as np
import pytest

from navsim.episode import generated_world, true_spheres, truth_reference
from navsim.planner.feasibility import decide, spheres_outside
from navsim.study.scenario import DEFAULT_SCENARIO, load_scenario

PAPER = load_scenario(DEFAULT_SCENARIO).scenario


def segment_distances(points, centres):
    """(segments, spheres) closest distance from each segment to each centre, in plain numpy."""
    a, b = points[:-1, None, :], points[1:, None, :]
    d = b - a
    t = np.clip(np.sum((centres[None] - a) * d, axis=-1) / np.maximum(np.sum(d * d, -1), 1e-300),
                0.0, 1.0)  # fmt: skip
    closest = a + t[..., None] * d
    return np.linalg.norm(closest - centres[None], axis=-1)


def densely_sampled_gap(points, centres, radii, step=0.01):
    """The smallest surface gap over points every ``step`` metres along the polyline."""
    samples = [points[:1]]
    for a, b in zip(points[:-1], points[1:]):
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / step)) + 1)
        samples.append(a + np.linspace(0, 1, n)[:, None] * (b - a))
    cloud = np.vstack(samples)
    return float((np.linalg.norm(cloud[:, None] - centres[None], axis=-1) - radii).min())


@pytest.mark.parametrize("n_objects", [60, 120, 180])
def test_every_witness_of_the_default_worlds_keeps_the_margin_exactly(n_objects):
    scenario, margin = PAPER, PAPER.scoring.feasibility_margin_m
    start, goal = np.array(scenario.world.start_m), np.array(scenario.world.goal_m)
    size = np.array(scenario.world.size_m)
    verdicts = []
    for seed in range(12):
        world = generated_world(scenario, n_objects, seed)
        truth = truth_reference(scenario, world)
        verdicts.append(truth.feasible)
        if truth.feasible is not True:
            assert truth.witness_m is None and truth.path_m is None
            continue
        w = truth.witness_m
        centres, zones = true_spheres(world)
        assert np.array_equal(w[0], start)
        assert np.linalg.norm(w[-1] - goal) <= scenario.world.goal_radius_m
        assert np.all(w >= 0) and np.all(w <= size)
        gaps = segment_distances(w, centres) - zones[None]
        assert gaps.min() >= margin - 1e-9
        assert truth.margin_m == pytest.approx(gaps.min())
        assert densely_sampled_gap(w, centres, zones) >= margin - 1e-9
        assert truth.path_m == pytest.approx(np.linalg.norm(np.diff(w, axis=0), axis=1).sum())
    assert True in verdicts  # each density holds feasible worlds to check


CORRIDOR = dict(size_m=(40.0, 4.0, 4.0), start_m=np.array([2.0, 2.0, 2.0]),
                goal_m=np.array([38.0, 2.0, 2.0]), goal_radius_m=1.0)  # fmt: skip


def corridor(radius):
    """A 4 x 4 m corridor with one sphere on its axis: the corners of the cross-section at
    x = 20 lie 2 sqrt(2) = 2.83 m from it."""
    return decide(CORRIDOR["size_m"], np.array([[20.0, 2.0, 2.0]]), np.array([radius]),
                  CORRIDOR["start_m"], CORRIDOR["goal_m"], CORRIDOR["goal_radius_m"],
                  cells_m=(2.0, 1.0, 0.5, 0.25))  # fmt: skip


def test_a_sphere_that_fills_the_corridor_is_proven_infeasible_only_on_a_tight_grid():
    # 2.9 m covers every point of the section x = 20 (2.83 m at most): no path. At 2 m and 1 m
    # no cell lies wholly inside the sphere; the slab of 0.5 m cells at x in [19.5, 20] does
    # (farthest corner sqrt(0.5^2 + 2 * 2^2) = 2.87 m < 2.9 m)
    verdict = corridor(2.9)
    assert verdict.feasible is False and verdict.witness_m is None
    assert verdict.cell_m == 0.5
    assert decide(CORRIDOR["size_m"], np.array([[20.0, 2.0, 2.0]]), np.array([2.9]),
                  CORRIDOR["start_m"], CORRIDOR["goal_m"], 1.0,
                  cells_m=(2.0, 1.0)).feasible is None  # fmt: skip


def test_a_passage_the_lattice_cannot_reach_is_undecided_not_refuted():
    # 2.8 m leaves only the four corner lines of the corridor free (0.03 m each): a path
    # exists (along y = z = 0), no lattice centre lies in it, so the answer must not be False
    verdict = corridor(2.8)
    assert verdict.feasible is None
    path = np.array([[2.0, 2.0, 2.0], [10.0, 0.0, 0.0], [30.0, 0.0, 0.0], [38.0, 2.0, 2.0]])
    assert segment_distances(path, np.array([[20.0, 2.0, 2.0]])).min() > 2.8


def test_a_corner_gap_of_a_third_of_a_metre_gets_a_witness():
    verdict = corridor(2.5)
    assert verdict.feasible is True
    gap = segment_distances(verdict.witness_m, np.array([[20.0, 2.0, 2.0]])).min() - 2.5
    assert 0 <= gap < 2 * np.sqrt(2) - 2.5


def test_a_start_inside_a_sphere_is_infeasible_and_a_sphere_holding_it_is_shrunk():
    centre = np.array([[4.0, 2.0, 2.0]])
    assert decide(CORRIDOR["size_m"], centre, np.array([3.0]), CORRIDOR["start_m"],
                  CORRIDOR["goal_m"], 1.0).feasible is False  # fmt: skip
    centres, radii = spheres_outside(CORRIDOR["start_m"], centre, np.array([3.0]))
    assert radii[0] < 2.0  # the start lies 2 m from the centre
    assert decide(CORRIDOR["size_m"], centres, radii, CORRIDOR["start_m"], CORRIDOR["goal_m"],
                  1.0).feasible is True  # fmt: skip
