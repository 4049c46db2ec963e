"""The OMPL check: an independent planner that vouches for the voxel A*.

Three parts: ``space`` (the continuous free space of a belief and the proof that it holds no
path), ``ompl`` (the OMPL problem, its planners and checkers) and ``verdicts`` (queries, the
plans of an episode, the summary per N). The rest of this docstring is the argument.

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

from navsim.planner.check.ompl import (
    OMPL_MISSING,
    PLANNERS,
    STEP_M,
    OmplMissingError,
    OmplResult,
    PathCheck,
    check_path,
    load_ompl,
    ompl_available,
    solve_ompl,
)
from navsim.planner.check.space import (
    CERTIFICATE_CELL_M,
    TOLERANCE_M,
    FreeSpace,
    cell_blocked,
    no_path_certificate,
    polyline_length,
    validation_start,
)
from navsim.planner.check.verdicts import (
    VERDICTS,
    CheckSummary,
    EpisodePlanChecker,
    PlanCheck,
    QueryCheck,
    belief_inflated_radii,
    check_query,
    check_worlds,
    summarize,
)

__all__ = [
    "CERTIFICATE_CELL_M",
    "OMPL_MISSING",
    "PLANNERS",
    "STEP_M",
    "TOLERANCE_M",
    "VERDICTS",
    "CheckSummary",
    "EpisodePlanChecker",
    "FreeSpace",
    "OmplMissingError",
    "OmplResult",
    "PathCheck",
    "PlanCheck",
    "QueryCheck",
    "belief_inflated_radii",
    "cell_blocked",
    "check_path",
    "check_query",
    "check_worlds",
    "load_ompl",
    "no_path_certificate",
    "ompl_available",
    "polyline_length",
    "solve_ompl",
    "summarize",
    "validation_start",
]
