import json
import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from navsim.agents import resolve_agent
from navsim.config import Scenario
from navsim.episode import run_episode
from navsim.planner import Occupancy, Plan, PlanResult, VoxelGrid, plan_path
from navsim.planner.check import (
    EpisodePlanChecker,
    FreeSpace,
    belief_inflated_radii,
    check_path,
    check_query,
    no_path_certificate,
    solve_ompl,
    summarize,
)
from navsim.world import BG, ID, OOD, World

pytest.importorskip("ompl")

SCENARIO = Scenario()
START = np.array(SCENARIO.world.start_m)
GOAL = np.array(SCENARIO.world.goal_m)
TIME_LIMIT_S = 0.5


def hand_built(objects) -> World:
    """A world from (centre, radius, class) triples with the paper's zones."""
    zone = {ID: 3.0, OOD: 12.0, BG: math.nan}
    return World(
        config=SCENARIO.world,
        centres_m=np.array([o[0] for o in objects], dtype=float).reshape(-1, 3),
        radii_m=np.array([o[1] for o in objects], dtype=float),
        classes=np.array([o[2] for o in objects], dtype=np.int8),
        zones_m=np.array([zone[o[2]] for o in objects], dtype=float),
    )


FIXED_WORLDS = {
    "empty": [],
    "one id on the line": [((40, 40, 12), 1.0, ID)],
    "ids and an ood": [
        ((20, 41, 12), 1.2, ID),
        ((40, 38, 13), 0.8, ID),
        ((58, 42, 11), 1.5, ID),
        ((50, 30, 10), 1.0, OOD),
    ],
    "ood off the line": [((40, 52, 12), 1.0, OOD), ((25, 40, 4), 0.7, ID), ((60, 40, 20), 1.1, ID)],
    "bg on the line": [((30, 40, 12), 1.5, BG), ((50, 40, 12), 1.5, BG), ((40, 41, 12), 1.0, ID)],
    "slalom": [
        ((20, 38, 12), 1.0, ID),
        ((35, 43, 12), 1.0, ID),
        ((50, 37, 12), 1.0, ID),
        ((65, 42, 12), 1.0, ID),
    ],
}

# Unknown objects (12 m clearance, 13 m inflated) every 6 m across x = 40: their union spans
# the whole 80 x 24 m cross-section, at least 8 m thick at the seams.
WALL = [((40, y, 12), 1.0, OOD) for y in range(0, 81, 6)]


def oracle_radii(world: World) -> np.ndarray:
    return belief_inflated_radii(SCENARIO, world, "oracle", seed=0)


@pytest.fixture(scope="module")
def fixed_world_checks():
    return [
        check_query(
            SCENARIO, hand_built(o), oracle_radii(hand_built(o)), seed=0, time_limit_s=TIME_LIMIT_S
        )
        for o in FIXED_WORLDS.values()
    ]


def test_fixed_worlds_agree_and_every_astar_path_is_valid(fixed_world_checks):
    assert [q.verdict for q in fixed_world_checks] == ["both"] * len(FIXED_WORLDS)
    assert all(q.astar_valid for q in fixed_world_checks)
    summary = summarize(len(FIXED_WORLDS), fixed_world_checks)
    assert summary.agreement == 1.0 and not summary.failed


def test_fixed_worlds_median_length_ratio_is_at_most_1_05(fixed_world_checks):
    ratios = [q.ratio for q in fixed_world_checks]
    assert np.median(ratios) <= 1.05
    # OMPL's path is a real path in F: never shorter than the straight line.
    assert all(q.ompl_length_m >= np.linalg.norm(GOAL - START) - 1e-9 for q in fixed_world_checks)


def test_empty_world_both_fly_the_straight_line(fixed_world_checks):
    empty = fixed_world_checks[0]
    straight = float(np.linalg.norm(GOAL - START))
    assert empty.astar_length_m == pytest.approx(straight)
    assert empty.ompl_length_m == pytest.approx(straight, rel=1e-5)


