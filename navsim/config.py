"""Scenario parameters as frozen dataclasses, one per section of the simulation contract.

Every number here is either a value of the source paper ("paper") or a default the paper leaves
open ("default"); the field comments say which. All lengths are metres, times seconds.

Every field has a domain, checked where the dataclass is built. A field's own range is declared
once, as a ``navsim.schema.Domain`` in its metadata: the section's ``__post_init__`` checks it and
the scenario file's JSON Schema states it (``navsim.study.scenario.scenario_schema``). Relations
between fields stay code: in the section's ``__post_init__`` (start and goal inside the volume),
and in ``Scenario.__post_init__`` between sections (the drone fits in the volume, a planner cell
does too, the time limit holds a control step). A value outside raises a one-line ValueError that
starts with the ``section.field`` it concerns, e.g. ``drone.dt_s must be positive and finite,
got inf``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, fields

from navsim.schema import DOMAIN, FINITE, NON_NEGATIVE, POSITIVE, PROBABILITY, Domain, choice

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

REDRAWS = Domain(f"an integer from 1 to {MAX_COUNT}", low=1, high=MAX_COUNT)
EXPANSIONS = Domain(f"an integer from 0 to {MAX_COUNT}", low=0, high=MAX_COUNT)


def _require(ok: bool, field: str, domain: str, value: object) -> None:
    """Refuse a value outside its field's domain in one line: ``FIELD must be DOMAIN, got V``.

    The message starts with ``section.field``, which the scenario loader reports as the field.
    """
    if not ok:
        raise ValueError(f"{field} must be {domain}, got {value}")


def _check_domains(config: object, section: str) -> None:
    """Refuse a field of ``config`` outside its declared ``Domain`` (each entry of a tuple)."""
    for f in fields(config):
        domain = f.metadata.get(DOMAIN)
        if domain is None:
            continue
        value = getattr(config, f.name)
        if isinstance(value, tuple):
            _require(
                all(domain.contains(x) for x in value),
                f"{section}.{f.name}",
                f"a list of numbers, each {domain.words}",
                list(value),
            )
        else:
            shown = repr(value) if domain.choices is not None else value
            _require(domain.contains(value), f"{section}.{f.name}", domain.words, shown)


HASH_OMIT_AT_DEFAULT = "hash_omit_at_default"
"""Field metadata key: a field added after results were first stored, whose default reproduces
the behaviour from before it existed. At that default the scenario's content hash leaves it
out, so stores of the same simulation stay valid (``navsim.study.scenario.ScenarioFile``)."""


def _field(default: object, domain: Domain | None = None, *, opt_in: bool = False) -> object:
    """A field with its domain (None: its type alone), opt-in (see ``HASH_OMIT_AT_DEFAULT``)."""
    metadata: dict = {} if domain is None else {DOMAIN: domain}
    if opt_in:
        metadata[HASH_OMIT_AT_DEFAULT] = True
    return field(default=default, metadata=metadata)


def _opt_in(default: object, domain: Domain | None = None) -> object:
    """A field whose default is the earlier behaviour (see ``HASH_OMIT_AT_DEFAULT``)."""
    return _field(default, domain, opt_in=True)


@dataclass(frozen=True)
class WorldConfig:
    """The flight volume, the mission and the object population."""

    size_m: tuple[float, float, float] = _field((80.0, 80.0, 24.0), POSITIVE)  # paper
    start_m: tuple[float, float, float] = _field((2.0, 40.0, 12.0), FINITE)  # default
    goal_m: tuple[float, float, float] = _field((78.0, 40.0, 12.0), FINITE)  # default
    goal_radius_m: float = _field(2.0, POSITIVE)  # default
    radius_range_m: tuple[float, float] = _field((0.5, 1.5), POSITIVE)  # default
    max_redraws: int = _field(10_000, REDRAWS)  # default: rejection-sampling budget per object
    objects_scale: float = _opt_in(1.0, POSITIVE)  # default 1: a world of N objects draws N; else
    # round(N x objects_scale), e.g. 8 for a box twice as large each way at the same density

    def drawn(self, n_objects: int) -> int:
        """How many objects the world of N = ``n_objects`` holds: round(N x objects_scale)."""
        return n_objects if self.objects_scale == 1.0 else round(n_objects * self.objects_scale)

    def __post_init__(self) -> None:
        _check_domains(self, "world")
        size = self.size_m
        _require(len(size) == 3, "world.size_m", "three positive finite lengths", list(size))
        lo, hi = self.radius_range_m
        _require(
            lo <= hi,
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

SPEED = Domain(
    f"positive and at most the speed of light, {MAX_SPEED_MPS:,.0f} m/s",
    low=0.0,
    low_open=True,
    high=MAX_SPEED_MPS,
)
DRONE_RADIUS = Domain(
    f"at least {MIN_DRONE_RADIUS_M} m and finite (MuJoCo refuses a body of too little inertia)",
    low=MIN_DRONE_RADIUS_M,
)


@dataclass(frozen=True)
class DroneConfig:
    """Double-integrator limits and their MuJoCo realization."""

    dt_s: float = _field(0.2, POSITIVE)  # paper: control step, acceleration held over it
    max_accel_mps2: float = _field(2.5, POSITIVE)  # paper
    max_speed_mps: float = _field(4.0, SPEED)  # paper
    radius_m: float = _field(0.25, DRONE_RADIUS)  # default: collision sphere
    physics_timestep_s: float = _field(0.02, POSITIVE)  # default: must divide dt_s
    integrator: str = _field("euler", choice(INTEGRATORS))  # default: MuJoCo's semi-implicit
    # Euler, or "rk4" (exact)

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
        _check_domains(self, "drone")
        _ = self.substeps


MIN_HEADING_SPEED_MPS = 0.001
"""Lowest heading threshold: slower velocities are braking residue with no direction, and a
drone at rest (the episode fast-forwards it) must not turn its sensor."""


RANGE_TO = ("centre", "surface")
"""Where ``perception.range_m`` is measured to: an object's centre (default) or its surface."""

