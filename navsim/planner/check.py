"""The OMPL check: an independent planner that vouches for the voxel A* (DESIGN section 7).

Free space. Under a belief, object i with clearance c_i (its label's policy) and radius r_i is
an inflated sphere of radius R_i = c_i + r_i; traversable and unseen objects are none. The
continuous free space F is the set of points of the volume box [0, size] at distance >= R_i from
every inflated centre. F_d denotes F with every sphere grown by d metres.

What the voxels guarantee. A cell is blocked when its centre lies within R_i + m of a centre,
m = half a cell diagonal (`navsim.planner.grid`). Hence, with "free cells" the union of the
closed free cells:

* free cells are inside F: the segment between the centres of two adjacent free cells stays in
  their two closed cells, so a raw A* chain lies in F, and a line-of-sight shortcut keeps
  R_i + m, so it lies in F_m, inside F. The argument does not cover the first and last
  segments (from the drone's position, to the goal point, both off-centre, and a way out of a
  blocked voxel): those the check vouches for;
* F_2m is inside the free cells: a point of F_2m is within m of its cell's centre, so that
  centre is farther than R_i + m from every object. A curve visits only 26-adjacent cells, so
  any path in F_2m between two points of F_2m implies a voxel path: A* must find one.

The OMPL side. Both planners solve the same start -> goal in F. The state validity checker is
analytic (point against every inflated sphere and the box, compiled with numba). The motion
validator is exact: the closest point of a segment to every centre, one callback per motion, so
it cuts no corner at any resolution (a discrete validator would need ~1600 Python callbacks
for an 80 m motion at a 5 cm step and leave the planner a few hundred motions per second). As a
second opinion that does not share that geometry, every A* path is also run through OMPL's
stock DiscreteMotionValidator at a step of ``step_m`` = 0.05 m (``setStateValidityCheckingResolution
(step_m / extent)``); a path is valid only when both accept every segment.

Feasibility. OMPL's planners are probabilistically complete: a failure within the time limit
proves nothing. Each query gets one verdict:

* ``both``: A* and OMPL find a path in F (agreement);
* ``neither``: A* finds none and no path exists in F, proven independently of A* and OMPL by
  `no_path_certificate` (start and goal in different 26-connected components of an outer
  approximation of F on a fine grid) (agreement);
* ``conservative``: A* finds none, OMPL finds one in F but none in F_2m: the path needs a gap
  the voxels are not built to resolve (a documented consequence of the margin, not a bug, but
  not agreement either);
* ``disagree``: A* finds none although OMPL found a path in F_2m, which the voxel guarantee
  forbids; or A* finds one where no path in F exists (a bug either way);
* ``unknown``: OMPL found no path within its time limit and infeasibility is not proven;
* ``endpoint_inside``: start or goal lies inside a believed sphere (possible for non-oracle
  beliefs only); excluded from agreement, the A* path is still validated.

Escapes. When the drone's own voxel is blocked, the plan first leaves the blocked region
(`navsim.planner.plan.plan_path`). Where the drone itself is inside a believed sphere (a label has
just changed around it) the way out starts inside by construction and may cross believed zones,
which are soft there (bodies never are): such a plan is validated from the end of its way out on,
and counted separately. A way out from a point of F (the voxel blocked by the margin only) must
stay in F and is validated in full.

OMPL is imported lazily (`load_ompl`); the rest of navsim imports without it. Its log output is
switched off, and OMPL objects live only inside the functions that need them, so nanobind finds
nothing leaked at interpreter exit and prints nothing. OMPL's global RNG is seeded before each
solve, which fixes the sample sequence; how far an anytime planner gets along it still depends
on the wall-clock time limit, so lengths are reproducible only up to that.
"""

from __future__ import annotations

import atexit
import gc
import math
import time
from dataclasses import asdict, dataclass, field

import numba
import numpy as np
from scipy import ndimage

from navsim.config import Scenario
from navsim.planner.grid import Occupancy, VoxelGrid, belief_radii
from navsim.planner.plan import Plan, plan_path
from navsim.world import World, scenario_world

OMPL_MISSING = "OMPL is not installed; install it with: pip install ompl"
"""The one-line message shown where OMPL is needed but missing."""

PLANNERS: tuple[str, ...] = ("bitstar", "rrtstar", "prmstar")
"""The OMPL optimizing planners the check can run."""

TOLERANCE_M = 1e-9
"""Distance slack of the validity tests: a point on a sphere's surface is free."""

STEP_M = 0.05
"""Step of OMPL's stock discrete motion validator, the second opinion on A* paths."""

