"""Verdicts of the OMPL check: queries, plans of an episode, and the summary per N.

Part of the OMPL check (``navsim.planner.check``): each start -> goal query is solved by the
voxel A* and by OMPL in the same free space and gets one of ``VERDICTS``; every plan of an
episode can be validated against the belief it was made under (``EpisodePlanChecker``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from navsim.config import Scenario
from navsim.planner.check.ompl import (
    PathCheck,
    check_path,
    load_ompl,
    solve_ompl,
)
from navsim.planner.check.space import (
    FreeSpace,
    cell_blocked,
    no_path_certificate,
    polyline_length,
    validation_start,
)
from navsim.planner.grid import Occupancy, VoxelGrid, belief_radii
from navsim.planner.plan import Plan, plan_path
from navsim.world import World, scenario_world

VERDICTS: tuple[str, ...] = (
    "both",
    "neither",
    "conservative",
    "disagree",
    "unknown",
    "endpoint_inside",
)
"""Feasibility verdicts of one query, see the module docstring."""


@dataclass(frozen=True)
class PlanCheck:
    """One plan of an episode under OMPL's checker.

    Attributes:
        t_s: planning time in the episode, seconds.
        waypoints: number of waypoints of the plan.
        escape: the drone's own voxel was blocked, so the plan starts with a way out.
        inside: the drone was inside a believed sphere (then ``validated_from`` > 0).
        validated_from: index of the first validated waypoint, the first one lying in F.
        check: the validated part under OMPL's checker.
    """

    t_s: float
    waypoints: int
    escape: bool
    inside: bool
    validated_from: int
    check: PathCheck


class EpisodePlanChecker:
    """``run_episode(..., on_plan=checker)``: validates every plan with OMPL's checker.

    Each plan is checked against the belief it was made under (the inflated radii
    ``run_episode`` passes: clearance + radius, NaN where ignored), within the volume box.
    Where a label change has put the drone inside a believed sphere, the plan's first
    waypoints are the way out, which may cross believed zones (they are soft there; bodies
    are not): such a plan is validated from the end of its way out on and counted in
    ``summary`` as an escape from inside. A way out
    that starts in F (the drone's voxel blocked by the margin only) is validated in full.

    Args:
        scenario: the episode's scenario (volume and voxel size).
        world: the episode's world (object centres).

    Raises:
        OmplMissingError: when OMPL is not installed.
    """

    def __init__(self, scenario: Scenario, world: World) -> None:
        load_ompl()
        self._size = scenario.world.size_m
        self._grid = VoxelGrid(scenario.world.size_m, scenario.planner.cell_m)
        self._centres = world.centres_m
        self.world = world
        self.plans: list[PlanCheck] = []
        self.no_path_calls = 0

    @classmethod
    def for_episode(cls, scenario: Scenario, *, n_objects: int, seed: int) -> EpisodePlanChecker:
        """A checker for the generated world of (scenario, N, seed), kept as ``self.world``.

        Pass ``world=checker.world`` to ``run_episode`` along with ``on_plan=checker``.
        """
        return cls(scenario, scenario_world(scenario, n_objects, seed))

    def __call__(self, t_s: float, plan: Plan | None, inflated_radius_m: np.ndarray) -> None:
        """Check one planning call's result (None: A* found no path, nothing to validate)."""
        if plan is None:
            self.no_path_calls += 1
            return
        radii = np.asarray(inflated_radius_m, dtype=float)
        free = FreeSpace.from_belief(self._size, self._centres, radii)
        waypoints = plan.waypoints_m
        k = validation_start(free, waypoints)
        if k > 0:
            # from inside a believed sphere the way out may cross soft zones: validated from
            # its end, the first waypoint from which the plan keeps every blocking radius
            k = max(k, plan.escape_segments)
        self.plans.append(
            PlanCheck(
                t_s=float(t_s),
                waypoints=len(waypoints),
                escape=cell_blocked(
                    self._grid, waypoints[0], self._centres, radii + self._grid.margin_m
                ),
                inside=k > 0,
                validated_from=k,
                check=check_path(free, waypoints[k:]),
            )
        )

    @property
    def all_valid(self) -> bool:
        """True when every plan checked so far is valid."""
        return all(p.check.valid for p in self.plans)

    def summary(self) -> str:
        """One line: plans valid, escapes, calls without a path, and the invalid ones if any."""
        invalid = [p for p in self.plans if not p.check.valid]
        escapes = sum(p.escape for p in self.plans)
        inside = sum(p.inside for p in self.plans)
        line = (
            f"check-plans: {len(self.plans) - len(invalid)}/{len(self.plans)} plans valid under "
            f"OMPL's checker; {escapes} from a blocked voxel ({inside} from inside a believed "
            f"sphere, validated from the first waypoint outside); {self.no_path_calls} planning "
            "calls without a path"
        )
        if invalid:
            first = invalid[0]
            times = ", ".join(f"{p.t_s:.1f}" for p in invalid)
            line += (
                f"; INVALID at t = {times} s, first: segment "
                f"{first.validated_from + first.check.first_invalid} comes within "
                f"{first.check.min_gap_m:+.3f} m of object {first.check.closest_object}'s "
                "inflated surface"
            )
        return line


def belief_inflated_radii(
    scenario: Scenario, world: World, agent_name: str, *, seed: int
) -> np.ndarray:
    """Per object, clearance + radius in metres (NaN: traversable) under an agent's belief.

    The oracle believes the ground truth. Another agent draws one label per object from its
    confusion-matrix row with the object's own stream (`navsim.seeding.object_rng`), the first
    draw an episode's sampler would make: the belief after seeing every object once.

    Raises:
        ValueError: for an unknown agent.
    """
    from navsim.agents import resolve_agent
    from navsim.perception.model import episode_matrix
    from navsim.seeding import episode_rng, object_rng

    agent = resolve_agent(agent_name)
    n = world.n_objects
    matrix = episode_matrix(agent.model, episode_rng(seed, n, agent.name))
    cumulative = np.cumsum(np.asarray(matrix, dtype=float), axis=1)
    n_labels = cumulative.shape[1]
    labels = np.array(
        [
            min(
                int(
                    np.searchsorted(
                        cumulative[world.classes[i]],
                        object_rng(seed, n, agent.name, i).random(),
                        side="right",
                    )
                ),
                n_labels - 1,
            )
            for i in range(n)
        ],
        dtype=np.int64,
    )
    clearance = agent.model.clearance_array[labels] if n else np.empty(0)
    del scenario
    return clearance + world.radii_m


@dataclass(frozen=True)
class QueryCheck:
    """One start -> goal query solved by A* and OMPL in the same free space.

    Attributes:
        n_objects: N of the world.
        seed: the world's seed.
        verdict: one of `VERDICTS`.
        astar_path: A* (with shortening) found a path.
        ompl_path: OMPL found an exact solution in F.
        ompl_2m_path: OMPL found a path in F_2m (asked only when A* found none but OMPL one).
        proven_no_path: the certificate proved no path in F (None when not computed).
        astar_valid: the A* path under OMPL's checker (None without a path).
        escape: the A* path starts with a way out of the blocked start voxel.
        goal_voxel_blocked: the goal's voxel is blocked (A* then has no path, whatever F holds).
        astar_length_m: A* path length (NaN without a path).
        ompl_length_m: OMPL path length (NaN without a path).
        ratio: A* length / OMPL length (NaN unless both found one).
        ompl_m_length_m: OMPL path length in F_m (spheres grown by the margin; ``both`` only),
            the shortest path that keeps the margin the voxels keep: a diagnostic.
        ratio_m: A* length / ``ompl_m_length_m``: the part of ``ratio`` not due to the margin.
        astar_min_gap_m: smallest distance of the validated A* path to an inflated surface.
        astar_s: time in A* and shortening, seconds.
        ompl_s: time in OMPL, seconds.
        ompl_status: OMPL's planner status in F.
    """

    n_objects: int
    seed: int
    verdict: str
    astar_path: bool
    ompl_path: bool
    ompl_2m_path: bool | None
    proven_no_path: bool | None
    astar_valid: bool | None
    escape: bool
    goal_voxel_blocked: bool
    astar_length_m: float
    ompl_length_m: float
    ratio: float
    ompl_m_length_m: float
    ratio_m: float
    astar_min_gap_m: float
    astar_s: float
    ompl_s: float
    ompl_status: str

    def to_dict(self) -> dict:
        """JSON-ready form (NaN as None)."""
        return {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in asdict(self).items()
        }


def check_query(
    scenario: Scenario,
    world: World,
    inflated_radius_m: np.ndarray,
    *,
    seed: int,
    planner: str = "bitstar",
    time_limit_s: float = 1.0,
) -> QueryCheck:
    """Solve the scenario's start -> goal with A* and with OMPL; compare (module docstring).

    Args:
        scenario: volume, start, goal and voxel size.
        world: the objects.
        inflated_radius_m: (N,) believed clearance + radius per object, NaN where traversable.
        seed: the world's seed (also OMPL's).
        planner: one of `PLANNERS`.
        time_limit_s: OMPL's budget per solve, seconds.
    """
    start = np.asarray(scenario.world.start_m, dtype=float)
    goal = np.asarray(scenario.world.goal_m, dtype=float)
    radii = np.asarray(inflated_radius_m, dtype=float)
    free = FreeSpace.from_belief(scenario.world.size_m, world.centres_m, radii)
    grid = VoxelGrid(scenario.world.size_m, scenario.planner.cell_m)

    tic = time.perf_counter()
    occupancy = Occupancy(grid, world.centres_m, world.index)
    occupancy.set(
        np.arange(world.n_objects),
        *belief_radii(world.radii_m, radii - world.radii_m, scenario.body_m, grid.margin_m),
    )
    budget = scenario.planner.max_expansions or None
    plan = plan_path(
        occupancy,
        start,
        goal,
        world.centres_m,
        goal_radius_m=scenario.world.goal_radius_m,
        escape_weight=scenario.planner.escape_weight,
        max_expansions=budget,
    )
    astar_s = time.perf_counter() - tic

    astar_valid, escape, min_gap, astar_length = None, False, math.nan, math.nan
    if plan is not None:
        checked = check_path(free, plan.waypoints_m[validation_start(free, plan.waypoints_m) :])
        astar_valid, min_gap = checked.valid, checked.min_gap_m
        escape = cell_blocked(grid, start, world.centres_m, occupancy.blocking_radius_m)
        astar_length = polyline_length(plan.waypoints_m)

    ompl = solve_ompl(free, start, goal, planner=planner, time_limit_s=time_limit_s, seed=seed)
    ompl_s = ompl.solve_s
    margin_path, proven, margin_length = None, None, math.nan
    if not (free.contains(start) and free.contains(goal)):
        verdict = "endpoint_inside"
    elif ompl.solved and plan is not None:
        verdict = "both"
        kept = solve_ompl(
            free.grown(grid.margin_m),
            start,
            goal,
            planner=planner,
            time_limit_s=time_limit_s,
            seed=seed,
        )
        ompl_s += kept.solve_s
        margin_length = kept.length_m
    elif ompl.solved:
        # A path in F_2m forces a voxel path; 1e-6 m keeps it off the closed blocking test.
        margin = solve_ompl(
            free.grown(2.0 * grid.margin_m + 1e-6),
            start,
            goal,
            planner=planner,
            time_limit_s=time_limit_s,
            seed=seed,
            simplify=False,
        )
        ompl_s += margin.solve_s
        margin_path = margin.solved
        verdict = "disagree" if margin.solved else "conservative"
    else:
        proven = no_path_certificate(free, start, goal)
        if proven:
            verdict = "neither" if plan is None else "disagree"
        else:
            verdict = "unknown"
    ratio = astar_length / ompl.length_m if verdict == "both" else math.nan
    return QueryCheck(
        n_objects=world.n_objects,
        seed=seed,
        verdict=verdict,
        astar_path=plan is not None,
        ompl_path=ompl.solved,
        ompl_2m_path=margin_path,
        proven_no_path=proven,
        astar_valid=astar_valid,
        escape=escape,
        goal_voxel_blocked=cell_blocked(grid, goal, world.centres_m, occupancy.blocking_radius_m),
        astar_length_m=astar_length,
        ompl_length_m=ompl.length_m,
        ratio=ratio,
        ompl_m_length_m=margin_length,
        ratio_m=astar_length / margin_length if math.isfinite(margin_length) else math.nan,
        astar_min_gap_m=min_gap,
        astar_s=astar_s,
        ompl_s=ompl_s,
        ompl_status=ompl.status,
    )


def check_worlds(
    scenario: Scenario,
    n_objects: int,
    seeds: range | list[int],
    *,
    agent: str = "oracle",
    planner: str = "bitstar",
    time_limit_s: float = 1.0,
    on_world: Callable[[int], None] | None = None,
) -> list[QueryCheck]:
    """`check_query` on the generated world of every seed at one N, under an agent's belief.

    ``on_world(seed)`` is called after each world is checked (progress).
    """
    checks = []
    for seed in seeds:
        world = scenario_world(scenario, n_objects, seed)
        radii = belief_inflated_radii(scenario, world, agent, seed=seed)
        checks.append(
            check_query(
                scenario, world, radii, seed=seed, planner=planner, time_limit_s=time_limit_s
            )
        )
        if on_world is not None:
            on_world(seed)
    return checks


@dataclass(frozen=True)
class CheckSummary:
    """The check over the worlds of one N.

    Attributes:
        n_objects: N.
        worlds: queries checked.
        counts: queries per verdict (every one of `VERDICTS`).
        agreement: (both + neither) / decided, decided = every verdict but unknown and
            endpoint_inside (NaN when none is decided).
        astar_paths: queries where A* found a path.
        astar_invalid: A* paths rejected by OMPL's checker.
        escapes: A* paths that start with a way out of the blocked start voxel.
        conservative_goal_voxel: ``conservative`` queries whose goal voxel is blocked.
        ratio_quartiles: A* / OMPL length, quartiles over ``both`` queries (NaN if none).
        ratio_range: (min, max) of that ratio.
        ratio_m_quartiles: quartiles of A* / OMPL-in-F_m length, the ratio without the margin.
        ompl_s: total time in OMPL, seconds.
    """

    n_objects: int
    worlds: int
    counts: dict[str, int] = field(default_factory=dict)
    agreement: float = math.nan
    astar_paths: int = 0
    astar_invalid: int = 0
    escapes: int = 0
    conservative_goal_voxel: int = 0
    ratio_quartiles: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    ratio_range: tuple[float, float] = (math.nan, math.nan)
    ratio_m_quartiles: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    ompl_s: float = 0.0

    @property
    def failed(self) -> bool:
        """True when an A* path is invalid or a verdict is ``disagree`` (exit non-zero)."""
        return self.astar_invalid > 0 or self.counts.get("disagree", 0) > 0

    def to_dict(self) -> dict:
        """JSON-ready form (NaN as None)."""

        def clean(value):
            if isinstance(value, float):
                return value if math.isfinite(value) else None
            if isinstance(value, tuple | list):
                return [clean(v) for v in value]
            if isinstance(value, dict):
                return {k: clean(v) for k, v in value.items()}
            return value

        out = clean(asdict(self))
        out["failed"] = self.failed
        return out


def _quartiles(values: np.ndarray) -> tuple[float, float, float]:
    if not values.size:
        return (math.nan, math.nan, math.nan)
    q1, q2, q3 = np.quantile(values, [0.25, 0.5, 0.75])
    return float(q1), float(q2), float(q3)


def summarize(n_objects: int, checks: list[QueryCheck]) -> CheckSummary:
    """Aggregate the queries of one N."""
    counts = {v: sum(c.verdict == v for c in checks) for v in VERDICTS}
    decided = len(checks) - counts["unknown"] - counts["endpoint_inside"]
    ratios = np.array([c.ratio for c in checks if math.isfinite(c.ratio)])
    ratios_m = np.array([c.ratio_m for c in checks if math.isfinite(c.ratio_m)])
    return CheckSummary(
        n_objects=n_objects,
        worlds=len(checks),
        counts=counts,
        agreement=(counts["both"] + counts["neither"]) / decided if decided else math.nan,
        astar_paths=sum(c.astar_path for c in checks),
        astar_invalid=sum(c.astar_valid is False for c in checks),
        escapes=sum(c.escape for c in checks),
        conservative_goal_voxel=sum(
            c.verdict == "conservative" and c.goal_voxel_blocked for c in checks
        ),
        ratio_quartiles=_quartiles(ratios),
        ratio_range=(float(ratios.min()), float(ratios.max())) if ratios.size else (math.nan,) * 2,
        ratio_m_quartiles=_quartiles(ratios_m),
        ompl_s=float(sum(c.ompl_s for c in checks)),
    )
