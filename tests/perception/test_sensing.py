"""The opt-in sensing beyond the paper: detection, range-binned rows, field of view, keep."""

import math

import numpy as np
import pytest
from conftest import make_world
from scipy import stats

from navsim.config import PerceptionConfig
from navsim.perception.model import (
    PerceptionModel,
    range_bin,
    range_coverage_problem,
    three_way,
)
from navsim.perception.sampler import UNSEEN, LabelSampler
from navsim.perception.sight import Heading
from navsim.world import BG, ID, OOD

NOISY = np.array([[0.6, 0.3, 0.1], [0.2, 0.5, 0.3], [0.25, 0.25, 0.5]])
EDGES = (0.0, 10.0, 20.0, 30.0)
DETECTION = np.array([[0.95, 0.90, 0.70], [0.60, 0.45, 0.30], [1.0, 0.8, 0.2]])
BY_RANGE = np.array(
    [
        [[0.9, 0.08, 0.02], [0.1, 0.85, 0.05], [0.0, 0.1, 0.9]],
        [[0.7, 0.2, 0.1], [0.3, 0.6, 0.1], [0.1, 0.4, 0.5]],
        [[0.4, 0.3, 0.3], [0.3, 0.3, 0.4], [0.2, 0.2, 0.6]],
    ]
)


def three_way_with(**sensing):
    """A three-way model with the NOISY matrix and the given sensing tables."""
    base = three_way("sensing", NOISY)
    return PerceptionModel(
        name=base.name,
        labels=base.labels,
        matrix=base.matrix,
        clearance_m=base.clearance_m,
        **sensing,
    )


def shell_world(n_per_cell, rng, edges=EDGES):
    """Objects of every class at distances spread over every bin, around the origin."""
    objects, bins = [], []
    for k in range(len(edges) - 1):
        lo, hi = edges[k], edges[k + 1]
        for cls in (ID, OOD, BG):
            for _ in range(n_per_cell):
                direction = rng.normal(size=3)
                direction /= np.linalg.norm(direction)
                distance = rng.uniform(lo + 0.01, hi - 0.01)
                objects.append((tuple(distance * direction), 1.0, cls))
                bins.append(k)
    return make_world(objects), np.array(bins)


def at(angle_deg, radius=10.0):
    a = math.radians(angle_deg)
    return np.array([radius * math.cos(a), radius * math.sin(a), 0.0])


def test_range_bins_are_half_open_with_the_last_closed():
    assert [range_bin(EDGES, d) for d in (0.0, 9.999, 10.0, 19.9, 20.0, 30.0)] == [
        0, 0, 1, 1, 2, 2,
    ]  # fmt: skip


def test_detections_per_class_and_bin_follow_the_table():
    n = 1500
    world, bins = shell_world(n, np.random.default_rng(3))
    agent = three_way_with(detection=DETECTION, detection_bins_m=EDGES)
    sampler = LabelSampler(world, NOISY, PerceptionConfig(), seed=5, agent="det", model=agent)
    sampler.perceive(np.zeros(3))
    detected = sampler.labels != UNSEEN
    np.testing.assert_array_equal(detected, sampler.misses == 0)
    assert sampler.draws == int(detected.sum())
    for cls in (ID, OOD, BG):
        for k in range(3):
            cell = (world.classes == cls) & (bins == k)
            p = DETECTION[cls, k]
            hits = int(detected[cell].sum())
            if p == 1.0:
                assert hits == n
                continue
            assert stats.chisquare([hits, n - hits], [p * n, (1 - p) * n]).pvalue > 1e-3
    # power: the ood counts are far from a range-independent 0.45
    cell = (world.classes == OOD) & (bins == 0)
    hits = int(detected[cell].sum())
    assert stats.chisquare([hits, n - hits], [0.45 * n, 0.55 * n]).pvalue < 1e-6


