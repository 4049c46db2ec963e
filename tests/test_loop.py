"""The compiled loop of steady steps (navsim.loop) gives the Python loop's records exactly."""

import dataclasses

import numpy as np
import pytest
from conftest import make_world

from navsim.agents import Agent, resolve_agent
from navsim.config import PerceptionConfig, WorldConfig
from navsim.episode import Autopilot, Episode, SteadyLoop, Trace, run_episode
from navsim.perception.model import three_way
from navsim.perception.proposal import tilt_for
from navsim.physics import WINDOW_M
from navsim.stages import GuardedTracker, VoxelBelief, VoxelPlanner
from navsim.study.scenario import DEFAULT_SCENARIO, load_scenario
from navsim.world import ID, OOD

TIMING = ("planner_s", "wall_s")
PAPER = load_scenario(DEFAULT_SCENARIO)


def record(result):
    return {k: v for k, v in result.to_dict().items() if k not in TIMING}


def both_loops(scenario, agent, n, seed, **kwargs):
    """The record flown with the compiled steady steps, and with every step in Python."""
    fast = run_episode(scenario, agent, n_objects=n, seed=seed, **kwargs)
    slow = run_episode(scenario, agent, n_objects=n, seed=seed, compiled=False, **kwargs)
    return record(fast), record(slow)


@pytest.mark.parametrize("agent", sorted(PAPER.agents))
@pytest.mark.parametrize("n", [30, 120, 240])
def test_every_default_agent_gets_the_same_record_from_both_loops(agent, n):
    for seed in (0, 1):
        fast, slow = both_loops(PAPER.scenario, PAPER.agents[agent], n, seed)
        assert fast == slow, (agent, n, seed)


def noisy_agent(name, **perception):
    matrix = np.array([[0.7, 0.2, 0.1], [0.3, 0.5, 0.2], [0.2, 0.3, 0.5]])
    return Agent(name, three_way(name, matrix), PerceptionConfig(**perception))


@pytest.mark.parametrize(
    "agent",
    [
        noisy_agent("keep", redraw_keep_probability=0.6),
        noisy_agent("forget", remember_out_of_range=False),
        noisy_agent("short-range", range_m=12.0, redraw_distance_m=2.0),
        PAPER.agents["yolov8-aot-m0"],
    ],
    ids=lambda agent: agent.name,
)
def test_sensing_options_get_the_same_record_from_both_loops(agent):
    for n, seed in ((60, 2), (120, 3), (180, 4)):
        fast, slow = both_loops(PAPER.scenario, agent, n, seed)
        assert fast == slow, (agent.name, n, seed)


def test_the_sensing_scenarios_agents_get_the_same_record_from_both_loops():
    """Detection tables, a field of view, occlusion, and all of them together."""
    sensing = load_scenario(DEFAULT_SCENARIO.parent / "sensing.toml")
    for name in ("oracle-detect", "m0-detect", "m0-fov90", "m0-occluded", "oracle-all"):
        for n, seed in ((60, 0), (90, 5)):
            fast, slow = both_loops(sensing.scenario, sensing.agents[name], n, seed)
            assert fast == slow, (name, n, seed)


def test_collisions_get_the_same_record_from_both_loops():
    """A blind agent flies into what it does not see: the contact is read from MuJoCo."""
    blind = Agent("blind", three_way("blind", np.tile([0.0, 0.0, 1.0], (3, 1))))
    collided = 0
    for seed in range(4):
        fast, slow = both_loops(PAPER.scenario, blind, 240, seed)
        assert fast == slow, seed
        collided += fast["collided"]
    assert collided >= 2


def test_a_windowed_world_gets_the_same_record_from_both_loops():
    """More than 400 id/ood objects: MuJoCo's window moves, in Python, between steady steps."""
    base = PAPER.scenario
    world = WorldConfig(size_m=(320.0, 80.0, 24.0), start_m=(5.0, 40.0, 12.0),
                        goal_m=(315.0, 40.0, 12.0))  # fmt: skip
    scenario = dataclasses.replace(base, world=world)
    fast, slow = both_loops(scenario, PAPER.agents["oracle"], 660, 1)
    assert fast == slow
    assert fast["path_length_m"] > 2 * WINDOW_M  # the window moved at least twice


def test_a_users_planner_flies_the_compiled_loop_to_the_same_record():
    class Planner(VoxelPlanner):
        """navsim's planner under another class: a user's own."""

    agent = PAPER.agents["frcnn-aot-m1"]
    for n, seed in ((60, 1), (120, 2)):
        fast = run_episode(PAPER.scenario, agent, n_objects=n, seed=seed,
                           planner=Planner(PAPER.scenario))  # fmt: skip
        slow = run_episode(PAPER.scenario, agent, n_objects=n, seed=seed, compiled=False)
        assert record(fast) == record(slow)


