"""Lines of sight: the analytic kernel against MuJoCo's own ray casting, and their edge cases."""

import numpy as np
import pytest
from conftest import make_world
from hypothesis import given, settings
from hypothesis import strategies as st

from navsim.config import DroneConfig, ScoringConfig, WorldConfig
from navsim.perception.sight import in_sight, mujoco_line_of_sight, occluders
from navsim.physics import Physics
from navsim.world import BG, ID, OOD, generate_world


def analytic(world, position, targets=None):
    targets = np.arange(world.n_objects) if targets is None else np.asarray(targets)
    return in_sight(
        position, None, world.centres_m, world.radii_m, occluders(world), targets,
        fov_deg=360.0, occlusion=True,
    )  # fmt: skip


def reference(world, position, targets=None):
    targets = np.arange(world.n_objects) if targets is None else np.asarray(targets)
    physics = Physics(world, DroneConfig())
    physics.reset(np.asarray(position, dtype=float))
    return mujoco_line_of_sight(physics.model, physics.data, position, targets)


def free_positions(world, rng, k):
    """k points in the volume whose distance to every id/ood sphere exceeds its radius."""
    size = np.array(world.config.size_m)
    physical = world.classes != BG
    out = []
    while len(out) < k:
        p = rng.uniform(0, 1, 3) * size
        gap = np.linalg.norm(world.centres_m[physical] - p, axis=1) - world.radii_m[physical]
        if np.all(gap > 0.05):
            out.append(p)
    return out


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.sampled_from([30, 120, 240]))
def test_the_analytic_kernel_agrees_with_mujoco_on_random_worlds(seed, n):
    world = generate_world(WorldConfig(), ScoringConfig(), n, seed)
    physics = Physics(world, DroneConfig())
    targets = np.arange(n)
    for position in free_positions(world, np.random.default_rng(seed), 4):
        physics.reset(position)
        mine = analytic(world, position)
        theirs = mujoco_line_of_sight(physics.model, physics.data, position, targets)
        np.testing.assert_array_equal(mine, theirs)


def test_random_worlds_hold_both_hidden_and_visible_objects():
    # the agreement above is not vacuous: dense worlds hide a good share of the objects
    world = generate_world(WorldConfig(), ScoringConfig(), 240, 7)
    seen = np.concatenate(
        [analytic(world, p) for p in free_positions(world, np.random.default_rng(7), 5)]
    )
    assert 0.05 < 1 - seen.mean() < 0.95


@pytest.mark.parametrize(
    ("offset", "visible"),
    [(1.0, False), (1.0 - 1e-9, False), (1.0 + 1e-9, True)],
    ids=["tangent", "grazing-inside", "grazing-outside"],
)
def test_a_segment_touching_a_sphere_is_blocked_in_both(offset, visible):
    world = make_world([((10.0, 0.0, 0.0), 0.5, BG), ((5.0, offset, 0.0), 1.0, OOD)])
    assert analytic(world, np.zeros(3), [0])[0] == visible
    assert reference(world, np.zeros(3), [0])[0] == visible


def test_bg_objects_occlude_nothing_and_can_be_hidden():
    world = make_world(
        [
            ((20.0, 40.0, 12.0), 1.0, ID),  # behind a bg sphere: seen
            ((12.0, 40.0, 12.0), 1.5, BG),  # in front of it; itself behind the ood sphere
            ((6.0, 40.0, 12.0), 1.0, OOD),
        ]
    )
    origin = np.array([2.0, 40.0, 12.0])
    expected = [False, False, True]  # the id object is behind the ood one too
    np.testing.assert_array_equal(analytic(world, origin), expected)
    np.testing.assert_array_equal(reference(world, origin), expected)
    above = np.array([2.0, 40.0, 14.5])  # past the ood sphere's top, the bg still in the way
    np.testing.assert_array_equal(analytic(world, above), [True, True, True])
    np.testing.assert_array_equal(reference(world, above), [True, True, True])


def test_an_object_never_hides_itself_but_an_overlapping_one_can():
    world = make_world([((10.0, 40.0, 12.0), 2.0, OOD), ((11.5, 40.0, 12.0), 0.3, ID)])
    origin = np.array([2.0, 40.0, 12.0])
    # the id sphere lies inside the ood one; the ood centre is in front of the id sphere
    np.testing.assert_array_equal(analytic(world, origin), [True, False])
    np.testing.assert_array_equal(reference(world, origin), [True, False])


def test_the_field_of_view_and_occlusion_combine():
    world = make_world(
        [((10.0, 0.0, 0.0), 1.0, ID), ((20.0, 0.0, 0.0), 1.0, ID), ((0.0, 10.0, 0.0), 1.0, ID)]
    )
    args = (np.zeros(3), np.array([1.0, 0.0, 0.0]), world.centres_m, world.radii_m)
    blocking, everyone = occluders(world), np.arange(3)
    fov = in_sight(*args, blocking, everyone, fov_deg=120.0, occlusion=False)
    both = in_sight(*args, blocking, everyone, fov_deg=120.0, occlusion=True)
    np.testing.assert_array_equal(fov, [True, True, False])
    np.testing.assert_array_equal(both, [True, False, False])


def brute_force_in_sight(world, position, targets):
    """Every other id/ood sphere against every line of sight, in numpy."""
    physical = np.flatnonzero(world.classes != BG)
    out = []
    for i in targets:
        d = world.centres_m[i] - position
        w = world.centres_m[physical] - position
        t = np.clip(w @ d / (d @ d), 0.0, 1.0) if d @ d > 0 else np.zeros(len(physical))
        q = np.linalg.norm(w - t[:, None] * d, axis=1)
        out.append(not np.any((q <= world.radii_m[physical]) & (physical != i)))
    return np.array(out)


@pytest.mark.parametrize("seed", [0, 1])
def test_with_the_spatial_index_only_occluders_near_a_line_of_sight_are_tested(seed):
    size = (100.0, 100.0, 24.0)
    config = WorldConfig(size_m=size, start_m=(2.0, 50.0, 12.0), goal_m=(98.0, 50.0, 12.0))
    world = generate_world(config, ScoringConfig(), 1200, seed)
    assert not world.index.whole
    rng = np.random.default_rng(seed)
    hidden = 0
    for position in free_positions(world, rng, 8):
        targets = world.index.near_point(position, 30.0)
        ours = in_sight(
            position, None, world.centres_m, world.radii_m, occluders(world), targets,
            fov_deg=360.0, occlusion=True, index=world.index,
        )  # fmt: skip
        np.testing.assert_array_equal(ours, brute_force_in_sight(world, position, targets))
        hidden += int((~ours).sum())
    assert hidden > 50
