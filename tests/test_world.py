import numpy as np
import pytest

from navsim.config import ScoringConfig, WorldConfig
from navsim.world import BG, ID, OOD, class_counts, generate_world


@pytest.mark.parametrize(
    ("n", "expected"),
    [
        (0, (0, 0, 0)),
        (1, (1, 0, 0)),
        (2, (1, 1, 0)),
        (3, (1, 1, 1)),
        (7, (3, 2, 2)),
        (60, (20, 20, 20)),
    ],
)
def test_equal_parts_with_remainder_to_id_then_ood(n, expected):
    assert class_counts(n) == expected
    world = generate_world(WorldConfig(), ScoringConfig(), n, seed=0)
    assert tuple(int((world.classes == c).sum()) for c in (ID, OOD, BG)) == expected


def test_objects_lie_in_the_volume_with_radii_in_range():
    config = WorldConfig()
    world = generate_world(config, ScoringConfig(), 240, seed=5)
    assert np.all(world.centres_m >= 0) and np.all(world.centres_m <= np.array(config.size_m))
    assert np.all((world.radii_m >= 0.5) & (world.radii_m <= 1.5))
    np.testing.assert_array_equal(world.physical, world.classes != BG)


def test_start_and_goal_lie_outside_every_true_zone():
    config, scoring = WorldConfig(), ScoringConfig()
    for seed in range(30):
        world = generate_world(config, scoring, 120, seed)
        for point in (config.start_m, config.goal_m):
            surface = np.linalg.norm(world.centres_m - np.array(point), axis=1) - world.radii_m
            zoned = ~np.isnan(world.zones_m)
            assert np.all(surface[zoned] >= world.zones_m[zoned])


def test_centres_are_uniform_in_the_volume():
    from scipy import stats

    config = WorldConfig()
    world = generate_world(config, ScoringConfig(zone_ood_m=0.0, zone_id_m=0.0), 3000, seed=1)
    for axis, size in enumerate(config.size_m):
        assert stats.kstest(world.centres_m[:, axis] / size, "uniform").pvalue > 1e-3


def test_same_inputs_same_world_whatever_ran_before():
    config, scoring = WorldConfig(), ScoringConfig()
    first = generate_world(config, scoring, 60, seed=3)
    generate_world(config, scoring, 90, seed=4)
    np.random.default_rng(0).random(100)
    again = generate_world(config, scoring, 60, seed=3)
    np.testing.assert_array_equal(first.centres_m, again.centres_m)
    np.testing.assert_array_equal(first.radii_m, again.radii_m)
    np.testing.assert_array_equal(first.classes, again.classes)


def test_different_seeds_give_different_worlds():
    config, scoring = WorldConfig(), ScoringConfig()
    worlds = [generate_world(config, scoring, 30, seed) for seed in range(10)]
    for i in range(len(worlds)):
        for j in range(i + 1, len(worlds)):
            assert not np.allclose(worlds[i].centres_m, worlds[j].centres_m)


def test_negative_object_count_is_rejected():
    with pytest.raises(ValueError, match=">= 0"):
        generate_world(WorldConfig(), ScoringConfig(), -1, seed=0)


@pytest.mark.parametrize(
    ("section", "field", "value"),
    [
        ("PerceptionConfig", "range_m", 0.0),
        ("PerceptionConfig", "redraw_angle_deg", 200.0),
        ("PlannerConfig", "cell_m", 0.0),
        ("PlannerConfig", "max_expansions", -1),
        ("PlannerConfig", "escape_weight", 0.5),
        ("PlannerConfig", "body_allowance_m", float("inf")),
        ("ScoringConfig", "zone_to", "skin"),
        ("ScoringConfig", "time_limit_s", float("inf")),
        ("WorldConfig", "goal_radius_m", 0.0),
    ],
)
def test_config_sections_reject_out_of_range_values(section, field, value):
    import navsim.config as config

    with pytest.raises(ValueError, match=field):
        getattr(config, section)(**{field: value})


def test_zones_to_the_drones_surface_grow_by_its_radius_and_keep_start_and_goal_clear():
    surface = ScoringConfig(zone_to="surface")
    with pytest.raises(ValueError, match="drone's radius"):
        generate_world(WorldConfig(), surface, 30, 0)
    centre = generate_world(WorldConfig(), ScoringConfig(), 30, 0)
    grown = generate_world(WorldConfig(), surface, 30, 0, drone_radius_m=0.25)
    np.testing.assert_allclose(grown.zones_m, centre.zones_m + 0.25)
    ends = np.array([WorldConfig().start_m, WorldConfig().goal_m])
    for world in (centre, grown):
        zoned = ~np.isnan(world.zones_m)
        surface_distance = (
            np.linalg.norm(world.centres_m[zoned][:, None] - ends[None], axis=2)
            - world.radii_m[zoned][:, None]
        )
        assert np.all(surface_distance >= world.zones_m[zoned][:, None])


def reference_world(config, scoring, n_objects, seed):
    """The draws one object at a time, as rng.uniform calls (the compiled loop's reference)."""
    from navsim.config import TRUE_CLASSES
    from navsim.seeding import world_rng

    classes = generate_world(config, scoring, n_objects, seed).classes
    zones = [scoring.zone(TRUE_CLASSES[c]) for c in classes]
    rng = world_rng(seed, n_objects)
    size = np.asarray(config.size_m, dtype=float)
    ends = np.array([config.start_m, config.goal_m], dtype=float)
    centres, radii = np.empty((n_objects, 3)), np.empty(n_objects)
    for i in range(n_objects):
        while True:
            centre = rng.uniform(0.0, 1.0, 3) * size
            radius = rng.uniform(*config.radius_range_m)
            if zones[i] is None or np.all(
                np.linalg.norm(ends - centre, axis=1) >= radius + zones[i]
            ):
                break
        centres[i], radii[i] = centre, radius
    return centres, radii


@pytest.mark.parametrize(
    ("size", "n", "seed"), [((80.0, 80.0, 24.0), 240, 3), ((20.0, 20.0, 10.0), 300, 1)]
)
def test_the_compiled_placement_draws_what_one_draw_at_a_time_does(size, n, seed):
    # the small box rejects most draws near its start and goal: many redraws, several blocks
    config = WorldConfig(
        size_m=size, start_m=(2.0, size[1] / 2, 5.0), goal_m=(18.0, size[1] / 2, 5.0)
    )
    world = generate_world(config, ScoringConfig(), n, seed)
    centres, radii = reference_world(config, ScoringConfig(), n, seed)
    np.testing.assert_array_equal(world.centres_m, centres)
    np.testing.assert_array_equal(world.radii_m, radii)