def test_labels_follow_the_rows_of_their_range_bin():
    n = 1500
    world, bins = shell_world(n, np.random.default_rng(4))
    agent = three_way_with(range_matrices=BY_RANGE, range_bins_m=EDGES)
    sampler = LabelSampler(world, NOISY, PerceptionConfig(), seed=6, agent="rows", model=agent)
    sampler.perceive(np.zeros(3))
    for cls in (ID, OOD, BG):
        for k in range(3):
            observed = np.bincount(
                sampler.labels[(world.classes == cls) & (bins == k)], minlength=3
            )
            expected = BY_RANGE[k, cls] * n
            keep = expected > 0
            assert observed[~keep].sum() == 0
            assert stats.chisquare(observed[keep], expected[keep]).pvalue > 1e-3, (cls, k)
    # power: the far id labels are far from the pooled row
    far = np.bincount(sampler.labels[(world.classes == ID) & (bins == 2)], minlength=3)
    assert stats.chisquare(far, NOISY[ID] * n).pvalue < 1e-6


def one_object(detection, config=None, bins=None, position=(0.0, 0.0, 0.0)):
    world = make_world([(position, 1.0, OOD)])
    agent = three_way_with(detection=np.array(detection, dtype=float), detection_bins_m=bins)
    return LabelSampler(world, NOISY, config or PerceptionConfig(), seed=0, agent="x", model=agent)


def test_a_miss_counts_as_a_draw_for_persistence():
    sampler = one_object([1.0, 0.0, 1.0])  # ood never detected
    for _ in range(50):
        assert sampler.perceive(np.array([10.0, 0.0, 0.0])).size == 0
    assert sampler.misses[0] == 1 and sampler.draws == 0 and sampler.labels[0] == UNSEEN
    sampler.perceive(np.array([14.9, 0.0, 0.0]))  # 4.9 m from the miss: not due
    assert sampler.misses[0] == 1
    sampler.perceive(np.array([15.1, 0.0, 0.0]))
    assert sampler.misses[0] == 2 and list(sampler.missed) == [0] and sampler.drawn.size == 0
    sampler.perceive(np.array([15.1, 0.0, 0.0]))
    assert sampler.misses[0] == 2 and sampler.missed.size == 0


def test_a_missed_object_keeps_its_remembered_label():
    # detected within 10 m, never beyond
    sampler = one_object([[1.0, 1.0, 1.0], [1.0, 0.0, 0.0], [1.0, 1.0, 1.0]], bins=EDGES)
    sampler.perceive(np.array([5.0, 0.0, 0.0]))
    label = sampler.labels[0]
    assert label != UNSEEN and sampler.draws == 1
    changed = sampler.perceive(np.array([25.0, 0.0, 0.0]))
    assert changed.size == 0 and sampler.labels[0] == label
    assert sampler.misses[0] == 1 and sampler.draws == 1


def test_a_missed_object_is_drawn_at_a_later_due_draw():
    sampler = one_object([1.0, 0.5, 1.0])
    positions = [at(a) for a in range(0, 3600, 30)]
    history = []
    for p in positions:
        sampler.perceive(p)
        history.append((len(sampler.drawn), len(sampler.missed)))
    assert sampler.misses[0] > 10 and sampler.draws > 10
    assert all(d + m == 1 for d, m in history)  # every 30 degrees a draw is due


def label_history(sampler, positions):
    out = []
    for p in positions:
        sampler.perceive(p)
        out.append(sampler.labels.copy())
    return np.array(out)


@pytest.mark.parametrize("world_seed", [0, 1])
def test_a_detection_table_of_ones_draws_exactly_what_no_table_draws(world_seed):
    rng = np.random.default_rng(world_seed)
    objects = [(tuple(rng.uniform(-25, 25, 3)), 1.0, c) for c in (ID, OOD, BG) for _ in range(10)]
    world = make_world(objects)
    positions = [at(a, 12.0) for a in range(0, 720, 20)]
    plain = LabelSampler(world, NOISY, PerceptionConfig(), seed=2, agent="a")
    ones = LabelSampler(
        world, NOISY, PerceptionConfig(), seed=2, agent="a",
        model=three_way_with(detection=np.ones((3, 3)), detection_bins_m=EDGES),
    )  # fmt: skip
    np.testing.assert_array_equal(label_history(plain, positions), label_history(ones, positions))
    assert plain.draws == ones.draws


