"""Scenario parameters as frozen dataclasses, one per section of the simulation contract.

Every number here is either a value of the source paper ("paper") or a default the paper leaves
open ("default"); the field comments say which. All lengths are metres, times seconds.

Every field has a domain, checked where the dataclass is built: each section's ``__post_init__``
checks its own fields (every number finite), ``Scenario.__post_init__`` the relations between
sections (the drone fits in the volume, a planner cell does too, the time limit holds a control
step). A value outside raises a one-line ValueError that starts with the ``section.field`` it
concerns, e.g. ``drone.dt_s must be positive and finite, got inf``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

TRUE_CLASSES: tuple[str, ...] = ("id", "ood", "bg")
"""The simulator's ground-truth classes, in the row order of every confusion matrix."""


INTEGRATORS = ("rk4", "euler")
"""MuJoCo integrators a scenario may choose. MuJoCo's semi-implicit Euler (the default) gets the
velocity exactly and overshoots the displacement p + v t + a t^2 / 2 by a h t / 2 (5 mm per
0.2 s step at full acceleration); RK4 reproduces it exactly but costs about three times as much
per step (the default sweep takes 59 s instead of 50 s, an N = 60 episode 35 ms instead of
24 ms, on 2 cores)."""


MAX_COUNT = 2**63 - 1
"""Largest draw or expansion budget: the compiled loops count in 64-bit integers."""


def _require(ok: bool, field: str, domain: str, value: object) -> None:
    """Refuse a value outside its field's domain in one line: ``FIELD must be DOMAIN, got V``.

    The message starts with ``section.field``, which the scenario loader reports as the field.
    """
    if not ok:
        raise ValueError(f"{field} must be {domain}, got {value}")


def _positive(field: str, value: float) -> None:
    """The domain (0, inf): a length, time or speed that must be there and be finite."""
    _require(0 < value < math.inf, field, "positive and finite", value)


def _non_negative(field: str, value: float) -> None:
    """The domain [0, inf): a margin or standoff that may be zero."""
    _require(0 <= value < math.inf, field, ">= 0 and finite", value)


HASH_OMIT_AT_DEFAULT = "hash_omit_at_default"
"""Field metadata key: a field added after results were first stored, whose default reproduces
the behaviour from before it existed. At that default the scenario's content hash leaves it
out, so stores of the same simulation stay valid (``navsim.study.scenario.ScenarioFile``)."""


def _opt_in(default: object) -> object:
    """A field whose default is the earlier behaviour (see ``HASH_OMIT_AT_DEFAULT``)."""
    return field(default=default, metadata={HASH_OMIT_AT_DEFAULT: True})


@dataclass(frozen=True)
class WorldConfig:
    """The flight volume, the mission and the object population."""

    size_m: tuple[float, float, float] = (80.0, 80.0, 24.0)  # paper
    start_m: tuple[float, float, float] = (2.0, 40.0, 12.0)  # default
    goal_m: tuple[float, float, float] = (78.0, 40.0, 12.0)  # default
    goal_radius_m: float = 2.0  # default
    radius_range_m: tuple[float, float] = (0.5, 1.5)  # default
    max_redraws: int = 10_000  # default: rejection-sampling budget per object
    objects_scale: float = _opt_in(1.0)  # default 1: a world of N objects draws N; else
    # round(N x objects_scale), e.g. 8 for a box twice as large each way at the same density

    def drawn(self, n_objects: int) -> int:
        """How many objects the world of N = ``n_objects`` holds: round(N x objects_scale)."""
        return n_objects if self.objects_scale == 1.0 else round(n_objects * self.objects_scale)

    def __post_init__(self) -> None:
        _positive("world.objects_scale", self.objects_scale)
        size = self.size_m
        _require(
            len(size) == 3 and all(0 < s < math.inf for s in size),
            "world.size_m",
            "three positive finite lengths",
            list(size),
        )
        _positive("world.goal_radius_m", self.goal_radius_m)
        _require(
            1 <= self.max_redraws <= MAX_COUNT,
            "world.max_redraws",
            f"an integer from 1 to {MAX_COUNT}",
            self.max_redraws,
        )
        lo, hi = self.radius_range_m
        _require(
            0 < lo <= hi < math.inf,
            "world.radius_range_m",
            "finite radii that satisfy 0 < lo <= hi",
            [lo, hi],
        )
        _require(
            2 * hi < min(size),
            "world.radius_range_m",
            f"a range whose largest object fits in the volume (2 * hi below {min(size):g} m, "
            "the smallest side of world.size_m)",
            [lo, hi],
        )
        for name in ("start_m", "goal_m"):
            point = getattr(self, name)
            if len(point) != 3 or any(not 0 <= x <= s for x, s in zip(point, size)):
                raise ValueError(f"world.{name} must lie inside the volume, got {point}")
        distance = math.dist(self.start_m, self.goal_m)
        if distance <= self.goal_radius_m:
            raise ValueError(
                f"world.goal_m must lie farther than world.goal_radius_m = {self.goal_radius_m} "
                f"from world.start_m (the mission would be over before it starts), got "
                f"{distance:g} m"
            )


