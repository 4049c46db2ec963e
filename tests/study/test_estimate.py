"""Rare events by importance sampling: exact weights under Q = P, known answers recovered, the
intervals' coverage, resumable and worker-count-independent estimates, and bad input."""

import dataclasses
import json
import sqlite3

import numpy as np
import pytest
from conftest import make_world

from navsim.agents import Agent
from navsim.cli.main import main
from navsim.config import PerceptionConfig, Scenario
from navsim.episode import run_episode
from navsim.perception.library import resolve_model
from navsim.perception.model import PerceptionModel
from navsim.perception.proposal import ProposalError, tilt_for
from navsim.study.estimate import Runner, estimate, is_estimate, mc_estimate
from navsim.world import OOD

# One true unknown obstacle on the straight line from start to goal, and a sensor that draws
# each label once (it never moves 1,000 km, nor turns 180 degrees about the object): labelled
# ood the drone keeps 12 m and is safe, labelled bg it flies into the object. So the episode is
# unsafe exactly when that one draw is the mislabel ood -> bg, with the row's probability p.
TOY_SCENARIO = dataclasses.replace(
    Scenario(), perception=PerceptionConfig(redraw_distance_m=1e6, redraw_angle_deg=180.0)
)
TOY_WORLD = make_world([((40.0, 40.0, 12.0), 1.0, OOD)])


def toy_model(p: float, name: str = "toy") -> PerceptionModel:
    rows = np.array([[1.0, 0.0, 0.0], [0.0, 1.0 - p, p], [0.0, 0.0, 1.0]])
    return PerceptionModel(
        name=name, labels=("id", "ood", "bg"), matrix=rows, clearance_m=(3.0, 12.0, None)
    )


def toy_runner(p: float) -> Runner:
    agent = Agent(name="toy", model=toy_model(p))
    return Runner(TOY_SCENARIO, agent, 1, "unsafe", world=TOY_WORLD)


def without_timing(record) -> dict:
    out = record.to_dict()
    out.pop("wall_s"), out.pop("planner_s")
    return out


@pytest.mark.parametrize("name", ["yolov8-aot-m0", "binary-t075"])
def test_a_proposal_equal_to_the_model_weighs_exactly_one_and_changes_nothing(name):
    model = resolve_model(name)
    agent = Agent(name=model.name, model=model)
    for seed in range(2):
        tilt = tilt_for(model, model)
        tilted = run_episode(Scenario(), agent, n_objects=30, seed=seed, tilt=tilt)
        plain = run_episode(Scenario(), agent, n_objects=30, seed=seed)
        assert without_timing(tilted) == without_timing(plain)
        assert tilt.log_weight == 0.0 and tilt.tilted == 0
        assert tilt.counts.sum() == plain.labels_drawn  # every label drawn through the tilt


def test_a_detection_table_equal_to_the_model_weighs_exactly_one():
    base = resolve_model("yolov8-aot-m1")
    model = dataclasses.replace(
        base, detection=np.array([[0.9, 0.6], [0.8, 0.5], [0.7, 0.4]]), detection_bins_m=(0, 15, 30)
    )
    agent = Agent(name=model.name, model=model)
    tilt = tilt_for(model, model)
    tilted = run_episode(Scenario(), agent, n_objects=30, seed=4, tilt=tilt)
    assert without_timing(tilted) == without_timing(
        run_episode(Scenario(), agent, n_objects=30, seed=4)
    )
    assert tilt.log_weight == 0.0


def test_a_tilt_once_stops_at_its_first_error_and_weighs_only_what_it_tilted():
    model = resolve_model("yolov8-aot-m1")
    uniform = dataclasses.replace(model, matrix=np.full((3, 3), 1 / 3))
    agent = Agent(name=model.name, model=model)
    tilt = tilt_for(model, uniform, once=True)
    record = run_episode(Scenario(), agent, n_objects=30, seed=0, tilt=tilt)
    counts = tilt.counts
    right = np.arange(3)  # id -> id, ood -> ood, bg -> bg
    errors = counts.sum() - counts[np.arange(3), right].sum()
    assert tilt.stopped and errors == 1  # the last tilted draw was the one error
    assert counts.sum() < record.labels_drawn  # every draw after it is the model's
    expected = sum(
        n * (np.log(model.matrix[i, j]) - np.log(1 / 3))
        for (i, j), n in np.ndenumerate(counts)
        if n
    )
    assert tilt.log_weight == pytest.approx(expected, rel=1e-12)


def test_the_toy_world_is_unsafe_exactly_when_its_one_label_is_bg():
    for p, unsafe in ((0.0, False), (1.0, True)):
        flown = toy_runner(p).run(range(3), None)
        assert [f.event for f in flown] == [unsafe] * 3


def test_the_log_weight_is_the_sum_over_the_draws_of_log_p_minus_log_q():
    p, q = 0.01, 0.5
    runner = toy_runner(p)
    flown = runner.run(range(20), tilt_for(runner.agent.model, toy_model(q, "q")))
    for f in flown:
        expected = np.log(p / q) if f.event else np.log((1 - p) / (1 - q))
        assert f.log_weight == pytest.approx(expected, abs=1e-12)
        assert f.tilted == 1 and np.sum(f.counts) == 1