def test_wall_gives_no_path_from_both():
    world = hand_built(WALL)
    radii = oracle_radii(world)
    free = FreeSpace.from_belief(SCENARIO.world.size_m, world.centres_m, radii)
    assert free.contains(START) and free.contains(GOAL)
    query = check_query(SCENARIO, world, radii, seed=0, time_limit_s=TIME_LIMIT_S)
    assert not query.astar_path and not query.ompl_path
    assert query.proven_no_path and query.verdict == "neither"


def test_certificate_is_not_fooled_by_a_wall_with_a_hole():
    world = hand_built([o for o in WALL if o[0][1] not in (36, 42)])
    free = FreeSpace.from_belief(SCENARIO.world.size_m, world.centres_m, oracle_radii(world))
    assert not no_path_certificate(free, START, GOAL)
    assert solve_ompl(free, START, GOAL, time_limit_s=TIME_LIMIT_S).solved


def test_goal_voxel_blocked_by_the_margin_only_is_conservative_not_a_failure():
    # A known object 4.5 m above the goal: the goal is 0.5 m outside its 4 m inflated sphere
    # (free in F) but its voxel's centre is inside the 4 m + margin blocking sphere.
    world = hand_built([((78, 40, 16.5), 1.0, ID)])
    query = check_query(SCENARIO, world, oracle_radii(world), seed=0, time_limit_s=TIME_LIMIT_S)
    assert not query.astar_path and query.ompl_path and query.ompl_2m_path is False
    assert query.verdict == "conservative"
    assert not summarize(1, [query]).failed


def test_motion_validators_do_not_cut_corners():
    free = FreeSpace(
        SCENARIO.world.size_m, np.array([[40.0, 40.0, 12.0]]), np.array([4.0]), np.array([7])
    )
    dip = 0.01  # the segment's midpoint lies 1 cm inside the sphere, both ends far outside
    a, b = np.array([30.0, 44.0 - dip, 12.0]), np.array([50.0, 44.0 - dip, 12.0])
    rejected = check_path(free, np.array([a, b]))
    assert not rejected.exact_valid and not rejected.discrete_valid and not rejected.valid
    assert rejected.first_invalid == 0 and rejected.closest_object == 7
    assert rejected.min_gap_m == pytest.approx(-dip)
    tangent = check_path(free, np.array([a + [0, dip, 0], b + [0, dip, 0]]))
    assert tangent.valid and tangent.min_gap_m == pytest.approx(0.0, abs=1e-9)


def test_path_leaving_the_volume_is_invalid():
    free = FreeSpace.from_belief(SCENARIO.world.size_m, np.zeros((0, 3)), np.zeros(0))
    assert not check_path(free, np.array([START, [2.0, 40.0, 30.0]])).valid


def test_episode_plan_checker_validates_every_plan():
    world = hand_built(FIXED_WORLDS["ids and an ood"])
    checker = EpisodePlanChecker(SCENARIO, world)
    result = run_episode(
        SCENARIO, resolve_agent("oracle"), n_objects=world.n_objects, seed=0, world=world,
        on_plan=checker,
    )  # fmt: skip
    assert result.outcome == "goal"
    assert len(checker.plans) == result.replans - result.plan_failures >= 1
    assert checker.all_valid
    line = checker.summary()
    assert "\n" not in line and f"{len(checker.plans)}/{len(checker.plans)} plans valid" in line


def test_episode_plan_checker_on_a_generated_world():
    checker = EpisodePlanChecker.for_episode(SCENARIO, n_objects=15, seed=1)
    agent = resolve_agent("oracle")
    result = run_episode(
        SCENARIO, agent, n_objects=15, seed=1, world=checker.world, on_plan=checker
    )
    plain = run_episode(SCENARIO, agent, n_objects=15, seed=1)
    assert (result.outcome, result.time_s, result.path_length_m) == (
        plain.outcome,
        plain.time_s,
        plain.path_length_m,
    )
    assert checker.plans and checker.all_valid, checker.summary()


