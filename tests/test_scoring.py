import numpy as np
import pytest
from conftest import make_world

from navsim.config import DroneConfig
from navsim.scoring import OBSTACLE, TRAVERSABLE, UNSEEN, GroundTruthScorer
from navsim.world import BG, ID, OOD

H = 0.02  # sub-step, s
GOAL = np.array([200.0, 0.0, 0.0])  # far away: never reached here


def line(x0, x1, k):
    """k sub-step positions along the x axis from x0 to x1 inclusive."""
    return np.column_stack([np.linspace(x0, x1, k), np.zeros(k), np.zeros(k)])


def scorer_for(objects):
    return GroundTruthScorer(make_world(objects), GOAL, 2.0, H)


def test_an_unseen_object_is_the_cause_of_its_intrusion():
    scorer = scorer_for([((0.0, 0.0, 0.0), 1.0, OOD)])
    scorer.score(line(20.0, 10.0, 11))  # surface 19 .. 9: inside (< 12 m) at x = 12, 11, 10
    assert scorer.first_intrusion_cause == "unseen"
    assert scorer.inside_substeps == 3
    assert scorer.time_by_cause_s()["unseen"] == pytest.approx(3 * H)


def test_a_label_that_keeps_less_than_the_true_zone_is_misclassified():
    scorer = scorer_for([((0.0, 0.0, 0.0), 1.0, OOD), ((0.0, 30.0, 0.0), 1.0, ID)])
    scorer.believe(np.array([0, 1]), np.array([OBSTACLE, TRAVERSABLE]), np.array([3.0, np.nan]),
                   np.array([40.0, 0.0, 0.0]))  # fmt: skip
    scorer.score(line(14.0, 6.0, 9))  # surface 13 .. 5 from the ood object: 7 inside
    assert scorer.first_intrusion_cause == "misclassified"
    assert scorer.time_by_cause_s() == pytest.approx(
        {"unseen": 0.0, "misclassified": 7 * H, "late": 0.0, "trapped": 0.0, "tracking": 0.0}
    )
    assert scorer.min_zone_margin_m == pytest.approx(5.0 - 12.0)
    assert scorer.deepest_intrusion_m == pytest.approx(7.0)


def test_inside_a_zone_believed_around_the_drone_is_trapped_until_it_leaves():
    scorer = scorer_for([((0.0, 0.0, 0.0), 1.0, ID)])
    # the belief forms with the drone 2 m from the surface, inside the 3 m zone
    scorer.believe(np.array([0]), np.array([OBSTACLE]), np.array([3.0]), np.array([3.0, 0, 0]))
    scorer.score(line(3.0, 5.0, 11))  # leaves: surface 2 .. 4
    assert scorer.first_intrusion_cause == "trapped"
    trapped = scorer.time_by_cause_s()["trapped"]
    assert trapped == pytest.approx(5 * H)  # surface 2.0, 2.2, 2.4, 2.6, 2.8
    # back in, with the same belief: now the drone entered a zone it knew about
    scorer.score(line(5.0, 3.0, 11))
    causes = scorer.time_by_cause_s()
    assert causes["trapped"] == pytest.approx(trapped)
    assert causes["tracking"] == pytest.approx(5 * H)


def test_a_zone_crossed_on_a_way_out_of_a_trap_counts_as_the_trap():
    # a 12 m zone forms around the drone (A); on its way out it crosses B's true 3 m zone, a
    # belief that formed far away; once out of every believed zone, B's zone is its own fault
    scorer = scorer_for([((0.0, 0.0, 0.0), 1.0, OOD), ((12.0, 0.0, 0.0), 1.0, ID)])
    scorer.believe(np.array([1]), np.array([OBSTACLE]), np.array([3.0]), np.array([60.0, 0, 0]))
    scorer.believe(np.array([0]), np.array([OBSTACLE]), np.array([12.0]), np.array([5.0, 0, 0]))
    scorer.score(line(5.0, 9.0, 5))  # inside A's zone, and from x = 9 inside B's true zone
    assert scorer.first_intrusion_cause == "trapped"
    scorer.score(line(9.0, 20.0, 12))  # out of A (x = 13) and B (x = 16), on to x = 20
    before = scorer.time_by_cause_s()
    assert before["tracking"] == 0.0
    scorer.score(line(20.0, 15.0, 6))  # back into B's zone with nothing trapping it
    assert scorer.time_by_cause_s()["tracking"] == pytest.approx(1 * H)


def test_a_substep_inside_two_zones_counts_for_both_causes_and_names_the_first_by_precedence():
    scorer = scorer_for([((0.0, 0.0, 0.0), 1.0, OOD), ((4.0, 0.0, 0.0), 0.5, ID)])
    scorer.believe(np.array([1]), np.array([OBSTACLE]), np.array([3.0]), np.array([50.0, 0, 0]))
    scorer.score(np.array([[6.0, 0.0, 0.0]]))  # 5 m from the ood surface, 1.5 m from the id one
    assert scorer.inside_substeps == 1
    assert scorer.first_intrusion_cause == "unseen"  # the ood object was never observed
    causes = scorer.time_by_cause_s()
    assert causes["unseen"] == causes["tracking"] == pytest.approx(H)