CERTIFICATE_CELL_M = 0.5
"""Cell of the fine grid on which infeasibility is proven."""

VERDICTS: tuple[str, ...] = (
    "both",
    "neither",
    "conservative",
    "disagree",
    "unknown",
    "endpoint_inside",
)
"""Feasibility verdicts of one query, see the module docstring."""


class OmplMissingError(ImportError):
    """OMPL is needed but cannot be imported; the message says which package to install."""


_ompl_modules: tuple | None = None


def load_ompl() -> tuple:
    """Import OMPL once, silence its logging and return ``(base, geometric, util)``.

    Raises:
        OmplMissingError: when the ``ompl`` package cannot be imported.
    """
    global _ompl_modules
    if _ompl_modules is None:
        try:
            from ompl import base, geometric, util
        except ImportError as exc:
            raise OmplMissingError(OMPL_MISSING) from exc
        util.setLogLevel(util.LOG_NONE)
        util.noOutputHandler()
        atexit.register(gc.collect)
        _ompl_modules = (base, geometric, util)
    return _ompl_modules


def ompl_available() -> bool:
    """True when OMPL can be imported."""
    try:
        load_ompl()
    except OmplMissingError:
        return False
    return True


@numba.njit(cache=True)
def _point_gap(x, y, z, centres, radii):
    """(distance to the nearest inflated surface, its index); negative inside; (inf, -1) if none."""
    best, which = np.inf, -1
    for i in range(centres.shape[0]):
        dx, dy, dz = x - centres[i, 0], y - centres[i, 1], z - centres[i, 2]
        gap = math.sqrt(dx * dx + dy * dy + dz * dz) - radii[i]
        if gap < best:
            best, which = gap, i
    return best, which


@numba.njit(cache=True)
def _segment_gap(ax, ay, az, bx, by, bz, centres, radii):
    """As `_point_gap`, for the closest point of the segment a-b to each centre (exact)."""
    ux, uy, uz = bx - ax, by - ay, bz - az
    length2 = ux * ux + uy * uy + uz * uz
    best, which = np.inf, -1
    for i in range(centres.shape[0]):
        wx, wy, wz = centres[i, 0] - ax, centres[i, 1] - ay, centres[i, 2] - az
        t = 0.0
        if length2 > 0.0:
            t = min(1.0, max(0.0, (wx * ux + wy * uy + wz * uz) / length2))
        ex, ey, ez = wx - t * ux, wy - t * uy, wz - t * uz
        gap = math.sqrt(ex * ex + ey * ey + ez * ez) - radii[i]
        if gap < best:
            best, which = gap, i
    return best, which


@numba.njit(cache=True)
def _solid_cells(shape, cell, centres, radii):
    """Fine cells lying wholly inside one sphere (farthest corner strictly inside)."""
    solid = np.zeros((shape[0], shape[1], shape[2]), dtype=np.bool_)
    half_diagonal = 0.5 * math.sqrt(3.0) * cell
    for s in range(centres.shape[0]):
        reach = radii[s] - half_diagonal
        if reach <= 0.0:
            continue
        lo = np.empty(3, dtype=np.int64)
        hi = np.empty(3, dtype=np.int64)
        for a in range(3):
            lo[a] = max(0, int(math.floor((centres[s, a] - reach) / cell - 0.5)))
            hi[a] = min(shape[a] - 1, int(math.ceil((centres[s, a] + reach) / cell - 0.5)))
        limit = (reach - TOLERANCE_M) ** 2
        for i in range(lo[0], hi[0] + 1):
            dx = (i + 0.5) * cell - centres[s, 0]
            for j in range(lo[1], hi[1] + 1):
                dy = (j + 0.5) * cell - centres[s, 1]
                for k in range(lo[2], hi[2] + 1):
                    dz = (k + 0.5) * cell - centres[s, 2]
                    if dx * dx + dy * dy + dz * dz < limit:
                        solid[i, j, k] = True
    return solid


