"""The world as plain data: object centres, radii, true classes and physical flags."""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import numba
import numpy as np

from navsim.config import TRUE_CLASSES, Scenario, ScoringConfig, WorldConfig
from navsim.seeding import world_rng
from navsim.spatial import SphereIndex, build_index

ID, OOD, BG = 0, 1, 2
"""Integer codes of the true classes, the row indices of a confusion matrix."""


@dataclass(frozen=True, eq=False)
class World:
    """Static spherical objects in the flight volume.

    Attributes:
        config: the world section the objects were drawn under.
        centres_m: (N, 3) object centres, inside the volume.
        radii_m: (N,) sphere radii.
        classes: (N,) true class codes (ID, OOD, BG), known to the simulator only.
        zones_m: (N,) ground-truth standoff from each surface to the drone's centre (the
            scenario's standoff, plus the drone's radius under ``scoring.zone_to =
            "surface"``); NaN where there is none (bg).
    """

    config: WorldConfig
    centres_m: np.ndarray
    radii_m: np.ndarray
    classes: np.ndarray
    zones_m: np.ndarray

    @property
    def n_objects(self) -> int:
        """Number of objects N."""
        return len(self.radii_m)

    @property
    def physical(self) -> np.ndarray:
        """(N,) True where the drone can hit the object (id and ood; bg is traversable)."""
        return self.classes != BG

    @functools.cached_property
    def index(self) -> SphereIndex:
        """The spatial index of the centres (``navsim.spatial``), built on first use."""
        return build_index(self.centres_m, self.radii_m, self.config.size_m)

    def class_names(self) -> list[str]:
        """The true class of every object as a name."""
        return [TRUE_CLASSES[c] for c in self.classes]

    def to_dict(self) -> dict:
        """JSON-ready form (lists of floats), for traces."""
        return {
            "centres_m": self.centres_m.tolist(),
            "radii_m": self.radii_m.tolist(),
            "classes": self.class_names(),
        }


def class_counts(n_objects: int) -> tuple[int, int, int]:
    """Equal parts id / ood / bg; a remainder of one goes to id, of two to id and ood."""
    if n_objects < 0:
        raise ValueError(f"the number of objects must be >= 0, got {n_objects}")
    base, rest = divmod(n_objects, 3)
    return base + (rest >= 1), base + (rest >= 2), base


def scenario_world(scenario: Scenario, n_objects: int, seed: int) -> World:
    """The world of (scenario, N, seed): ``generate_world`` under the scenario's sections.

    It holds ``scenario.world.drawn(N)`` objects: N unless ``world.objects_scale`` is set.
    """
    return generate_world(
        scenario.world, scenario.scoring, scenario.world.drawn(n_objects), seed,
        drone_radius_m=scenario.drone.radius_m,
    )  # fmt: skip


def generate_world(
    config: WorldConfig,
    scoring: ScoringConfig,
    n_objects: int,
    seed: int,
    *,
    drone_radius_m: float | None = None,
) -> World:
    """Draw the world of (config, N, seed); identical for every agent at that seed.

    Centres are uniform in the volume and radii uniform in ``config.radius_range_m``. An object
    is redrawn while the start or the goal lies inside its own ground-truth zone (radius plus
    standoff), so no mission is lost before it starts. The draws do not depend on the zone
    convention; only which draws are rejected does.

    Args:
        config: the volume, mission and object population.
        scoring: the zones.
        n_objects: N.
        seed: the world seed.
        drone_radius_m: the drone's radius; needed where standoffs end at the drone's surface
            (``scoring.zone_to = "surface"``).

    Raises:
        ValueError: on N < 0, when an object cannot be placed within ``config.max_redraws``
            (at once, before any draw, where its smallest keep-out exceeds the room the volume
            leaves: no draw could clear it), or for a surface convention without the drone's
            radius. The placement message is one line naming the parameters that decide it.
    """
    classes, zones = _classes_and_zones(scoring, n_objects, drone_radius_m)
    problem = placement_problem(config, scoring, n_objects, drone_radius_m=drone_radius_m)
    if problem is not None:
        raise ValueError(problem)
    rng = world_rng(seed, n_objects)
    size = np.asarray(config.size_m, dtype=float)
    endpoints = np.array([config.start_m, config.goal_m], dtype=float)
    lo, hi = config.radius_range_m
    room = _room_m(config) if n_objects else 0.0
    centres = np.empty((n_objects, 3))
    radii = np.empty(n_objects)
    # Each draw takes four uniforms from the stream (centre x, y, z, then the radius), exactly
    # as rng.uniform(0, 1, 3) * size and rng.uniform(lo, hi) would; they are drawn in blocks and
    # the compiled loop takes them in order, so a block boundary changes nothing.
    placed, used, stream = 0, 0, np.empty(0)
    while placed < n_objects:
        stream, used = np.concatenate([stream[used:], rng.random(4 * (n_objects - placed) + 64)]), 0
        placed, used, failed = _place(
            stream, used, placed, centres, radii, zones, size, endpoints, float(lo), float(hi),
            config.max_redraws,
        )  # fmt: skip
        if failed:
            raise ValueError(
                _placement_problem(
                    config, scoring, placed, classes[placed], float(zones[placed]), room
                )  # fmt: skip
            )
    return World(config=config, centres_m=centres, radii_m=radii, classes=classes, zones_m=zones)