def test_episode_plan_checker_reports_an_invalid_plan():
    world = hand_built([((40, 40, 12), 1.0, ID)])
    checker = EpisodePlanChecker(SCENARIO, world)
    through = Plan(
        waypoints_m=np.array([START, GOAL]),
        grid=PlanResult(path=np.zeros((2, 3), dtype=np.int64), cost=76.0, expansions=0),
    )
    checker(1.0, through, np.array([4.0]))
    assert not checker.all_valid
    assert "INVALID at t = 1.0 s" in checker.summary() and "object 0" in checker.summary()


def test_escape_from_inside_a_believed_sphere_is_validated_from_the_first_waypoint_outside():
    # The drone sits 2 m from a believed unknown object (13 m inflated), as after a label flip.
    world = hand_built([((40, 40, 12), 1.0, OOD)])
    position = np.array([40.0, 42.0, 12.0])
    radii = oracle_radii(world)
    grid = VoxelGrid(SCENARIO.world.size_m, SCENARIO.planner.cell_m)
    occupancy = Occupancy(grid, world.centres_m)
    occupancy.set(np.arange(1), radii + grid.margin_m)
    plan = plan_path(occupancy, position, GOAL, world.centres_m)
    assert plan is not None
    checker = EpisodePlanChecker(SCENARIO, world)
    checker(0.0, plan, radii)
    (record,) = checker.plans
    assert record.escape and record.inside and record.validated_from >= 1
    assert record.check.valid, checker.summary()
    assert "1 from inside a believed sphere" in checker.summary()


def run_quietly(code: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=120
    )


def test_ompl_output_does_not_reach_the_terminal():
    library = run_quietly(
        """
        import numpy as np
        from navsim.planner.check import FreeSpace, check_path, solve_ompl
        free = FreeSpace.from_belief((80.0, 80.0, 24.0), np.array([[40.0, 40.0, 12.0]]), [4.0])
        kept = []
        for planner in ("bitstar", "rrtstar", "prmstar"):
            result = solve_ompl(free, [2, 40, 12], [78, 40, 12], planner=planner, time_limit_s=0.2)
            kept.append((result, check_path(free, result.path_m)))
        print("done", all(r.solved and c.valid for r, c in kept))
        """
    )
    assert library.returncode == 0, library.stderr
    assert library.stdout == "done True\n" and library.stderr == ""
    command = run_quietly(
        """
        import sys
        from navsim.cli.main import main
        sys.exit(main(["check-planner", "--worlds", "1", "--objects", "15", "--time-limit",
                       "0.2", "--json", "--no-progress"]))
        """
    )
    assert command.stderr == ""  # nothing of OMPL's (nor a progress bar: --no-progress)
    assert command.returncode == 0
    document = json.loads(command.stdout)
    assert command.stdout.count("\n") == 1
    assert document["summaries"][0]["n_objects"] == 15 and not document["failed"]


def test_without_ompl_the_command_says_what_to_install_and_navsim_still_imports():
    result = run_quietly(
        """
        import sys
        sys.modules["ompl"] = None  # makes `import ompl` raise ImportError
        import navsim.episode, navsim.planner.check
        from navsim.cli.main import main
        sys.exit(main(["check-planner", "--worlds", "1"]))
        """
    )
    assert result.returncode == 2 and result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install ompl" in lines[0]


def test_check_planner_prints_a_table_and_passes(capsys):
    from navsim.cli.main import main

    assert main(["check-planner", "--worlds", "2", "--objects", "0", "--time-limit", "0.2"]) == 0
    out = capsys.readouterr().out.splitlines()
    row = next(line for line in out if line.split()[:2] == ["0", "2"])
    assert row.split()[8] == "1.000"  # agreement
    assert out[-1].startswith("PASS")


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--worlds", "0"], "--worlds"),
        (["--objects"], "--objects"),
        (["--planner", "astar"], "--planner"),
        (["--time-limit", "0"], "--time-limit"),
        (["--agent", "no-such-agent"], "no-such-agent"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(argv, needle, capsys):
    from navsim.cli.main import main

    assert main(["check-planner", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]