@dataclass(frozen=True, eq=False)
class FreeSpace:
    """The continuous free space F: the volume box minus the believed inflated spheres.

    Attributes:
        size_m: the box [0, size] per axis, metres.
        centres_m: (K, 3) centres of the spheres that block (traversable objects dropped).
        radii_m: (K,) inflated radii, clearance + object radius, metres.
        objects: (K,) the world index of each sphere, for messages.
    """

    size_m: tuple[float, float, float]
    centres_m: np.ndarray
    radii_m: np.ndarray
    objects: np.ndarray

    @classmethod
    def from_belief(
        cls,
        size_m: tuple[float, float, float],
        centres_m: np.ndarray,
        inflated_radius_m: np.ndarray,
    ) -> FreeSpace:
        """F for per-object inflated radii (clearance + radius, metres; NaN: traversable)."""
        radii = np.asarray(inflated_radius_m, dtype=float)
        keep = np.flatnonzero(np.isfinite(radii))
        return cls(
            size_m=tuple(float(s) for s in size_m),
            centres_m=np.ascontiguousarray(np.asarray(centres_m, dtype=float)[keep].reshape(-1, 3)),
            radii_m=np.ascontiguousarray(radii[keep]),
            objects=keep,
        )

    def grown(self, extra_m: float) -> FreeSpace:
        """F_d: every sphere grown by ``extra_m`` metres."""
        return FreeSpace(self.size_m, self.centres_m, self.radii_m + extra_m, self.objects)

    def in_box(self, point_m: np.ndarray) -> bool:
        """True when the point lies in the volume box (with ``TOLERANCE_M`` slack)."""
        p = np.asarray(point_m, dtype=float)
        return bool(
            np.all(p >= -TOLERANCE_M) and np.all(p <= np.asarray(self.size_m) + TOLERANCE_M)
        )

    def point_gap(self, point_m: np.ndarray) -> tuple[float, int]:
        """(distance from the point to the nearest inflated surface in metres, world index).

        Negative inside a sphere; (inf, -1) when nothing blocks.
        """
        x, y, z = (float(v) for v in point_m)
        gap, which = _point_gap(x, y, z, self.centres_m, self.radii_m)
        return float(gap), int(self.objects[which]) if which >= 0 else -1

    def segment_gap(self, a_m: np.ndarray, b_m: np.ndarray) -> tuple[float, int]:
        """As `point_gap` for the whole segment a-b (exact closest points)."""
        ax, ay, az = (float(v) for v in a_m)
        bx, by, bz = (float(v) for v in b_m)
        gap, which = _segment_gap(ax, ay, az, bx, by, bz, self.centres_m, self.radii_m)
        return float(gap), int(self.objects[which]) if which >= 0 else -1

    def contains(self, point_m: np.ndarray) -> bool:
        """True when the point lies in F."""
        return self.in_box(point_m) and self.point_gap(point_m)[0] >= -TOLERANCE_M


def polyline_length(points_m: np.ndarray) -> float:
    """Length of a (K, 3) polyline in metres."""
    points = np.asarray(points_m, dtype=float)
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()) if len(points) > 1 else 0.0


def no_path_certificate(
    free: FreeSpace,
    start_m: np.ndarray,
    goal_m: np.ndarray,
    *,
    cell_m: float = CERTIFICATE_CELL_M,
) -> bool:
    """True when no path from start to goal exists in F (a proof); False: not proven.

    A fine grid of ``cell_m`` cells marks a cell solid only when it lies wholly inside one
    inflated sphere, so the non-solid cells cover F (an outer approximation). A path in F visits
    only non-solid, 26-adjacent cells; start and goal in different 26-connected components of
    the non-solid cells therefore prove that there is none. Independent of A* and OMPL.
    """
    start, goal = np.asarray(start_m, dtype=float), np.asarray(goal_m, dtype=float)
    if not (free.contains(start) and free.contains(goal)):
        return True
    shape = np.array([max(1, math.ceil(s / cell_m - 1e-9)) for s in free.size_m], dtype=np.int64)
    solid = _solid_cells(shape, float(cell_m), free.centres_m, free.radii_m)
    components, _ = ndimage.label(~solid, structure=np.ones((3, 3, 3), dtype=bool))

    def cell(point: np.ndarray) -> tuple[int, ...]:
        return tuple(np.clip(np.floor(point / cell_m).astype(np.int64), 0, shape - 1))

    return bool(components[cell(start)] != components[cell(goal)])


def _state_validity(free: FreeSpace):
    centres, radii = free.centres_m, free.radii_m
    hx, hy, hz = (s + TOLERANCE_M for s in free.size_m)

    def is_valid(state) -> bool:
        x, y, z = state[0], state[1], state[2]
        if not (-TOLERANCE_M <= x <= hx and -TOLERANCE_M <= y <= hy and -TOLERANCE_M <= z <= hz):
            return False
        return _point_gap(x, y, z, centres, radii)[0] >= -TOLERANCE_M

    return is_valid