MAX_SPEED_MPS = 299_792_458.0
"""Highest speed limit, the speed of light: the stopping distances square it, and a speed
beyond about 1e154 m/s has no square among floats."""

MIN_DRONE_RADIUS_M = 0.001
"""Smallest drone: MuJoCo refuses a body whose inertia (2/5 m r^2, 1 kg) is below its mjMINVAL
(1e-15), which a sphere under about 5e-8 m would be; 1 mm keeps well clear of that."""


@dataclass(frozen=True)
class DroneConfig:
    """Double-integrator limits and their MuJoCo realization."""

    dt_s: float = 0.2  # paper: control step, acceleration held over it
    max_accel_mps2: float = 2.5  # paper
    max_speed_mps: float = 4.0  # paper
    radius_m: float = 0.25  # default: collision sphere
    physics_timestep_s: float = 0.02  # default: must divide dt_s
    integrator: str = "euler"  # default: MuJoCo's semi-implicit Euler, or "rk4" (exact)

    @property
    def substeps(self) -> int:
        """Physics steps per control step; raises unless dt_s is a whole multiple."""
        ratio = self.dt_s / self.physics_timestep_s
        n = round(ratio) if math.isfinite(ratio) else 0
        if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
            raise ValueError(
                f"drone.physics_timestep_s={self.physics_timestep_s} must divide "
                f"drone.dt_s={self.dt_s} a whole number of times"
            )
        return n

    def __post_init__(self) -> None:
        for name in ("dt_s", "max_accel_mps2", "max_speed_mps", "radius_m", "physics_timestep_s"):
            _positive(f"drone.{name}", getattr(self, name))
        _require(
            self.max_speed_mps <= MAX_SPEED_MPS,
            "drone.max_speed_mps",
            f"at most the speed of light, {MAX_SPEED_MPS:,.0f} m/s",
            self.max_speed_mps,
        )
        _require(
            self.radius_m >= MIN_DRONE_RADIUS_M,
            "drone.radius_m",
            f"at least {MIN_DRONE_RADIUS_M} m (MuJoCo refuses a body of too little inertia)",
            self.radius_m,
        )
        if self.integrator not in INTEGRATORS:
            raise ValueError(
                f"drone.integrator must be one of {', '.join(INTEGRATORS)}, got {self.integrator!r}"
            )
        _ = self.substeps


MIN_HEADING_SPEED_MPS = 0.001
"""Lowest heading threshold: slower velocities are braking residue with no direction, and a
drone at rest (the episode fast-forwards it) must not turn its sensor."""


RANGE_TO = ("centre", "surface")
"""Where ``perception.range_m`` is measured to: an object's centre (default) or its surface."""