def test_most_steps_of_a_clear_flight_are_flown_compiled(monkeypatch):
    """The oracle at N = 30 perceives in Python only where labels change or it replans."""
    started = []
    perceive = Episode.perceive

    def counted(self, **kwargs):
        started.append(kwargs.get("observed") is None)
        return perceive(self, **kwargs)

    monkeypatch.setattr(Episode, "perceive", counted)
    result = run_episode(PAPER.scenario, PAPER.agents["oracle"], n_objects=30, seed=0)
    steps = round(result.time_s / PAPER.scenario.drone.dt_s)
    assert result.completed and steps > 100
    assert len(started) < steps / 3


def test_traces_and_a_users_controller_take_the_python_loop():
    scenario, agent = PAPER.scenario, PAPER.agents["oracle"]
    episode = Episode(scenario, agent, n_objects=30, seed=0)
    assert SteadyLoop.of(episode, Autopilot(episode)) is not None
    traced = Episode(scenario, agent, n_objects=30, seed=0, trace=Trace())
    assert SteadyLoop.of(traced, Autopilot(traced)) is None

    class Controller(GuardedTracker):
        """navsim's controller under another class: a user's own."""

    own = Episode(scenario, agent, n_objects=30, seed=0)
    pilot = Autopilot(own, controller=Controller(scenario, own.belief))
    assert SteadyLoop.of(own, pilot) is None


def test_a_hand_built_world_flies_the_same_both_ways():
    world = make_world([((30.0, 40.0, 12.0), 1.0, ID), ((50.0, 41.0, 12.0), 2.0, OOD)])
    agent = resolve_agent("oracle")
    fast, slow = both_loops(PAPER.scenario, agent, 2, 0, world=world)
    assert fast == slow and fast["completed"]


def tilted_twice(agent, proposal, n, seed, **options):
    """(record, weight, tilted draws, label counts, stopped) under ``proposal``, both loops."""
    out = []
    for compiled in (True, False):
        tilt = tilt_for(agent.model, proposal, **options)
        result = run_episode(PAPER.scenario, agent, n_objects=n, seed=seed, tilt=tilt,
                             compiled=compiled)  # fmt: skip
        out.append((record(result), tilt.log_weight, tilt.tilted, tilt.counts.tolist(),
                    tilt.stopped))  # fmt: skip
    return out


@pytest.mark.parametrize(
    "options", [{}, {"once": True}, {"within_m": 12.0}], ids=["all", "once", "within"]
)
def test_a_proposal_draws_and_weighs_the_same_in_both_loops(options):
    model = PAPER.agents["yolov8-aot-m0"].model
    agent = Agent(model.name, model)
    proposal = dataclasses.replace(model, matrix=np.full((3, 3), 1 / 3))
    tilted = 0
    for n, seed in ((60, 0), (120, 1)):
        fast, slow = tilted_twice(agent, proposal, n, seed, **options)
        assert fast == slow, (options, n, seed)  # the weight bit for bit, not approximately
        tilted += fast[2]
    assert tilted >= 2  # draws were tilted (with once: until the first error)


def test_a_proposal_with_detection_and_range_tables_draws_the_same_in_both_loops():
    model = dataclasses.replace(
        PAPER.agents["yolov8-aot-m1"].model,
        detection=np.array([[0.9, 0.6], [0.8, 0.5], [0.7, 0.4]]), detection_bins_m=(0, 15, 30),
    )  # fmt: skip
    agent = Agent(model.name, model)
    proposal = dataclasses.replace(model, detection=np.array([[0.6, 0.4], [0.5, 0.3], [0.5, 0.2]]),
                                   matrix=np.full((3, 3), 1 / 3))  # fmt: skip
    fast, slow = tilted_twice(agent, proposal, 60, 3)
    assert fast == slow and fast[2] > 10
    nominal = tilt_for(model, proposal).drawing(nominal=True)  # a defensive mixture's P part
    other = tilt_for(model, proposal).drawing(nominal=True)
    results = [
        run_episode(PAPER.scenario, agent, n_objects=60, seed=3, tilt=t, compiled=c)
        for t, c in ((nominal, True), (other, False))
    ]
    assert record(results[0]) == record(results[1])
    assert (nominal.log_weight, nominal.tilted) == (other.log_weight, other.tilted)


def test_a_label_outside_the_models_labels_is_refused_by_the_compiled_belief():
    """The compiled bookkeeping checks its index as numpy would, instead of reading past it."""
    world = make_world([((30.0, 40.0, 12.0), 1.0, ID)])
    belief = VoxelBelief(PAPER.scenario, PAPER.agents["oracle"], world)
    for label in (3, -2):
        with pytest.raises(IndexError, match="label"):
            belief.update(np.array([0]), np.array([label]))
    update = belief.update(np.array([0]), np.array([0]))  # id: an obstacle with a zone
    assert update.codes.tolist() == [2] and update.new_obstacles.tolist() == [0]
