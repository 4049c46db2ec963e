"""First-mistake splitting: the spine flies as a detector that is never wrong, a branch follows
it to its one mistake, the weights are the model's probabilities, the known answer is
recovered exactly, the interval covers, and the estimate is the same on any worker count."""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import make_world
from test_estimate import toy_runner, without_timing

from navsim.agents import Agent, resolve_agent
from navsim.cli.main import main
from navsim.config import PerceptionConfig, Scenario
from navsim.episode import run_episode
from navsim.perception.sampler import LabelSampler
from navsim.perception.split import SPLIT_LOG, Split, plan_gaps
from navsim.study import estimate as estimates
from navsim.study.estimate import SplitSeed, branch_probability, estimate, summarize_split
from navsim.world import BG, ID, OOD

ROOT = Path(__file__).resolve().parents[2]
NEAR_ORACLE = resolve_agent(str(ROOT / "benchmarks" / "models" / "near-oracle-3e-3.toml"))


def never_wrong(agent: Agent) -> Agent:
    """The agent with the identity matrix: every label right, the same name and policy."""
    return Agent(agent.name, dataclasses.replace(agent.model, matrix=np.eye(3)))


def test_the_plan_gap_is_the_distance_to_the_polyline_less_radius_and_zone():
    path = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [10.0, 10.0, 0.0]])
    centres = np.array([
        [5.0, 4.0, 0.0],  # above the first segment: 4 m
        [13.0, 5.0, 0.0],  # right of the second: 3 m
        [-3.0, -4.0, 0.0],  # before the start: 5 m to the first point
        [14.0, 13.0, 0.0],  # past the end: 5 m to the last point
        [10.0, 0.0, 7.0],  # above the corner: 7 m
    ])  # fmt: skip
    offsets = np.array([1.0, 0.5, 0.0, 2.0, 12.0])
    expected = np.array([4.0, 3.0, 5.0, 5.0, 7.0]) - offsets
    np.testing.assert_allclose(plan_gaps(centres, offsets, path), expected, atol=1e-12)
    one_point = plan_gaps(centres[:1], offsets[:1], np.array([[5.0, 0.0, 0.0]]))
    np.testing.assert_allclose(one_point, [3.0], atol=1e-12)


@pytest.mark.parametrize("seed", [0, 3])
def test_the_spine_flies_as_a_detector_that_is_never_wrong(seed):
    """Re-derived from another run: the model with the identity matrix draws every label right."""
    spine = Split()
    record = run_episode(Scenario(), NEAR_ORACLE, n_objects=15, seed=seed, split=spine)
    perfect = run_episode(Scenario(), never_wrong(NEAR_ORACLE), n_objects=15, seed=seed)
    assert without_timing(record) == without_timing(perfect)
    assert spine.count == perfect.labels_drawn == spine.logged
    classes = spine.classes[: spine.count]
    p_right = NEAR_ORACLE.model.matrix[classes, classes]
    assert spine.log_weight == pytest.approx(np.log(p_right).sum(), rel=1e-12)
    assert (spine.classes[spine.count :] == -1).all()


def test_a_branch_follows_the_spine_to_its_mistake_and_weighs_its_probability():
    spine = Split()
    run_episode(Scenario(), NEAR_ORACLE, n_objects=15, seed=3, split=spine)
    target = int(np.flatnonzero(spine.classes[: spine.count] == OOD)[2])
    branch = Split(target=target, label=BG)
    run_episode(Scenario(), NEAR_ORACLE, n_objects=15, seed=3, split=branch)
    assert branch.logged == target
    for name in ("classes", "zone_gaps", "plan_gaps", "aheads"):  # the same flight up to b
        np.testing.assert_array_equal(getattr(branch, name)[:target],
                                      getattr(spine, name)[:target])  # fmt: skip
    p = NEAR_ORACLE.model.matrix
    before = spine.classes[:target]
    expected = np.log(p[before, before]).sum() + math.log(p[OOD, BG])
    assert branch.log_weight == pytest.approx(expected, rel=1e-12)