def _classes_and_zones(
    scoring: ScoringConfig, n_objects: int, drone_radius_m: float | None
) -> tuple[np.ndarray, np.ndarray]:
    """The true class of each of the N objects (id, then ood, then bg) and its zone (NaN: none)."""
    n_id, n_ood, n_bg = class_counts(n_objects)
    classes = np.repeat(np.array([ID, OOD, BG], dtype=np.int8), [n_id, n_ood, n_bg])
    if scoring.zone_to == "surface" and drone_radius_m is None:
        raise ValueError("zones measured to the drone's surface need the drone's radius")
    offset = scoring.centre_offset_m(drone_radius_m or 0.0)
    zones = np.array(
        [np.nan if (z := scoring.zone(TRUE_CLASSES[c])) is None else z + offset for c in classes],
        dtype=float,
    )
    return classes, zones


def placement_problem(
    config: WorldConfig,
    scoring: ScoringConfig,
    n_objects: int,
    *,
    drone_radius_m: float | None = None,
) -> str | None:
    """Why no world of N objects can be drawn, whatever the seed, or None where one may be.

    Where an object's smallest keep-out (the smallest radius plus its zone) exceeds the room
    the volume leaves from both the start and the goal (``_room_m``), no draw can clear them:
    one line naming the parameters that decide it. Nothing is drawn; a budget that runs out
    (``world.max_redraws``) shows only when the world is drawn.
    """
    if n_objects < 1:
        return None
    if scoring.zone_to == "surface" and drone_radius_m is None:
        raise ValueError("zones measured to the drone's surface need the drone's radius")
    offset = scoring.centre_offset_m(drone_radius_m or 0.0)
    n_id, n_ood, _ = class_counts(n_objects)
    room = _room_m(config)
    lo = config.radius_range_m[0]
    for code, first, count in ((ID, 0, n_id), (OOD, n_id, n_ood)):  # objects come in that order
        zone = scoring.zone(TRUE_CLASSES[code])
        if count and zone is not None and lo + zone + offset > room:
            return _placement_problem(config, scoring, first, code, zone + offset, room)
    return None


def _room_m(config: WorldConfig) -> float:
    """The farthest any point of the volume lies from both the start and the goal (m).

    The larger of min(distance to start, distance to goal) lies at a vertex of the box cut by
    the plane halfway between the two: a corner of the box, or where that plane crosses an edge.
    """
    size, start, goal = config.size_m, config.start_m, config.goal_m
    corners = list(itertools.product(*[(0.0, s) for s in size]))
    normal = [g - a for a, g in zip(start, goal)]
    offset = sum(n * (a + g) / 2 for n, a, g in zip(normal, start, goal))
    points = list(corners)
    for axis in range(3):
        if normal[axis] == 0:
            continue
        for corner in (c for c in corners if c[axis] == 0.0):  # one per edge along the axis
            rest = sum(n * x for k, (n, x) in enumerate(zip(normal, corner)) if k != axis)
            t = (offset - rest) / normal[axis]
            if 0.0 <= t <= size[axis]:
                points.append(tuple(t if k == axis else x for k, x in enumerate(corner)))
    return max(min(math.dist(p, start), math.dist(p, goal)) for p in points)


def _placement_problem(
    config: WorldConfig, scoring: ScoringConfig, i: int, code: int, zone: float, room: float
) -> str:
    """Why object ``i`` could not be placed, as one line naming the parameters that decide it.

    Its keep-out (radius plus zone) either exceeds ``room`` (``_room_m``), so no draw can
    clear the start and the goal, or only the draw budget ran out.
    """
    name = TRUE_CLASSES[code]
    lo, hi = config.radius_range_m
    surface = (
        " + drone.radius_m (scoring.zone_to = 'surface')" if scoring.zone_to == "surface" else ""
    )
    keep_out = (
        f"its keep-out of {lo + zone:g} to {hi + zone:g} m (world.radius_range_m + "
        f"scoring.zone_{name}_m{surface})"
    )
    head = f"object {i} ({name}) could not be placed clear of the start and goal"
    if lo + zone > room:
        return (
            f"{head}: {keep_out} exceeds {room:g} m, the farthest any point of world.size_m = "
            f"{list(config.size_m)} lies from both world.start_m and world.goal_m: shrink "
            f"scoring.zone_{name}_m or world.radius_range_m, or enlarge world.size_m"
        )
    return (
        f"{head} in {config.max_redraws} draws (world.max_redraws): few points of world.size_m "
        f"= {list(config.size_m)} clear {keep_out}: raise world.max_redraws, or make room "
        f"(world.size_m, world.radius_range_m, scoring.zone_{name}_m)"
    )


@numba.njit(cache=True)
def _place(stream, used, placed, centres, radii, zones, size, endpoints, lo, hi, max_draws):
    """Place objects from ``placed`` on with the uniforms ``stream[used:]``, in order.

    An object is redrawn while the start or the goal lies within its radius plus its zone.
    Returns (objects placed, uniforms used, True when one failed ``max_draws`` draws); stops
    early, with the object's draws so far not counted, when the stream runs out.
    """
    n = centres.shape[0]
    while placed < n:
        zone = zones[placed]
        start = used
        for _ in range(max_draws):
            if used + 4 > stream.size:
                return placed, start, False
            x = stream[used] * size[0]
            y = stream[used + 1] * size[1]
            z = stream[used + 2] * size[2]
            radius = lo + (hi - lo) * stream[used + 3]
            used += 4
            if zone != zone:
                break
            keep_out = radius + zone
            clear = True
            for e in range(endpoints.shape[0]):
                dx, dy, dz = endpoints[e, 0] - x, endpoints[e, 1] - y, endpoints[e, 2] - z
                if not math.sqrt(dx * dx + dy * dy + dz * dz) >= keep_out:
                    clear = False
            if clear:
                break
        else:
            return placed, used, True
        centres[placed, 0], centres[placed, 1], centres[placed, 2] = x, y, z
        radii[placed] = radius
        placed += 1
    return placed, used, False