def _exact_motion_validator(base, si, free: FreeSpace):
    centres, radii = free.centres_m, free.radii_m
    hx, hy, hz = (s + TOLERANCE_M for s in free.size_m)

    class ExactMotionValidator(base.MotionValidator):
        def checkMotion(self, a, b) -> bool:  # noqa: N802 (OMPL's virtual)
            bx, by, bz = b[0], b[1], b[2]
            if not (-TOLERANCE_M <= bx <= hx and -TOLERANCE_M <= by <= hy):
                return False
            if not -TOLERANCE_M <= bz <= hz:
                return False
            gap, _ = _segment_gap(a[0], a[1], a[2], bx, by, bz, centres, radii)
            return gap >= -TOLERANCE_M

    return ExactMotionValidator(si)


def _space_information(free: FreeSpace, *, exact_motion: bool, step_m: float = STEP_M):
    """A set-up SpaceInformation over the box with the analytic checker (OMPL objects)."""
    base, _, _ = load_ompl()
    space = base.RealVectorStateSpace(3)
    bounds = base.RealVectorBounds(3)
    for axis, size in enumerate(free.size_m):
        bounds.setLow(axis, 0.0)
        bounds.setHigh(axis, float(size))
    space.setBounds(bounds)
    si = base.SpaceInformation(space)
    si.setStateValidityChecker(_state_validity(free))
    si.setStateValidityCheckingResolution(step_m / space.getMaximumExtent())
    if exact_motion:
        si.setMotionValidator(_exact_motion_validator(base, si, free))
    si.setup()
    return space, si


def _state(space, point_m: np.ndarray):
    state = space.allocState()
    for axis in range(3):
        state[axis] = float(point_m[axis])
    return state


@dataclass(frozen=True)
class OmplResult:
    """One OMPL solve.

    Attributes:
        path_m: (K, 3) the solution from start to goal, or None when no exact solution was found.
        length_m: its length in metres (NaN without a path).
        status: OMPL's planner status, or "invalid start" / "invalid goal".
        solve_s: wall-clock time spent in OMPL (planning and simplification).
    """

    path_m: np.ndarray | None
    length_m: float
    status: str
    solve_s: float

    @property
    def solved(self) -> bool:
        """True when OMPL returned an exact solution."""
        return self.path_m is not None


def solve_ompl(
    free: FreeSpace,
    start_m: np.ndarray,
    goal_m: np.ndarray,
    *,
    planner: str = "bitstar",
    time_limit_s: float = 1.0,
    seed: int | None = 0,
    simplify: bool = True,
) -> OmplResult:
    """Shortest path from start to goal in F with an optimizing OMPL planner.

    Args:
        free: the free space (analytic state checker, exact motion validator).
        start_m: (3,) start point.
        goal_m: (3,) goal point, reached exactly (no goal tolerance).
        planner: one of `PLANNERS`.
        time_limit_s: OMPL's planning budget in seconds; a failure within it proves nothing.
        seed: seeds OMPL's global RNG before planning (None: leave it alone).
        simplify: shortcut the solution with OMPL's PathSimplifier (OMPL's own best answer).

    Returns:
        The solution, or a result without a path. The planner stops early once a path within
        1e-6 of the straight-line distance is found.

    Raises:
        OmplMissingError: when OMPL is not installed.
        ValueError: for an unknown planner.
    """
    if planner not in PLANNERS:
        raise ValueError(f"planner must be one of {', '.join(PLANNERS)}, got {planner!r}")
    base, geometric, util = load_ompl()
    start, goal = np.asarray(start_m, dtype=float), np.asarray(goal_m, dtype=float)
    if not free.contains(start):
        return OmplResult(None, math.nan, "invalid start", 0.0)
    if not free.contains(goal):
        return OmplResult(None, math.nan, "invalid goal", 0.0)
    tic = time.perf_counter()
    if seed is not None:
        util.RNG.setSeed(int(seed) % 2_147_483_646 + 1)
    space, si = _space_information(free, exact_motion=True)
    setup = geometric.SimpleSetup(si)
    setup.setStartAndGoalStates(_state(space, start), _state(space, goal))
    objective = base.PathLengthOptimizationObjective(si)
    objective.setCostThreshold(base.Cost(float(np.linalg.norm(goal - start)) * (1.0 + 1e-6)))
    setup.setOptimizationObjective(objective)
    make = {
        "bitstar": geometric.BITstar,
        "rrtstar": geometric.RRTstar,
        "prmstar": geometric.PRMstar,
    }
    setup.setPlanner(make[planner](si))
    status = setup.solve(float(time_limit_s))
    path = None
    if setup.haveExactSolutionPath():
        if simplify:
            setup.simplifySolution(max(0.05, 0.2 * float(time_limit_s)))
        solution = setup.getSolutionPath()
        path = np.array(
            [[solution.getState(i)[a] for a in range(3)] for i in range(solution.getStateCount())]
        )
    text = str(status)
    del setup, objective, si, space, status
    gc.collect()
    return OmplResult(
        path_m=path,
        length_m=polyline_length(path) if path is not None else math.nan,
        status=text,
        solve_s=time.perf_counter() - tic,
    )