def test_the_compiled_and_the_python_sampler_split_alike():
    rng = np.random.default_rng(8)
    objects = [(tuple(rng.uniform(-25, 25, size=3)), 1.0, cls) for cls in (ID, OOD, BG) * 8]
    world = make_world(objects)
    matrix = np.array([[0.6, 0.3, 0.1], [0.2, 0.5, 0.3], [0.25, 0.25, 0.5]])
    for target, label in ((-1, -1), (7, 2)):
        splits = [Split(target=target, label=label) for _ in range(2)]
        samplers = [
            LabelSampler(
                world, matrix, PerceptionConfig(), seed=1, agent="a", split=split, compiled=compiled
            )  # fmt: skip
            for split, compiled in zip(splits, (True, False), strict=True)
        ]
        walk = np.cumsum(rng.normal(scale=1.5, size=(200, 3)), axis=0)
        heading = np.array([0.0, 1.0, 0.0])
        for k, position in enumerate(walk):
            if k % 40 == 0:
                path = np.vstack([position, rng.uniform(-25, 25, size=(2, 3))])
                for sampler in samplers:
                    sampler.follow(path)
            out = [sampler.perceive(position, heading) for sampler in samplers]
            np.testing.assert_array_equal(out[0], out[1])
            np.testing.assert_array_equal(samplers[0].labels, samplers[1].labels)
        a, b = splits
        assert a.count == b.count > 30 and a.log_weight == b.log_weight
        for name in ("classes", "zone_gaps", "plan_gaps", "aheads"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_split_refuses_a_model_it_cannot_weigh(tmp_path, capsys):
    base = NEAR_ORACLE.model
    binned = dataclasses.replace(base, range_matrices=np.stack([base.matrix] * 2),
                                 range_bins_m=(0.0, 15.0, 30.0))  # fmt: skip
    with pytest.raises(ValueError, match="^rows_by_range: .*expected a model without"):
        estimates.fly_split(Scenario(), Agent("binned", binned), 15, 0, "unsafe")
    drawn = dataclasses.replace(base, counts=base.matrix * 1000, sample="dirichlet")
    assert 'sample = "dirichlet"' in estimates.split_problem(drawn)
    model = tmp_path / "binned.toml"
    text = (ROOT / "benchmarks" / "models" / "near-oracle-3e-3.toml").read_text()
    model.write_text(text.replace('name = "near-oracle-3e-3"', 'name = "binned"') + (
        "\n[rows_by_range]\nrange_bins_m = [0, 15, 30]\n"
        "id = [[0.994, 0.003, 0.003], [0.994, 0.003, 0.003]]\n"
        "ood = [[0.003, 0.994, 0.003], [0.003, 0.994, 0.003]]\n"
        "bg = [[0.003, 0.003, 0.994], [0.003, 0.003, 0.994]]\n"
    ))  # fmt: skip
    argv = ["estimate", "--agent", str(model), "--objects", "15", "--event", "unsafe",
            "--method", "split", "--episodes", "5", "--out", str(tmp_path / "out")]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "rows_by_range: the model 'binned'" in err[0], err
    assert not (tmp_path / "out").exists()


def test_split_refuses_a_tilt_and_a_label_outside_the_model():
    from navsim.perception.proposal import Tilt

    world = make_world([((0.0, 0.0, 0.0), 1.0, OOD)])
    with pytest.raises(ValueError, match="expected no tilt"):
        LabelSampler(world, np.eye(3), PerceptionConfig(), seed=0, agent="a",
                     tilt=Tilt(matrix=None), split=Split())  # fmt: skip
    with pytest.raises(ValueError, match="split.label"):
        LabelSampler(world, np.eye(3), PerceptionConfig(), seed=0, agent="a",
                     split=Split(target=0, label=3))  # fmt: skip
    assert SPLIT_LOG >= 1024


def test_every_branch_flown_recovers_the_toy_probability_exactly(monkeypatch):
    """The toy's one draw: Y = P(ood -> bg) on every seed when every branch is flown."""
    p = 0.003
    monkeypatch.setattr(estimates, "branch_probability", lambda *draw: 1.0)
    result = estimate(toy_runner(p), "split", episodes=5)
    assert result.probability == pytest.approx(p, rel=1e-12)
    assert result.ci95 == pytest.approx((p, p), rel=1e-9)  # no spread: an exact answer
    assert result.episodes == 5 * 2  # each seed: the spine and its one branch (id is impossible)


def test_the_branching_rule_recovers_the_toy_probability_within_its_interval():
    p = 0.003
    result = estimate(toy_runner(p), "split", episodes=400)
    low, high = result.ci95
    assert low <= p <= high, result
    assert result.episodes < 2 * 400  # most seeds fly only their spine (the draw is cold)


def test_the_branching_rule_picks_by_zone_path_and_heading():
    assert branch_probability(OOD, 3.0, -1.0, 0.5) == 1.0  # the path runs into the zone, ahead
    assert branch_probability(OOD, 3.0, -1.0, -0.5) == 0.1  # the same, behind
    assert branch_probability(ID, 5.0, 2.5, 0.1) == 0.3
    assert branch_probability(BG, 1.0, -5.0, 1.0) == estimates.COLD  # no zone to enter
    assert branch_probability(OOD, 20.0, 10.0, 1.0) == estimates.COLD


def test_the_split_interval_covers_95_percent():
    """Seeds whose value is split's: at each draw a branch picked with its chance, ending in the
    event with its rate, weighed p / chance (so a seed's hits per rule are binomial)."""
    rng = np.random.default_rng(11)
    p_mistake, chances, rates = 0.003, np.array([1.0, 0.3, 0.03]), np.array([0.6, 0.2, 0.01])
    draws = np.array([1, 4, 40])  # draws per seed under each rule
    truth = p_mistake * (draws * rates).sum()
    repetitions, n = 2000, 400
    hits = rng.binomial(draws, chances * rates, size=(repetitions, n, 3))
    values = (hits * (p_mistake / chances)).sum(axis=2)
    covered = 0
    for row in values:
        seeds = [SplitSeed(seed=s, value=float(v), flights=1, events=0, draws=0)
                 for s, v in enumerate(row)]  # fmt: skip
        low, high = summarize_split("unsafe", seeds).ci95
        covered += low <= truth <= high
    assert 0.92 <= covered / repetitions <= 0.98


def test_a_split_estimate_is_the_same_on_any_worker_count_and_resumes(tmp_path, capsys):
    argv = ["estimate", "--agent", str(ROOT / "benchmarks/models/near-oracle-3e-3.toml"),
            "--objects", "15", "--event", "unsafe", "--method", "split", "--episodes", "6",
            "--json"]  # fmt: skip
    assert main([*argv, "--jobs", "2", "--out", str(tmp_path)]) == 0
    first = json.loads(capsys.readouterr().out)
    assert main([*argv, "--jobs", "1", "--out", str(tmp_path)]) == 0  # read back
    assert json.loads(capsys.readouterr().out) == first
    assert main(argv) == 0  # flown again in one process: the same
    assert json.loads(capsys.readouterr().out) == first
    assert first["method"] == "split" and first["episodes"] >= 6 and first["ess"] == 6


@pytest.mark.parametrize("flag", [["--once"], ["--within", "20"], ["--defensive", "0.3"]])
def test_split_refuses_the_proposal_options(flag, tmp_path, capsys):
    argv = ["estimate", "--agent", "yolov8-aot-m1", "--objects", "15", "--event", "unsafe",
            "--method", "split", "--episodes", "5", "--out", str(tmp_path / "out"),
            *flag]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{flag[0]}: not with --method split" in err[0], err
    assert not (tmp_path / "out").exists()
