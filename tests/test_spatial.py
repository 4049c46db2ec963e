import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from navsim.spatial import INDEX_MIN_OBJECTS, build_index


def point_distance(centres, p):
    return np.linalg.norm(centres - p, axis=1)


def segment_distance(centres, a, b):
    d = b - a
    length2 = d @ d
    t = np.zeros(len(centres)) if length2 == 0 else np.clip((centres - a) @ d / length2, 0, 1)
    return np.linalg.norm(centres - a - t[:, None] * d, axis=1)


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(0, 3 * INDEX_MIN_OBJECTS),
    cell=st.sampled_from([2.0, 8.0, 13.0]),
    reach=st.floats(0.0, 40.0),
    kind=st.sampled_from(["point", "segment", "vertical", "long"]),
)
def test_queries_return_every_centre_within_reach_in_ascending_order(seed, n, cell, reach, kind):
    rng = np.random.default_rng(seed)
    size = tuple(rng.uniform(5.0, 120.0, 3))
    # some centres outside the volume, as hand-built worlds may have
    centres = rng.uniform(-0.2, 1.2, (n, 3)) * size
    index = build_index(centres, rng.uniform(0.5, 1.5, n), size, cell_m=cell)
    a = rng.uniform(-0.3, 1.3, 3) * size
    b = {
        "point": a,
        "segment": rng.uniform(-0.3, 1.3, 3) * size,
        "vertical": a + np.array([0.0, 0.0, rng.uniform(-30, 30)]),
        "long": a + rng.normal(size=3) * 200.0,
    }[kind]
    found = index.near_point(a, reach) if kind == "point" else index.near_segment(a, b, reach)
    distance = point_distance(centres, a) if kind == "point" else segment_distance(centres, a, b)
    assert np.all(np.diff(found) > 0)
    assert set(np.flatnonzero(distance <= reach)) <= set(found.tolist())
    assert np.all(distance[found] <= reach + 1e-6)  # nothing far is returned either


def test_a_few_objects_share_one_cell_and_many_are_spread():
    rng = np.random.default_rng(0)
    few = build_index(rng.uniform(0, 80, (INDEX_MIN_OBJECTS, 3)), np.ones(400), (80, 80, 24))
    many = build_index(rng.uniform(0, 80, (INDEX_MIN_OBJECTS + 1, 3)), np.ones(401), (80, 80, 24))
    assert few.whole and tuple(few.dims) == (1, 1, 1)
    assert not many.whole and tuple(many.dims) == (10, 10, 3)
    assert many.starts[-1] == INDEX_MIN_OBJECTS + 1


def test_an_empty_world_has_an_empty_index():
    index = build_index(np.zeros((0, 3)), np.zeros(0), (10.0, 10.0, 10.0))
    assert index.max_radius_m == 0.0
    assert index.near_point(np.zeros(3), 100.0).size == 0
    assert index.near_segment(np.zeros(3), np.ones(3), 100.0).size == 0


@pytest.mark.parametrize("reach", [0.0, 1.0])
def test_a_centre_on_the_reach_is_found(reach):
    centres = np.array([[5.0, 5.0, 5.0 + reach], [5.0, 5.0 + 2 * reach + 1.0, 5.0]])
    index = build_index(centres, np.ones(2), (10.0, 10.0, 10.0), cell_m=1.0)
    assert index.near_point(np.array([5.0, 5.0, 5.0]), reach).tolist() == [0]