def test_hold_counts_the_causes_of_the_rest_position_for_every_substep():
    scorer = scorer_for([((0.0, 0.0, 0.0), 1.0, ID), ((50.0, 0.0, 0.0), 1.0, BG)])
    scorer.believe(np.array([0]), np.array([UNSEEN]), np.array([np.nan]), np.zeros(3))
    scorer.score(np.array([[3.0, 0.0, 0.0]]))
    scorer.hold(np.array([3.0, 0.0, 0.0]), 100)
    assert scorer.inside_substeps == 101
    assert scorer.time_by_cause_s()["unseen"] == pytest.approx(101 * H)
    assert scorer.min_surface_m[2] == pytest.approx(46.0)


def test_a_zone_believed_too_late_to_stop_short_of_it_is_late():
    drone = DroneConfig()
    scorer = GroundTruthScorer(make_world([((0.0, 0.0, 0.0), 1.0, OOD)]), GOAL, 2.0, H, drone)
    # the label forms 1 m outside the 12 m zone with the drone closing at 4 m/s (3.2 m to stop)
    at, moving = np.array([14.0, 0, 0]), np.array([-4.0, 0, 0])
    scorer.believe(np.array([0]), np.array([OBSTACLE]), np.array([12.0]), at, moving)
    scorer.score(line(14.0, 11.0, 16))
    assert scorer.first_intrusion_cause == "late"
    # at rest outside, it could stop short again: the next entry is the controller's
    scorer.score(line(11.0, 14.0, 16))
    scorer.review(np.array([14.0, 0, 0]), np.zeros(3))
    scorer.score(line(14.0, 12.0, 5))  # surface 13 .. 11: two sub-steps inside
    assert scorer.time_by_cause_s()["tracking"] == pytest.approx(2 * H)
    # seen early, the same approach is a controller fault from the first sub-step inside
    early = GroundTruthScorer(make_world([((0.0, 0.0, 0.0), 1.0, OOD)]), GOAL, 2.0, H, drone)
    early.believe(np.array([0]), np.array([OBSTACLE]), np.array([12.0]), at + [10.0, 0, 0],
                  moving)  # fmt: skip
    early.score(line(14.0, 11.0, 16))
    assert early.first_intrusion_cause == "tracking"


def scorer_state(scorer):
    return (
        scorer.min_surface_m.tolist(), scorer.min_zone_margin_m, scorer.inside_substeps,
        scorer.deepest_intrusion_m, scorer.first_intrusion_cause, scorer.time_by_cause_s(),
        scorer._trapped.tolist(), scorer._late.tolist(),
    )  # fmt: skip


# dense: intrusions, traps and late beliefs; sparse: the nearest of a class is often far away,
# so the running minima need the objects beyond the scored neighbourhood
@pytest.mark.parametrize(
    ("side", "n", "seed"), [(150.0, 1500, 0), (150.0, 1500, 1), (2000.0, 450, 2)]
)
def test_scoring_what_is_near_gives_what_scoring_every_object_gives(monkeypatch, side, n, seed):
    from navsim import scoring
    from navsim.config import ScoringConfig, WorldConfig
    from navsim.world import generate_world

    rng = np.random.default_rng(seed)
    size = (side, side, 30.0)
    mid = (side / 2, 15.0)
    config = WorldConfig(size_m=size, start_m=(2.0, *mid), goal_m=(side - 2.0, *mid))
    world = generate_world(config, ScoringConfig(), n, seed)
    assert not world.index.whole
    drone = DroneConfig()
    near = GroundTruthScorer(world, np.array(config.goal_m), 2.0, H, drone)
    every = GroundTruthScorer(world, np.array(config.goal_m), 2.0, H, drone)
    p, v = np.array([side / 2, *mid]), np.zeros(3)
    for step in range(300):
        if step % 5 == 0:  # beliefs form about the objects around the drone
            seen = world.index.near_point(p, 30.0)
            changed = seen[rng.random(seen.size) < 0.3]
            codes = rng.choice([UNSEEN, TRAVERSABLE, OBSTACLE], changed.size)
            zones = np.where(codes == OBSTACLE, rng.choice([3.0, 12.0], changed.size), np.nan)
            for scorer in (near, every):
                scorer.believe(changed, codes, zones, p, v)
        v = np.clip(v + rng.normal(0, 0.8, 3), -4, 4)
        positions = p + np.outer(np.arange(1, 11) * H, v)
        p = positions[-1]
        near.score(positions)
        monkeypatch.setattr(scoring, "SCORING_SLACK_M", 1e6)  # every object within reach
        every.score(positions)
        monkeypatch.setattr(scoring, "SCORING_SLACK_M", 8.0)
        for scorer in (near, every):
            scorer.review(p, v)
        assert scorer_state(near) == scorer_state(every)
    if n > 1000:
        causes = near.time_by_cause_s()
        assert causes["trapped"] > 0 and causes["misclassified"] > 0 and causes["unseen"] > 0
    else:
        assert near.min_surface_m.min() > 30.0