@dataclass(frozen=True)
class PathCheck:
    """A polyline under OMPL's checker.

    Attributes:
        valid: every state and every segment accepted by both OMPL motion validators.
        exact_valid: accepted by the exact segment-sphere motion validator.
        discrete_valid: accepted by OMPL's stock DiscreteMotionValidator at ``step_m``.
        first_invalid: index of the first rejected segment (i -> i + 1), -1 if none.
        min_gap_m: smallest distance of the polyline to an inflated surface (negative: inside).
        closest_object: world index of the object attaining ``min_gap_m`` (-1: none blocks).
    """

    valid: bool
    exact_valid: bool
    discrete_valid: bool
    first_invalid: int
    min_gap_m: float
    closest_object: int


def check_path(free: FreeSpace, points_m: np.ndarray, *, step_m: float = STEP_M) -> PathCheck:
    """Validate a (K, 3) polyline with OMPL's state validity checker and motion validators.

    Raises:
        OmplMissingError: when OMPL is not installed.
    """
    points = np.asarray(points_m, dtype=float).reshape(-1, 3)
    gaps = [free.segment_gap(a, b) for a, b in zip(points[:-1], points[1:], strict=True)]
    if not gaps:
        gaps = [free.point_gap(points[0])] if len(points) else [(math.inf, -1)]
    worst = min(range(len(gaps)), key=lambda i: gaps[i][0])
    verdicts = []
    for exact in (True, False):
        space, si = _space_information(free, exact_motion=exact, step_m=step_m)
        states = [_state(space, p) for p in points]
        ok = [bool(si.isValid(s)) for s in states]
        segments = [
            ok[i] and ok[i + 1] and bool(si.checkMotion(states[i], states[i + 1]))
            for i in range(len(states) - 1)
        ]
        if len(states) == 1:
            segments = ok
        verdicts.append(segments)
        del states, si, space
    gc.collect()
    exact_ok, discrete_ok = all(verdicts[0]), all(verdicts[1])
    rejected = [i for i, (e, d) in enumerate(zip(*verdicts, strict=True)) if not (e and d)]
    return PathCheck(
        valid=exact_ok and discrete_ok,
        exact_valid=exact_ok,
        discrete_valid=discrete_ok,
        first_invalid=rejected[0] if rejected else -1,
        min_gap_m=float(gaps[worst][0]),
        closest_object=int(gaps[worst][1]),
    )


def validation_start(free: FreeSpace, waypoints_m: np.ndarray) -> int:
    """Index of the first waypoint lying in F: where validation of a plan starts.

    0 unless the drone's position is inside a believed sphere (a label just changed around
    it); then the waypoints before this one are the way out, inside by construction.
    """
    for k, point in enumerate(np.asarray(waypoints_m, dtype=float)):
        if free.contains(point):
            return k
    return len(waypoints_m) - 1


def cell_blocked(
    grid: VoxelGrid, point_m: np.ndarray, centres_m: np.ndarray, blocking_radius_m: np.ndarray
) -> bool:
    """True when the voxel containing the point is blocked (the rule of `Occupancy`)."""
    radii = np.asarray(blocking_radius_m, dtype=float)
    keep = np.isfinite(radii)
    centre = grid.centres_of(np.array([grid.cell_of(point_m)]))[0]
    distances = np.linalg.norm(np.asarray(centres_m, dtype=float)[keep] - centre, axis=1)
    return bool(np.any(distances <= radii[keep]))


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
    occupancy = Occupancy(grid, world.centres_m)
    body_m = scenario.drone.radius_m + scenario.planner.body_allowance_m
    occupancy.set(
        np.arange(world.n_objects),
        *belief_radii(world.radii_m, radii - world.radii_m, body_m, grid.margin_m),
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
) -> list[QueryCheck]:
    """`check_query` on the generated world of every seed at one N, under an agent's belief."""
    checks = []
    for seed in seeds:
        world = scenario_world(scenario, n_objects, seed)
        radii = belief_inflated_radii(scenario, world, agent, seed=seed)
        checks.append(
            check_query(
                scenario, world, radii, seed=seed, planner=planner, time_limit_s=time_limit_s
            )
        )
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