@pytest.mark.parametrize("method", ["is", "ce"])
def test_importance_sampling_recovers_the_known_probability(method):
    # every safe toy episode is as close to the event as any other (one deterministic flight):
    # ce keeps Q = P until a round sees the event (its third, here), then learns from it
    p = 0.003
    runner = toy_runner(p)
    proposal = tilt_for(runner.agent.model, toy_model(0.5, "q")) if method == "is" else None
    result = estimate(runner, method, episodes=300, proposal=proposal, rounds=5, round_episodes=100)
    low, high = result.ci95
    assert low <= p <= high, result
    assert (high - low) / 2 < 0.25 * p  # a tight interval from 300 episodes
    assert result.mc_equivalent_episodes > 10 * result.episodes


def test_a_defensive_mixture_bounds_every_weight_and_recovers_the_probability():
    p, share = 0.01, 0.3
    runner = toy_runner(p)
    runner.defensive = share
    proposal = tilt_for(runner.agent.model, toy_model(0.5, "q"))
    result = estimate(runner, "is", episodes=400, proposal=proposal)
    low, high = result.ci95
    assert low <= p <= high, result
    flown = runner.run(range(400), proposal)  # read back: the estimate's own episodes
    weights = np.exp([f.log_weight for f in flown])
    assert weights.max() <= 1 / share
    # either component: P / (share P + (1 - share) Q) for the one draw, whichever drew it
    for f in flown:
        pq = (p, 0.5) if f.event else (1 - p, 0.5)
        assert np.exp(f.log_weight) == pytest.approx(pq[0] / (share * pq[0] + (1 - share) * pq[1]))


def test_the_intervals_cover_95_percent():
    """Bernoulli(p) events drawn under Q = Bernoulli(q), weighed p/q or (1-p)/(1-q)."""
    rng = np.random.default_rng(7)
    p, q, n, repetitions = 0.01, 0.1, 400, 2000
    covered_is = covered_mc = 0
    for _ in range(repetitions):
        flags = rng.random(n) < q
        log_w = np.where(flags, np.log(p / q), np.log((1 - p) / (1 - q)))
        low, high = is_estimate(flags, log_w)[1]
        covered_is += low <= p <= high
        low, high = mc_estimate(rng.random(n) < 0.2)[1]
        covered_mc += low <= 0.2 <= high
    assert 0.92 <= covered_is / repetitions <= 0.98
    assert 0.92 <= covered_mc / repetitions <= 0.98


def test_an_estimate_is_the_same_on_any_worker_count_and_resumes_from_its_store(tmp_path, capsys):
    argv = ["estimate", "--agent", "binary-t075", "--objects", "15", "--event", "unsafe",
            "--method", "ce", "--rounds", "2", "--round-episodes", "20", "--episodes", "20",
            "--json"]  # fmt: skip
    assert main([*argv, "--jobs", "2", "--out", str(tmp_path)]) == 0
    first = json.loads(capsys.readouterr().out)
    with sqlite3.connect(tmp_path / "estimate.sqlite") as db:
        stored = db.execute("SELECT COUNT(*) FROM episodes").fetchone()[0]
    assert stored == first["episodes"] == 20 * (1 + len(first["rounds"]))
    assert main([*argv, "--jobs", "1", "--out", str(tmp_path)]) == 0  # read back, not flown
    again = json.loads(capsys.readouterr().out)
    assert again == first
    assert main(argv) == 0  # no store: flown again, the same
    assert json.loads(capsys.readouterr().out) == first
    assert {"event", "method", "probability", "ci95", "episodes", "ess"} <= set(first)
    assert "mc_equivalent_episodes" in first


def test_a_proposal_must_keep_possible_what_the_model_allows():
    model = resolve_model("yolov8-aot-m1")
    rows = model.matrix.copy()
    rows[1] = [0.0, 1.0, 0.0]  # ood -> id and ood -> bg impossible under Q
    with pytest.raises(ProposalError, match=r"^rows\.ood\[id\]: 0, expected a probability > 0"):
        tilt_for(model, dataclasses.replace(model, matrix=rows))


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--method", "is", "--proposal", "binary-t025"], "--proposal: binary-t025: labels:"),
        (["--method", "is"], "--method is: expected --proposal MODEL"),
        (["--proposal", "oracle"], "--proposal: only with --method is"),
        (["--method", "is", "--proposal", "oracle"], "rows.id[ood]: 0, expected a probability"),
        (["--event", "crash"], "invalid choice: 'crash'"),
        (["--elite", "1.5"], "--elite: expected a number in (0, 1]"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(extra, needle, tmp_path, capsys):
    argv = ["estimate", "--agent", "yolov8-aot-m1", "--objects", "15", "--event", "unsafe",
            "--episodes", "5", "--out", str(tmp_path / "out")]  # fmt: skip
    if "--event" in extra:
        argv = [a for a in argv if a not in ("--event", "unsafe")]
    assert main([*argv, *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert not (tmp_path / "out").exists()