@dataclass(frozen=True)
class PerceptionConfig:
    """Sensor range, viewpoint persistence, and the opt-in sensing beyond the paper.

    The paper's sensor (every default here) sees every object within range, in every direction,
    behind anything, and redraws each label independently of the last. ``fov_deg``,
    ``occlusion`` and ``redraw_keep_probability`` relax that (``navsim.perception.sampler``);
    detection probabilities and range-binned matrices belong to the perception model file.
    """

    range_m: float = 30.0  # paper, measured centre to centre (default)
    redraw_distance_m: float = 5.0  # paper
    redraw_angle_deg: float = 25.0  # paper
    remember_out_of_range: bool = True  # default: a label outlives the object leaving range
    fov_deg: float = _opt_in(360.0)  # paper: omnidirectional; full cone angle about the heading
    occlusion: bool = _opt_in(False)  # paper: none; true: id/ood spheres block the line of sight
    redraw_keep_probability: float = _opt_in(0.0)  # paper: 0, every redraw is independent
    heading_min_speed_mps: float = _opt_in(0.1)  # default: below it the heading is held
    range_to: str = _opt_in("centre")  # default: range_m to the object's centre; "surface":
    # to its surface (an object is in range while its nearest point is), range bins unchanged

    def __post_init__(self) -> None:
        _positive("perception.range_m", self.range_m)
        if self.range_to not in RANGE_TO:
            raise ValueError(
                f"perception.range_to must be one of {', '.join(RANGE_TO)}, got {self.range_to!r}"
            )
        _positive("perception.redraw_distance_m", self.redraw_distance_m)
        if not 0 < self.redraw_angle_deg <= 180:
            raise ValueError(
                f"perception.redraw_angle_deg must be in (0, 180], got {self.redraw_angle_deg}"
            )
        if not 0 < self.fov_deg <= 360:
            raise ValueError(
                f"perception.fov_deg must be a full cone angle in (0, 360] degrees, "
                f"got {self.fov_deg}"
            )
        if not 0 <= self.redraw_keep_probability <= 1:
            raise ValueError(
                "perception.redraw_keep_probability must be a probability in [0, 1], "
                f"got {self.redraw_keep_probability}"
            )
        if not (
            math.isfinite(self.heading_min_speed_mps)
            and self.heading_min_speed_mps >= MIN_HEADING_SPEED_MPS
        ):
            raise ValueError(
                f"perception.heading_min_speed_mps must be a finite speed >= "
                f"{MIN_HEADING_SPEED_MPS} m/s, got {self.heading_min_speed_mps}"
            )


@dataclass(frozen=True)
class PlannerConfig:
    """The voxel A* and the tracking controller."""

    cell_m: float = 2.0  # paper
    max_expansions: int = 0  # default 0 = one per cell, enough for a consistent heuristic
    lookahead_m: float = 1.5  # default: carrot distance of the path tracker
    corner_speed_mps: float = 1.0  # default: speed through a right-angle corner
    speed_gain: float = 1.0  # default: fraction of the velocity error removed per step
    escape_weight: float = 2.0  # default: cost factor of steps through blocked cells
    body_allowance_m: float = 0.25  # default: tracking room kept beyond the drone's radius
    fine_cells_m: tuple[float, ...] = (1.0, 0.5)  # default: lattices tried in turn where the
    # cell_m one finds no path (they keep the believed zones exactly); () for none

    def __post_init__(self) -> None:
        for name in ("cell_m", "lookahead_m", "corner_speed_mps"):
            _positive(f"planner.{name}", getattr(self, name))
        _require(
            0 <= self.max_expansions <= MAX_COUNT,
            "planner.max_expansions",
            f"an integer from 0 to {MAX_COUNT}",
            self.max_expansions,
        )
        if not 0 < self.speed_gain <= 1:
            raise ValueError(f"planner.speed_gain must be in (0, 1], got {self.speed_gain}")
        _require(
            1 <= self.escape_weight < math.inf,
            "planner.escape_weight",
            ">= 1 and finite",
            self.escape_weight,
        )
        _non_negative("planner.body_allowance_m", self.body_allowance_m)
        cells = (self.cell_m, *self.fine_cells_m)
        if not all(0 < b < a for a, b in zip(cells[:-1], cells[1:])):
            raise ValueError(
                f"planner.fine_cells_m must be decreasing cell edges below planner.cell_m = "
                f"{self.cell_m}, got {list(self.fine_cells_m)}"
            )

    @property
    def margin_m(self) -> float:
        """Inflation margin: half a cell diagonal, so a free cell lies wholly in free space."""
        return 0.5 * math.sqrt(3.0) * self.cell_m


ZONE_CONVENTIONS = ("centre", "surface")
"""What a zone's standoff is measured to: the drone's centre (the default) or its surface."""


