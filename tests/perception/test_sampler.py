import math

import numpy as np
from conftest import make_world
from scipy import stats

from navsim.config import PerceptionConfig
from navsim.perception.sampler import UNSEEN, LabelSampler
from navsim.world import BG, ID, OOD

NOISY = np.array([[0.6, 0.3, 0.1], [0.2, 0.5, 0.3], [0.25, 0.25, 0.5]])


def one_object_sampler(config=None, matrix=NOISY, seed=0):
    config = config or PerceptionConfig()
    world = make_world([((0.0, 0.0, 0.0), 1.0, OOD)])
    return LabelSampler(world, matrix, config, seed=seed, agent="test")


def at(angle_deg, radius=10.0):
    a = math.radians(angle_deg)
    return np.array([radius * math.cos(a), radius * math.sin(a), 0.0])


def test_no_redraw_without_motion():
    sampler = one_object_sampler()
    for _ in range(100):
        sampler.perceive(np.array([10.0, 0.0, 0.0]))
    assert sampler.draws == 1


def test_redraw_after_five_metres_radially():
    sampler = one_object_sampler()
    sampler.perceive(np.array([10.0, 0.0, 0.0]))
    sampler.perceive(np.array([14.9, 0.0, 0.0]))  # bearing unchanged, 4.9 m moved
    assert sampler.draws == 1
    sampler.perceive(np.array([15.1, 0.0, 0.0]))
    assert sampler.draws == 2
    sampler.perceive(np.array([16.0, 0.0, 0.0]))  # 0.9 m from the last draw
    assert sampler.draws == 2


def test_redraw_after_25_degrees_at_constant_distance():
    sampler = one_object_sampler()
    sampler.perceive(at(0))
    sampler.perceive(at(24.5))  # chord 4.24 m < 5 m: neither criterion
    assert sampler.draws == 1
    sampler.perceive(at(25.5))  # chord 4.41 m, bearing 25.5 deg
    assert sampler.draws == 2
    sampler.perceive(at(40.0))  # 14.5 deg since the last draw
    assert sampler.draws == 2


def test_range_is_thirty_metres_centre_to_centre():
    sampler = one_object_sampler()
    sampler.perceive(np.array([30.01, 0.0, 0.0]))
    assert sampler.draws == 0 and sampler.labels[0] == UNSEEN
    sampler.perceive(np.array([29.99, 0.0, 0.0]))
    assert sampler.draws == 1 and sampler.labels[0] != UNSEEN


def test_range_to_the_surface_adds_the_objects_radius():
    """range_to = "surface": a 1 m sphere is seen from 31 m (its surface at 30 m), not 31.01."""
    surface = PerceptionConfig(range_to="surface")
    sampler = one_object_sampler(surface)
    sampler.perceive(np.array([31.01, 0.0, 0.0]))
    assert sampler.draws == 0
    sampler.perceive(np.array([30.99, 0.0, 0.0]))
    assert sampler.draws == 1 and sampler.labels[0] != UNSEEN
    centre = one_object_sampler()
    centre.perceive(np.array([30.99, 0.0, 0.0]))
    assert centre.draws == 0


def test_labels_outlive_leaving_the_range():
    sampler = one_object_sampler()
    sampler.perceive(np.array([20.0, 0.0, 0.0]))
    label = sampler.labels[0]
    sampler.perceive(np.array([80.0, 0.0, 0.0]))
    assert sampler.labels[0] == label and sampler.draws == 1


def test_forgetting_when_memory_is_off():
    sampler = one_object_sampler(PerceptionConfig(remember_out_of_range=False))
    sampler.perceive(np.array([20.0, 0.0, 0.0]))
    changed = sampler.perceive(np.array([80.0, 0.0, 0.0]))
    assert sampler.labels[0] == UNSEEN and list(changed) == [0]


def test_changed_lists_only_objects_whose_label_changed():
    sampler = one_object_sampler(matrix=np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1.0]]))
    assert list(sampler.perceive(at(0))) == [0]
    assert list(sampler.perceive(at(90))) == []  # redrawn, same label under the identity
    assert sampler.draws == 2 and sampler.changes == 1