REDRAW_ANGLE = Domain("an angle in (0, 180] degrees", low=0.0, low_open=True, high=180.0)
FOV = Domain("a full cone angle in (0, 360] degrees", low=0.0, low_open=True, high=360.0)
HEADING_SPEED = Domain(f"a finite speed >= {MIN_HEADING_SPEED_MPS} m/s", low=MIN_HEADING_SPEED_MPS)


@dataclass(frozen=True)
class PerceptionConfig:
    """Sensor range, viewpoint persistence, and the opt-in sensing beyond the paper.

    The paper's sensor (every default here) sees every object within range, in every direction,
    behind anything, and redraws each label independently of the last. ``fov_deg``,
    ``occlusion`` and ``redraw_keep_probability`` relax that (``navsim.perception.sampler``);
    detection probabilities and range-binned matrices belong to the perception model file.
    """

    range_m: float = _field(30.0, POSITIVE)  # paper, measured centre to centre (default)
    redraw_distance_m: float = _field(5.0, POSITIVE)  # paper
    redraw_angle_deg: float = _field(25.0, REDRAW_ANGLE)  # paper
    remember_out_of_range: bool = True  # default: a label outlives the object leaving range
    fov_deg: float = _opt_in(360.0, FOV)  # paper: omnidirectional; full cone about the heading
    occlusion: bool = _opt_in(False)  # paper: none; true: id/ood spheres block the line of sight
    redraw_keep_probability: float = _opt_in(0.0, PROBABILITY)  # paper: 0, redraws independent
    heading_min_speed_mps: float = _opt_in(0.1, HEADING_SPEED)  # default: below it the heading
    # is held
    range_to: str = _opt_in("centre", choice(RANGE_TO))  # default: range_m to the object's
    # centre; "surface": to its surface (an object is in range while its nearest point is),
    # range bins unchanged

    def __post_init__(self) -> None:
        _check_domains(self, "perception")


GAIN = Domain("a fraction in (0, 1]", low=0.0, low_open=True, high=1.0)
ESCAPE_WEIGHT = Domain(">= 1 and finite", low=1.0)


@dataclass(frozen=True)
class PlannerConfig:
    """The voxel A* and the tracking controller."""

    cell_m: float = _field(2.0, POSITIVE)  # paper
    max_expansions: int = _field(0, EXPANSIONS)  # default 0 = one per cell, enough for a
    # consistent heuristic
    lookahead_m: float = _field(1.5, POSITIVE)  # default: carrot distance of the path tracker
    corner_speed_mps: float = _field(1.0, POSITIVE)  # default: speed through a right-angle corner
    speed_gain: float = _field(1.0, GAIN)  # default: fraction of the velocity error removed per
    # step
    escape_weight: float = _field(2.0, ESCAPE_WEIGHT)  # default: cost factor of steps through
    # blocked cells
    body_allowance_m: float = _field(0.25, NON_NEGATIVE)  # default: tracking room kept beyond
    # the drone's radius
    fine_cells_m: tuple[float, ...] = _field((1.0, 0.5), POSITIVE)  # default: lattices tried in
    # turn where the cell_m one finds no path (they keep the believed zones exactly); () for none

    def __post_init__(self) -> None:
        _check_domains(self, "planner")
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

    zone_id_m: float = _field(3.0, NON_NEGATIVE)  # paper: standoff from a known object's surface
    zone_ood_m: float = _field(12.0, NON_NEGATIVE)  # paper: standoff from an unknown obstacle's
    # surface
    time_limit_s: float = _field(120.0, POSITIVE)  # default
    zone_to: str = _field("centre", choice(ZONE_CONVENTIONS))  # default: standoffs end at the
    # drone's centre, or "surface"
    feasibility_margin_m: float = _field(0.5, NON_NEGATIVE)  # default: a feasible world's
    # witness keeps this outside
    no_progress_s: float = _field(60.0, POSITIVE)  # default: within no_progress_m of where it
    # was this long ago:
    no_progress_m: float = _field(0.5, NON_NEGATIVE)  # default: ... the episode ends stuck
    # (no_progress)

    def zone(self, true_class: str) -> float | None:
        """Standoff from the object's surface in metres, or None where there is no zone (bg)."""
        return {"id": self.zone_id_m, "ood": self.zone_ood_m}.get(true_class)

    def centre_offset_m(self, drone_radius_m: float) -> float:
        """What a standoff gains when measured to the drone's centre: 0, or the drone's radius."""
        return drone_radius_m if self.zone_to == "surface" else 0.0

    def __post_init__(self) -> None:
        _check_domains(self, "scoring")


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
