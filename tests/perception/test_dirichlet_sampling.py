import numpy as np
import pytest

from navsim.perception.model import episode_matrix, oracle, three_way
from navsim.seeding import episode_rng

COUNTS = np.array([[16, 3, 1], [4, 12, 4], [1, 5, 14]], dtype=float)


def dirichlet_model(counts, prior=1.0):
    matrix = counts / counts.sum(axis=1, keepdims=True)
    return three_way("counted", matrix, counts=counts, sample="dirichlet", prior=prior)


def draws(model, n, seed=0):
    rng = np.random.default_rng(seed)
    return np.stack([episode_matrix(model, rng) for _ in range(n)])


@pytest.mark.parametrize("prior", [1.0, 0.5])
def test_posterior_draws_have_the_stated_mean_and_spread(prior):
    samples = draws(dirichlet_model(COUNTS, prior), 4000)
    alpha = COUNTS + prior
    total = alpha.sum(axis=1, keepdims=True)
    mean = alpha / total
    std = np.sqrt(alpha * (total - alpha) / (total**2 * (total + 1)))
    np.testing.assert_allclose(samples.sum(axis=2), 1.0, atol=1e-12)
    assert np.all(np.abs(samples.mean(axis=0) - mean) <= 5 * std / np.sqrt(len(samples)))
    np.testing.assert_allclose(samples.std(axis=0), std, rtol=0.1)


def test_spread_shrinks_with_the_counts():
    few = draws(dirichlet_model(COUNTS), 2000).std(axis=0)
    many = draws(dirichlet_model(100 * COUNTS), 2000).std(axis=0)
    assert np.all(many < few / 5)


def test_zero_counts_still_get_probability_from_the_prior():
    counts = np.array([[10, 0, 0], [0, 10, 0], [0, 0, 10]], dtype=float)
    samples = draws(dirichlet_model(counts, prior=1.0), 500)
    assert np.all(samples > 0)
    np.testing.assert_allclose(samples.mean(axis=0)[0], [11 / 13, 1 / 13, 1 / 13], atol=0.02)


def test_draw_comes_from_the_episode_stream():
    model = dirichlet_model(COUNTS)
    same = [episode_matrix(model, episode_rng(5, 60, "counted")) for _ in range(2)]
    np.testing.assert_array_equal(same[0], same[1])
    other_seed = episode_matrix(model, episode_rng(6, 60, "counted"))
    other_agent = episode_matrix(model, episode_rng(5, 60, "other"))
    assert not np.array_equal(same[0], other_seed)
    assert not np.array_equal(same[0], other_agent)


def test_fixed_model_returns_its_matrix_and_leaves_the_stream_alone():
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    model = oracle()
    assert episode_matrix(model, rng) is model.matrix
    assert rng.bit_generator.state == state
    counted_fixed = three_way("c", COUNTS / COUNTS.sum(axis=1, keepdims=True), counts=COUNTS)
    np.testing.assert_array_equal(episode_matrix(counted_fixed, rng), counted_fixed.matrix)
