import numpy as np
import pytest

from navsim.planner.shorten import segment_clearance, shorten_path


def test_segment_clearance_is_the_exact_distance_minus_radius():
    centres = np.array([[5.0, 3.0, 0.0], [20.0, 0.0, 0.0]])
    radii = np.array([1.0, 2.0])
    a, b = np.array([0.0, 0.0, 0.0]), np.array([10.0, 0.0, 0.0])
    # closest: first sphere at perpendicular distance 3 (minus 1), second beyond the end (10 - 2)
    assert segment_clearance(a, b, centres, radii) == pytest.approx(2.0)
    assert segment_clearance(a, b, centres[1:], radii[1:]) == pytest.approx(8.0)
    assert segment_clearance(a, b, centres, np.array([np.nan, np.nan])) == np.inf


def test_collinear_chain_collapses_to_its_ends():
    points = np.array([[float(x), 0.0, 0.0] for x in range(10)])
    out = shorten_path(points, np.zeros((0, 3)), np.zeros(0))
    np.testing.assert_array_equal(out, points[[0, -1]])


def test_corner_around_an_obstacle_is_kept():
    points = np.array([[0, 0, 0], [5, 0, 0], [10, 0, 0], [10, 5, 0], [10, 10, 0]], dtype=float)
    centres, radii = np.array([[6.0, 6.0, 0.0]]), np.array([3.9])
    out = shorten_path(points, centres, radii)
    np.testing.assert_array_equal(out, points[[0, 2, 4]])
    for a, b in zip(out[:-1], out[1:]):
        assert segment_clearance(a, b, centres, radii) >= 0
    # the skipped diagonal would pass 2.68 m from the centre
    assert segment_clearance(points[0], points[3], centres, radii) < 0


def test_consecutive_waypoints_are_kept_even_when_tight():
    points = np.array([[0, 0, 0], [1, 1, 0], [2, 0, 0]], dtype=float)
    out = shorten_path(points, np.array([[1.0, 0.0, 0.0]]), np.array([0.9]))
    np.testing.assert_array_equal(out, points)


@pytest.mark.parametrize("seed", range(4))
def test_shortening_against_the_objects_near_each_segment_keeps_what_testing_all_keeps(seed):
    from navsim.spatial import build_index

    rng = np.random.default_rng(seed)
    size = np.array([400.0, 400.0, 40.0])
    centres = rng.uniform(0.0, 1.0, (2000, 3)) * size
    believed = rng.random(2000) < 0.4
    # the believed ones near a band the path wanders through, as a belief is near the flight
    centres[believed, 1] = rng.uniform(150.0, 250.0, believed.sum())
    radii = np.where(believed, rng.uniform(2.0, 15.0, 2000), np.nan)
    index = build_index(centres, np.ones(2000), tuple(size))
    points = np.cumsum(rng.normal(0.0, 3.0, (400, 3)), axis=0) + np.array([5.0, 200.0, 20.0])
    points[:, 0] = np.linspace(5.0, 395.0, 400)
    low = np.nanmin(centres[believed] - radii[believed, None], axis=0)
    high = np.nanmax(centres[believed] + radii[believed, None], axis=0)
    everything = shorten_path(points, centres, radii)
    near = shorten_path(points, centres, radii, index=index, reach_m=float(np.nanmax(radii)))
    boxed = shorten_path(points, centres, radii, index=index, reach_m=float(np.nanmax(radii)),
                         box_m=np.array([low, high]))  # fmt: skip
    np.testing.assert_array_equal(near, everything)
    np.testing.assert_array_equal(boxed, everything)
    assert 2 < len(everything) < 300
