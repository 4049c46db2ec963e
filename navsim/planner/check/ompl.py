"""The OMPL problem: OMPL's optimizing planners on the same free space, and its checkers.

Part of the OMPL check (``navsim.planner.check``). OMPL is imported lazily (``load_ompl``), its
log output switched off, and its objects live only inside the functions that need them.
"""

from __future__ import annotations

import atexit
import gc
import math
import time
from dataclasses import dataclass

import numpy as np

from navsim.planner.check.space import (
    TOLERANCE_M,
    FreeSpace,
    _point_gap,
    _segment_gap,
    polyline_length,
)

OMPL_MISSING = "OMPL is not installed; install it with: pip install ompl"
"""The one-line message shown where OMPL is needed but missing."""

PLANNERS: tuple[str, ...] = ("bitstar", "rrtstar", "prmstar")
"""The OMPL optimizing planners the check can run."""

STEP_M = 0.05
"""Step of OMPL's stock discrete motion validator, the second opinion on A* paths."""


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
