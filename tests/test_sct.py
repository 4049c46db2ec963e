"""SCT's reference time T*: the arc length to the goal ball and the bang-coast bound."""

import math

import numpy as np
import pytest

from navsim.agents import resolve_agent
from navsim.config import Scenario, WorldConfig
from navsim.episode import generated_truth_reference, run_episode, truth_reference
from navsim.scoring import min_completion_time_s, path_length_to_ball
from navsim.world import generate_world


def test_arc_length_to_the_ball_by_hand():
    straight = np.array([[0.0, 0, 0], [5.0, 0, 0]])
    assert path_length_to_ball(straight, [5.0, 0, 0], 2.0) == pytest.approx(3.0)  # radial: L - r
    assert path_length_to_ball(straight, [0.5, 0, 0], 2.0) == 0.0  # starts inside
    assert math.isnan(path_length_to_ball(straight, [5.0, 9.0, 0], 2.0))  # never comes close
    # passes within the radius on its first segment, before turning to the centre's side
    bend = np.array([[0.0, 0, 0], [10.0, 0, 0], [10.0, 10.0, 0]])
    centre = [10.0, 1.0, 0.0]
    assert path_length_to_ball(bend, centre, 2.0) == pytest.approx(10.0 - math.sqrt(3.0))
    assert path_length_to_ball(bend, centre, 1.0) == pytest.approx(10.0)  # touches at the corner
    repeated = np.array([[0.0, 0, 0], [0.0, 0, 0], [4.0, 0, 0]])  # a zero-length segment
    assert path_length_to_ball(repeated, [4.0, 0, 0], 1.0) == pytest.approx(3.0)


def test_arc_length_never_exceeds_length_minus_radius():
    rng = np.random.default_rng(5)
    for _ in range(300):
        chain = rng.uniform(0, 20, (rng.integers(2, 7), 3))
        goal = chain[-1]
        radius = rng.uniform(0.1, 4.0)
        length = np.linalg.norm(np.diff(chain, axis=0), axis=1).sum()
        s = path_length_to_ball(chain, goal, radius)
        assert 0.0 <= s <= max(0.0, length - radius) + 1e-9
        if np.linalg.norm(chain[0] - goal) > radius:  # the entry point lies on the sphere
            travelled, k = 0.0, 0
            lengths = np.linalg.norm(np.diff(chain, axis=0), axis=1)
            while k < len(lengths) and travelled + lengths[k] < s - 1e-12:
                travelled += lengths[k]
                k += 1
            step = chain[k + 1] - chain[k]
            point = chain[k] + step * (s - travelled) / max(lengths[k], 1e-300)
            assert np.linalg.norm(point - goal) == pytest.approx(radius, abs=1e-9)


def test_t_star_is_the_closed_form_of_a_straight_path():
    # empty world: the ground-truth chain is the straight 76 m line from start to goal; the
    # mission completes 2 m before the goal point, after s = 74 m. From rest: 1.6 s to reach
    # 4 m/s at 2.5 m/s^2 over v^2 / 2a = 3.2 m, then (74 - 3.2) / 4 s at full speed.
    scenario = Scenario()
    truth = truth_reference(scenario, generate_world(scenario.world, scenario.scoring, 0, 0))
    np.testing.assert_allclose(truth.witness_m, [scenario.world.start_m, scenario.world.goal_m])
    v, a = scenario.drone.max_speed_mps, scenario.drone.max_accel_mps2
    closed_form = v / a + (76.0 - 2.0 - v * v / (2 * a)) / v
    assert closed_form == pytest.approx(19.3)
    truth = generated_truth_reference(scenario, 0, 0)
    assert (truth.path_m, truth.min_time_s) == pytest.approx((76.0, closed_form))
    # a mission shorter than the ramp never reaches full speed: T* = sqrt(2 s / a)
    short = Scenario(world=WorldConfig(start_m=(10.0, 40.0, 12.0), goal_m=(13.0, 40.0, 12.0)))
    truth = generated_truth_reference(short, 0, 0)
    assert (truth.path_m, truth.min_time_s) == pytest.approx((3.0, math.sqrt(2 * 1.0 / a)))
    # other limits
    chain = np.array([[0.0, 0, 0], [100.0, 0, 0]])
    fastest = min_completion_time_s(chain, chain[-1], 5.0, max_accel_mps2=1.0, max_speed_mps=10.0)
    assert fastest == pytest.approx(10.0 + (95.0 - 50.0) / 10.0)


def test_no_flight_is_much_faster_than_t_star():
    # T* is taken along the witness, which keeps 0.5 m outside every true zone; the oracle may
    # pass closer, so it can beat T* by the little that buys (SCT caps at 1), never by much
    scenario = Scenario()
    oracle = resolve_agent("oracle")
    for n, seed in [(0, 0), (15, 1), (30, 2)]:
        fastest = generated_truth_reference(scenario, n, seed).min_time_s
        record = run_episode(scenario, oracle, n_objects=n, seed=seed)
        assert record.completed
        assert record.time_s >= (fastest - 1e-9 if n == 0 else 0.98 * fastest)
    record = run_episode(scenario, oracle, n_objects=0, seed=0)
    assert 19.3 <= record.time_s < 20.5  # close: it only loses speed braking for the goal
