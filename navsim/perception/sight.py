"""What the sensor can see: its heading, its field of view, and lines of sight between spheres.

The paper's sensor is omnidirectional and sees through everything (``perception.fov_deg = 360``,
``perception.occlusion = false``). Beyond the paper:

- **Heading.** The sensor faces the drone's velocity direction while the speed exceeds
  ``perception.heading_min_speed_mps``; below it the heading keeps its last value (a hovering
  drone's velocity has no meaningful direction). Before the first move it faces the goal.
- **Field of view.** An object is in view when the angle between the heading and the
  direction from the drone's centre to the object's centre is at most half of
  ``perception.fov_deg`` (boundary included; an object centred on the drone is in view).
- **Occlusion.** An object is in line of sight when the closed segment from the drone's centre
  to its centre meets no *other* id/ood sphere, a sphere being the closed ball of its radius:
  a segment that only touches a sphere (tangency) is blocked. That is MuJoCo's own rule
  (``mj_ray`` reports a hit at zero discriminant), so the analytic kernel here and the MuJoCo
  reference ``mujoco_line_of_sight`` agree at tangency too. bg objects are detections of
  background (clutter, shadows) and block nothing; they can themselves be hidden.

The kernel is exact geometry on the ground truth: the closest point of the segment to each
occluder's centre is compared with its radius. A drone whose centre lies inside an id/ood
sphere (already a collision) sees nothing past it.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numba
import numpy as np

from navsim.spatial import SphereIndex, build_index, near_segment
from navsim.world import BG, World

if TYPE_CHECKING:
    import mujoco


class Heading:
    """The sensor's heading: velocity direction above a speed threshold, else the last one.

    Args:
        initial: the direction before the first move (the episode passes goal - start); a zero
            vector means +x.
        min_speed_mps: speeds at or below this keep the last heading, >= 0.
    """

    def __init__(self, initial: np.ndarray, min_speed_mps: float) -> None:
        initial = np.asarray(initial, dtype=float)
        norm = float(np.linalg.norm(initial))
        self.direction = initial / norm if norm > 0 else np.array([1.0, 0.0, 0.0])
        self._min_speed = min_speed_mps

    def update(self, velocity_mps: np.ndarray) -> np.ndarray:
        """Follow ``velocity_mps`` if it is fast enough; return the (unit) heading."""
        velocity = np.asarray(velocity_mps, dtype=float)
        speed = math.sqrt(float(velocity @ velocity))
        if speed > self._min_speed:
            self.direction = velocity / speed
        return self.direction


def occluders(world: World) -> np.ndarray:
    """Indices of the objects that block lines of sight: the physical (id/ood) ones."""
    return np.flatnonzero(world.classes != BG).astype(np.int64)


class SightTest:
    """The field-of-view and line-of-sight test of one world, set up once per episode.

    Args:
        centres_m: (n, 3) object centres.
        radii_m: (n,) object radii in metres.
        blocking: indices of the objects that occlude (``occluders``).
        fov_deg: full cone angle in (0, 360]; 360 tests nothing.
        occlusion: test the lines of sight.
        index: optional spatial index of ``centres_m`` (built here without one). Only the
            occluders whose centres lie within the largest occluder radius of a line of sight
            are tested: no other can touch it, so the answer is the same as testing them all.
    """

    def __init__(
        self,
        centres_m: np.ndarray,
        radii_m: np.ndarray,
        blocking: np.ndarray,
        *,
        fov_deg: float,
        occlusion: bool,
        index: SphereIndex | None = None,
    ) -> None:
        self._centres = np.ascontiguousarray(centres_m, dtype=np.float64).reshape(-1, 3)
        self._radii = np.asarray(radii_m, dtype=np.float64)
        blocking = np.asarray(blocking, dtype=np.int64)
        if index is None:
            centres = self._centres
            upper = tuple(np.maximum(centres.max(axis=0), 1.0)) if len(centres) else (1.0,) * 3
            index = build_index(centres, self._radii, upper)
        self._index = index.arrays
        self._occluder = np.zeros(len(self._centres), dtype=np.bool_)
        self._occluder[blocking] = True
        self._reach = float(self._radii[blocking].max()) if blocking.size else 0.0
        self._fov_deg = fov_deg
        self._check_fov = fov_deg < 360.0
        self._cos_half = math.cos(math.radians(fov_deg / 2.0))
        self._occlusion = occlusion

    def kernel_tables(self) -> tuple:
        """What ``_in_sight`` tests with, for a compiled caller (``navsim.perception.sampler``).

        (flags: on, field of view, occlusion; cos of the half angle; radii; which objects
        occlude; the index's arrays; the largest occluder radius.)
        """
        flags = np.array([1, self._check_fov, self._occlusion], dtype=np.int64)
        return (flags, self._cos_half, self._radii, self._occluder, self._index, self._reach)

    def __call__(
        self, position_m: np.ndarray, heading: np.ndarray | None, candidates: np.ndarray
    ) -> np.ndarray:
        """Per candidate object, whether it is in the field of view and (if asked) in sight.

        Args:
            position_m: (3,) the drone's centre.
            heading: (3,) unit heading; read only when ``fov_deg < 360``.
            candidates: indices of the objects to test.

        Returns:
            (len(candidates),) bool, in the order of ``candidates``.
        """
        if self._check_fov and heading is None:
            raise ValueError(
                f"a field of view of {self._fov_deg:g} degrees needs the sensor's heading"
            )
        return _in_sight(
            np.asarray(position_m, dtype=np.float64),
            np.zeros(3) if heading is None else np.asarray(heading, dtype=np.float64),
            self._centres,
            self._radii,
            self._occluder,
            np.asarray(candidates, dtype=np.int64),
            self._cos_half,
            self._check_fov,
            self._occlusion,
            self._index,
            self._reach,
        )


def in_sight(
    position_m: np.ndarray,
    heading: np.ndarray | None,
    centres_m: np.ndarray,
    radii_m: np.ndarray,
    blocking: np.ndarray,
    candidates: np.ndarray,
    *,
    fov_deg: float,
    occlusion: bool,
    index: SphereIndex | None = None,
) -> np.ndarray:
    """``SightTest`` set up and asked once: see there for the arguments and the result."""
    test = SightTest(centres_m, radii_m, blocking, fov_deg=fov_deg, occlusion=occlusion,
                     index=index)  # fmt: skip
    return test(position_m, heading, candidates)


@numba.njit(cache=True)
def _in_sight(
    position, heading, centres, radii, occluder, candidates, cos_half, fov, occlusion, index,
    reach,
):  # fmt: skip
    starts, order, dims, cell, indexed = index
    out = np.ones(candidates.size, dtype=np.bool_)
    for n in range(candidates.size):
        i = candidates[n]
        d0 = centres[i, 0] - position[0]
        d1 = centres[i, 1] - position[1]
        d2 = centres[i, 2] - position[2]
        length2 = d0 * d0 + d1 * d1 + d2 * d2
        if fov and length2 > 0.0:
            if d0 * heading[0] + d1 * heading[1] + d2 * heading[2] < math.sqrt(length2) * cos_half:
                out[n] = False
                continue
        if not occlusion:
            continue
        near = near_segment(starts, order, dims, cell, indexed, position, centres[i], reach)
        for m in range(near.size):
            j = near[m]
            if j == i or not occluder[j]:
                continue
            w0 = centres[j, 0] - position[0]
            w1 = centres[j, 1] - position[1]
            w2 = centres[j, 2] - position[2]
            t = 0.0
            if length2 > 0.0:
                t = min(1.0, max(0.0, (w0 * d0 + w1 * d1 + w2 * d2) / length2))
            q0 = w0 - t * d0
            q1 = w1 - t * d1
            q2 = w2 - t * d2
            if q0 * q0 + q1 * q1 + q2 * q2 <= radii[j] * radii[j]:
                out[n] = False
                break
    return out


def mujoco_line_of_sight(
    model: mujoco.MjModel, data: mujoco.MjData, position_m: np.ndarray, targets: np.ndarray
) -> np.ndarray:
    """The reference: per target object, whether MuJoCo's ray to its centre is unobstructed.

    Casts ``mj_ray`` from ``position_m`` towards each target's centre over the id/ood geoms
    (geom group ``OBSTACLE_GEOM_GROUP``; bg geoms are in another group), excluding the drone's
    body and, for the duration of its own ray, the target's geom (moved to an unused group and
    back). The line of sight is blocked when the nearest hit lies within the segment. Valid
    for a drone centre outside every id/ood sphere (every state an episode can be in: a
    centre inside one is past a collision).

    Args:
        model: a model built by ``navsim.physics.build_model`` (geoms named ``object_<i>``).
        data: its data, after ``mj_forward`` (geom poses set).
        position_m: (3,) the ray origin, the drone's centre.
        targets: indices of the objects to test.

    Returns:
        (len(targets),) bool, True where the object is in line of sight.
    """
    import mujoco  # here, not at import: rendering must choose MUJOCO_GL before mujoco loads

    from navsim.physics import OBSTACLE_GEOM_GROUP

    mask = np.zeros(mujoco.mjNGROUP, dtype=np.uint8)
    mask[OBSTACLE_GEOM_GROUP] = 1
    hidden_group = mujoco.mjNGROUP - 1
    drone_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "drone")
    origin = np.asarray(position_m, dtype=np.float64)
    hit = np.zeros(1, dtype=np.int32)
    out = np.ones(len(targets), dtype=bool)
    for n, i in enumerate(targets):
        geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"object_{int(i)}")
        group = int(model.geom_group[geom])
        model.geom_group[geom] = hidden_group
        try:
            towards = data.geom_xpos[geom] - origin
            x = mujoco.mj_ray(model, data, origin, towards, mask, 1, drone_body, hit)
        finally:
            model.geom_group[geom] = group
        out[n] = not 0.0 <= x <= 1.0
    return out