@dataclass(frozen=True)
class ScoringConfig:
    """Ground-truth zones and the episode limit.

    A zone's standoff is measured from the object's surface to the drone's centre
    (``zone_to = "centre"``, the default) or to the drone's surface (``"surface"``: the
    standoff grows by the drone's radius). The same convention measures the clearances of a
    label policy, so the planner keeps what the policy says in the units the score uses.
    """

    zone_id_m: float = 3.0  # paper: standoff from a known object's surface
    zone_ood_m: float = 12.0  # paper: standoff from an unknown obstacle's surface
    time_limit_s: float = 120.0  # default
    zone_to: str = "centre"  # default: standoffs end at the drone's centre, or "surface"
    feasibility_margin_m: float = 0.5  # default: a feasible world's witness keeps this outside
    no_progress_s: float = 60.0  # default: within no_progress_m of where it was this long ago:
    no_progress_m: float = 0.5  # default: ... the episode ends stuck (no_progress)

    def zone(self, true_class: str) -> float | None:
        """Standoff from the object's surface in metres, or None where there is no zone (bg)."""
        return {"id": self.zone_id_m, "ood": self.zone_ood_m}.get(true_class)

    def centre_offset_m(self, drone_radius_m: float) -> float:
        """What a standoff gains when measured to the drone's centre: 0, or the drone's radius."""
        return drone_radius_m if self.zone_to == "surface" else 0.0

    def __post_init__(self) -> None:
        for name in ("zone_id_m", "zone_ood_m"):
            _non_negative(f"scoring.{name}", getattr(self, name))
        if self.zone_to not in ZONE_CONVENTIONS:
            raise ValueError(
                f"scoring.zone_to must be one of {', '.join(ZONE_CONVENTIONS)}, "
                f"got {self.zone_to!r}"
            )
        _positive("scoring.time_limit_s", self.time_limit_s)
        for name in ("feasibility_margin_m", "no_progress_m"):
            _non_negative(f"scoring.{name}", getattr(self, name))
        _positive("scoring.no_progress_s", self.no_progress_s)


@dataclass(frozen=True)
class Scenario:
    """Everything that defines an episode apart from the agent, N and the seed."""

    world: WorldConfig = field(default_factory=WorldConfig)
    drone: DroneConfig = field(default_factory=DroneConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    scoring: ScoringConfig = field(default_factory=ScoringConfig)
    name: str = "default"

    def __post_init__(self) -> None:
        """The relations between sections: the drone, the planner's cells and a step fit."""
        size, radius = self.world.size_m, self.drone.radius_m
        side = min(size)
        _require(
            radius < side / 2,
            "drone.radius_m",
            f"less than half the smallest side of world.size_m ({side / 2:g} m)",
            radius,
        )
        for point_name in ("start_m", "goal_m"):
            point = getattr(self.world, point_name)
            _require(
                all(radius <= x <= s - radius for x, s in zip(point, size)),
                f"world.{point_name}",
                f"at least drone.radius_m = {radius:g} m inside every face of world.size_m = "
                f"{list(size)} (the drone must fit)",
                list(point),
            )
        _require(
            self.planner.cell_m <= side,
            "planner.cell_m",
            f"no larger than the smallest side of world.size_m ({side:g} m)",
            self.planner.cell_m,
        )
        _require(
            self.scoring.time_limit_s >= self.drone.dt_s,
            "scoring.time_limit_s",
            f"at least one control step, drone.dt_s = {self.drone.dt_s:g} s",
            self.scoring.time_limit_s,
        )
        problem = name_problem(self.name)
        if problem is not None:
            raise ValueError(f"name {problem}")

    @property
    def body_m(self) -> float:
        """What every plan keeps from a believed obstacle's surface (m).

        The drone's radius plus ``planner.body_allowance_m``.
        """
        return self.drone.radius_m + self.planner.body_allowance_m


NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
"""What a name may be (a perception model's, a scenario's, an agent's): letters, digits, ``.``,
``_`` and ``-``, starting with a letter or a digit."""


def name_problem(name: object) -> str | None:
    """Why ``name`` cannot name a scenario or an agent, or None where it can.

    The rule of perception model names (``NAME_PATTERN``): letters,
    digits, ``.``, ``_`` and ``-``, starting with a letter or a digit; so no path separator and
    no leading dot. A scenario's name becomes a results folder, an agent's a ``--agents`` entry.
    """
    if isinstance(name, str) and NAME_PATTERN.fullmatch(name):
        return None
    return (
        "must be letters, digits, '.', '_' or '-', starting with a letter or digit (as a "
        f"perception model's name), got {name!r}"
    )