def test_the_keep_probability_holds():
    n, keep = 6000, 0.6
    rng = np.random.default_rng(8)
    objects = [(tuple(rng.uniform(-3, 3, 3)), 0.5, ID) for _ in range(n)]
    world = make_world(objects)
    config = PerceptionConfig(redraw_keep_probability=keep)
    sampler = LabelSampler(world, NOISY, config, seed=9, agent="keep")
    sampler.perceive(np.array([0.0, 0.0, 12.0]))
    first = sampler.labels.copy()
    sampler.perceive(np.array([0.0, 0.0, -12.0]))  # 24 m moved: every object is due again
    assert sampler.draws == 2 * n
    same = sampler.labels == first
    observed, expected, null = [], [], []
    for label in range(3):
        group = first == label
        m = int(group.sum())
        p_same = keep + (1 - keep) * NOISY[ID, label]
        observed += [int(same[group].sum()), int((~same[group]).sum())]
        expected += [p_same * m, (1 - p_same) * m]
        null += [NOISY[ID, label] * m, (1 - NOISY[ID, label]) * m]
    assert stats.chisquare(observed, expected, ddof=2).pvalue > 1e-3
    assert stats.chisquare(observed, null, ddof=2).pvalue < 1e-6  # power: k = 0 is rejected


def test_keep_probability_one_never_changes_a_label_and_zero_is_the_paper():
    world = make_world([((0.0, 0.0, 0.0), 1.0, OOD)])
    positions = [at(a) for a in range(0, 3600, 30)]
    frozen = LabelSampler(
        world, NOISY, PerceptionConfig(redraw_keep_probability=1.0), seed=1, agent="k"
    )
    history = label_history(frozen, positions)
    assert np.all(history == history[0]) and frozen.draws == len(positions)
    paper = label_history(
        LabelSampler(world, NOISY, PerceptionConfig(), seed=1, agent="k"), positions
    )
    zero = label_history(
        LabelSampler(
            world, NOISY, PerceptionConfig(redraw_keep_probability=0.0), seed=1, agent="k"
        ),
        positions,
    )
    np.testing.assert_array_equal(paper, zero)
    assert len(set(paper[:, 0])) == 3


def test_objects_outside_the_field_of_view_are_not_drawn_and_stay_due():
    world = make_world([((10.0, 0.0, 0.0), 1.0, ID), ((-10.0, 0.0, 0.0), 1.0, ID)])
    world_side = make_world([(tuple(at(44.9)), 1.0, ID), (tuple(at(45.1)), 1.0, ID)])
    config = PerceptionConfig(fov_deg=90.0)
    sampler = LabelSampler(world, np.eye(3), config, seed=0, agent="f")
    sampler.perceive(np.zeros(3), np.array([1.0, 0.0, 0.0]))
    assert list(sampler.drawn) == [0] and sampler.labels[1] == UNSEEN
    # turning around (no motion) brings the second one into view at once
    sampler.perceive(np.zeros(3), np.array([-1.0, 0.0, 0.0]))
    assert list(sampler.drawn) == [1] and sampler.draws == 2
    edge = LabelSampler(world_side, np.eye(3), config, seed=0, agent="f")
    edge.perceive(np.zeros(3), np.array([1.0, 0.0, 0.0]))
    assert list(edge.drawn) == [0]
    with pytest.raises(ValueError, match="heading"):
        edge.perceive(np.zeros(3))


def test_a_wide_field_of_view_reaches_behind_the_side():
    world = make_world([(tuple(at(134.0)), 1.0, ID), (tuple(at(136.0)), 1.0, ID)])
    sampler = LabelSampler(world, np.eye(3), PerceptionConfig(fov_deg=270.0), seed=0, agent="w")
    sampler.perceive(np.zeros(3), np.array([1.0, 0.0, 0.0]))
    assert list(sampler.drawn) == [0]