def _first_labels(matrix, n_per_class, seed):
    rng = np.random.default_rng(seed)
    objects = [
        (tuple(rng.uniform(-10, 10, 3)), 1.0, cls)
        for cls in (ID, OOD, BG)
        for _ in range(n_per_class)
    ]
    world = make_world(objects)
    sampler = LabelSampler(world, matrix, PerceptionConfig(), seed=seed, agent="chi2")
    sampler.perceive(np.zeros(3))
    return world.classes, sampler.labels


def test_label_frequencies_match_the_matrix():
    n = 4000
    classes, labels = _first_labels(NOISY, n, seed=11)
    for cls in (ID, OOD, BG):
        observed = np.bincount(labels[classes == cls], minlength=3)
        result = stats.chisquare(observed, NOISY[cls] * n)
        assert result.pvalue > 1e-3, (cls, observed)
    # the same counts are far from a different matrix: the test has power
    wrong = np.array([0.5, 0.35, 0.15])
    observed = np.bincount(labels[classes == ID], minlength=3)
    assert stats.chisquare(observed, wrong * n).pvalue < 1e-6


def _label_history(world, agent="x", seed=4):
    sampler = LabelSampler(world, NOISY, PerceptionConfig(), seed=seed, agent=agent)
    history = []
    for degrees in range(0, 720, 30):
        sampler.perceive(at(degrees, 10.0))
        history.append(int(sampler.labels[0]))
    return history, sampler.draws


def test_an_objects_labels_depend_only_on_its_own_stream():
    target = ((0.0, 0.0, 0.0), 1.0, ID)
    others_far = [((500.0 + i, 0.0, 0.0), 1.0, BG) for i in range(10)]
    others_near = [((float(i), 2.0, 0.0), 1.0, BG) for i in range(10)]
    alone, draws_alone = _label_history(make_world([target, *others_far]))
    crowded, draws_crowded = _label_history(make_world([target, *others_near]))
    assert draws_crowded > draws_alone  # the neighbours drew from their own streams in between
    assert alone == crowded
    assert _label_history(make_world([target, *others_far]), agent="y")[0] != alone


def test_perceiving_through_the_spatial_index_draws_what_testing_every_object_draws(monkeypatch):
    from navsim import spatial
    from navsim.config import ScoringConfig, WorldConfig
    from navsim.world import World, generate_world

    size = (200.0, 200.0, 24.0)
    config = WorldConfig(size_m=size, start_m=(2.0, 100.0, 12.0), goal_m=(198.0, 100.0, 12.0))
    world = generate_world(config, ScoringConfig(), 1500, 3)
    assert not world.index.whole  # built before the patch below
    monkeypatch.setattr(spatial, "INDEX_MIN_OBJECTS", 10**9)  # one cell: every object tested
    every = World(world.config, world.centres_m, world.radii_m, world.classes, world.zones_m)
    assert every.index.whole
    sensor = PerceptionConfig(fov_deg=120.0, occlusion=True, remember_out_of_range=False)
    samplers = [LabelSampler(w, NOISY, sensor, seed=5, agent="test") for w in (world, every)]
    rng = np.random.default_rng(0)
    p, heading = np.array([100.0, 100.0, 12.0]), np.array([1.0, 0.0, 0.0])
    changes = 0
    for _ in range(400):
        p = np.clip(p + rng.normal(0.0, 1.5, 3), 0.0, size)
        heading = heading + rng.normal(0.0, 0.3, 3)
        heading /= np.linalg.norm(heading)
        a, b = (sampler.perceive(p, heading) for sampler in samplers)
        np.testing.assert_array_equal(a, b)
        for name in ("labels", "drawn", "missed"):
            np.testing.assert_array_equal(getattr(samplers[0], name), getattr(samplers[1], name))
        changes += a.size
    assert changes > 500 and (samplers[0].labels == UNSEEN).sum() < 1500