def test_heading_follows_the_velocity_above_the_threshold_and_starts_at_the_goal():
    heading = Heading(np.array([76.0, 0.0, 0.0]), 0.1)
    np.testing.assert_array_equal(heading.direction, [1.0, 0.0, 0.0])
    np.testing.assert_allclose(heading.update(np.array([0.0, 0.0, 0.0])), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(heading.update(np.array([0.0, 3.0, 4.0])), [0.0, 0.6, 0.8])
    np.testing.assert_allclose(heading.update(np.array([0.1, 0.0, 0.0])), [0.0, 0.6, 0.8])
    np.testing.assert_allclose(heading.update(np.array([-0.2, 0.0, 0.0])), [-1.0, 0.0, 0.0])


def test_range_bins_must_reach_the_sensing_range():
    agent = three_way_with(detection=np.ones((3, 2)), detection_bins_m=(0.0, 10.0, 20.0))
    problem = range_coverage_problem(agent, 30.0)
    assert "20 m" in problem and "range_m = 30" in problem
    assert range_coverage_problem(agent, 20.0) is None
    with pytest.raises(ValueError, match="below the sensing range"):
        LabelSampler(make_world([]), NOISY, PerceptionConfig(), seed=0, agent="x", model=agent)


@pytest.mark.parametrize(
    ("sensing", "words"),
    [
        ({"detection": np.full((3, 1), 1.2)}, "in [0, 1]"),
        ({"detection": np.ones((3, 2)), "detection_bins_m": (0.0, 20.0, 10.0)}, "increasing"),
        ({"detection": np.ones((3, 2)), "detection_bins_m": (5.0, 20.0, 30.0)}, "expected 0"),
        ({"detection": np.ones((3, 2)), "detection_bins_m": (0.0, 30.0)}, "3 x 1"),
        ({"range_matrices": BY_RANGE}, "need range_bins_m"),
        ({"range_matrices": BY_RANGE[:2], "range_bins_m": EDGES}, "must be (3, 3, 3)"),
        ({"range_matrices": BY_RANGE * 2, "range_bins_m": EDGES}, "sum to 1"),
    ],
)
def test_the_model_type_checks_its_sensing_tables(sensing, words):
    with pytest.raises(ValueError) as caught:
        three_way_with(**sensing)
    assert words in str(caught.value)


@pytest.mark.parametrize(
    "sensing, config",
    [
        ({}, PerceptionConfig()),
        ({"detection": DETECTION, "detection_bins_m": EDGES}, PerceptionConfig()),
        ({"detection": DETECTION[:, :1]}, PerceptionConfig(redraw_keep_probability=0.5)),
        ({"range_matrices": BY_RANGE, "range_bins_m": EDGES}, PerceptionConfig()),
        (
            {"detection": DETECTION, "detection_bins_m": EDGES, "range_matrices": BY_RANGE,
             "range_bins_m": EDGES},
            PerceptionConfig(redraw_keep_probability=0.3, remember_out_of_range=False),
        ),
        ({}, PerceptionConfig(redraw_keep_probability=1.0, redraw_distance_m=2.0)),
        ({}, PerceptionConfig(fov_deg=90.0)),
        ({"detection": DETECTION, "detection_bins_m": EDGES},
         PerceptionConfig(fov_deg=120.0, occlusion=True)),
    ],
)  # fmt: skip
def test_the_compiled_sampler_draws_what_the_python_one_draws(sensing, config):
    """Every label, draw, miss and change of a long walk: one compiled call against Python."""
    rng = np.random.default_rng(21)
    world, _ = shell_world(12, rng, edges=(0.0, 15.0, 30.0, 45.0, 60.0))
    model = three_way_with(**sensing) if sensing else None
    samplers = [
        LabelSampler(world, NOISY, config, seed=4, agent="a", model=model, compiled=compiled)
        for compiled in (True, False)
    ]
    walk = np.cumsum(rng.normal(scale=1.5, size=(400, 3)), axis=0)
    headings = [Heading(np.array([1.0, 0.0, 0.0]), 0.1) for _ in samplers]
    changes = 0
    for position, velocity in zip(walk, np.diff(walk, axis=0, prepend=walk[:1]), strict=True):
        out = [
            sampler.perceive(position, heading.update(velocity))
            for sampler, heading in zip(samplers, headings, strict=True)
        ]
        np.testing.assert_array_equal(out[0], out[1])
        for name in ("labels", "drawn", "missed", "misses"):
            np.testing.assert_array_equal(*(getattr(s, name) for s in samplers))
        changes += out[0].size
    assert samplers[0].draws == samplers[1].draws > 300  # numbers were taken ahead many times
    assert changes > 50
