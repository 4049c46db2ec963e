"""The world built into a MuJoCo model, and the drone stepped through it.

The drone is one body on three slide joints (x, y, z) driven by force actuators, gravity off.
Under a force held constant over a control step the velocity follows the double integrator
exactly with either integrator; MuJoCo's semi-implicit Euler (the default) overshoots the
displacement by a h t / 2, RK4 (``drone.integrator = "rk4"``) reproduces p + v t + a t^2 / 2
exactly at three times the cost. MuJoCo adds the contacts. Object geoms are static children of
the world body; background geoms have no collision bits, so only id/ood objects can be hit,
and sit in their own geom group, so that line-of-sight rays can leave them out.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from navsim.config import DroneConfig
from navsim.world import BG, ID, OOD, World

DRONE_MASS_KG = 1.0
"""The drone's mass. Actuator gain equals the mass, so the control input is an acceleration."""

OBSTACLE_GEOM_GROUP = 0
"""MuJoCo geom group of the id/ood objects: what a line-of-sight ray tests (``mj_ray``)."""

BG_GEOM_GROUP = 1
"""MuJoCo geom group of the bg objects, left out of line-of-sight rays (they occlude nothing).
Groups 0-2 are drawn by MuJoCo's default visual options, so renders are unchanged."""

CLASS_RGBA = {
    ID: (0.20, 0.45, 0.85, 1.0),
    OOD: (0.85, 0.25, 0.20, 1.0),
    BG: (0.60, 0.60, 0.60, 0.35),
}


def build_model(world: World, drone: DroneConfig) -> mujoco.MjModel:
    """Compile the world and a drone sphere into an MjModel (the drone's qpos is its position)."""
    spec = mujoco.MjSpec()
    spec.modelname = "navsim"
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.option.timestep = drone.physics_timestep_s
    spec.option.integrator = {
        "rk4": mujoco.mjtIntegrator.mjINT_RK4,
        "euler": mujoco.mjtIntegrator.mjINT_EULER,
    }[drone.integrator]
    body = spec.worldbody.add_body(name="drone")
    for axis, name in zip(np.eye(3), ("x", "y", "z")):
        body.add_joint(name=f"slide_{name}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis)
    body.add_geom(
        name="drone",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[drone.radius_m, 0.0, 0.0],
        mass=DRONE_MASS_KG,
        contype=1,
        conaffinity=1,
        rgba=[0.95, 0.8, 0.1, 1.0],
    )
    for name in ("x", "y", "z"):
        actuator = spec.add_actuator(
            name=f"force_{name}", target=f"slide_{name}", trntype=mujoco.mjtTrn.mjTRN_JOINT
        )
        actuator.gainprm[0] = DRONE_MASS_KG
    for i, (centre, radius, cls) in enumerate(zip(world.centres_m, world.radii_m, world.classes)):
        bits = 0 if cls == BG else 1
        spec.worldbody.add_geom(
            name=f"object_{i}",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[float(radius), 0.0, 0.0],
            pos=[float(x) for x in centre],
            contype=bits,
            conaffinity=bits,
            group=BG_GEOM_GROUP if cls == BG else OBSTACLE_GEOM_GROUP,
            rgba=list(CLASS_RGBA[int(cls)]),
        )
    return spec.compile()


@dataclass
class StepRecord:
    """What one control step did, read back from MuJoCo after every physics sub-step.

    Attributes:
        positions_m: (k, 3) drone position after each sub-step, up to the first state in
            contact (inclusive) when there is one.
        velocities_mps: (k, 3) drone velocity after each sub-step, likewise.
        contact_substep: index into ``positions_m`` of the first state in contact; -1 when that
            state is the control step's start (or when there is no contact).
        contact_object: the object index touched, or -1 when there is no contact.
    """

    positions_m: np.ndarray
    velocities_mps: np.ndarray
    contact_substep: int
    contact_object: int


class Physics:
    """A MuJoCo model of one world with the drone in it; stepped one control step at a time."""

    def __init__(self, world: World, drone: DroneConfig) -> None:
        self.model = build_model(world, drone)
        self.data = mujoco.MjData(self.model)
        self.substeps = drone.substeps
        self._drone_geom = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "drone")
        self._geom_object = np.full(self.model.ngeom, -1, dtype=np.int64)
        for i in range(world.n_objects):
            geom = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, f"object_{i}")
            self._geom_object[geom] = i
        self._positions = np.empty((self.substeps, 3))
        self._velocities = np.empty((self.substeps, 3))
        # Euler's mj_step detects contacts on the state it starts from; RK4's final stage
        # evaluates them on the state it ends in
        self._contact_lag = 1 if drone.integrator == "euler" else 0

    def reset(self, position_m: np.ndarray, velocity_mps: np.ndarray | None = None) -> None:
        """Place the drone at rest (or at ``velocity_mps``) at ``position_m``, time zero."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = position_m
        if velocity_mps is not None:
            self.data.qvel[:] = velocity_mps
        mujoco.mj_forward(self.model, self.data)

    @property
    def position_m(self) -> np.ndarray:
        """The drone's current position (a copy)."""
        return self.data.qpos.copy()

    @property
    def velocity_mps(self) -> np.ndarray:
        """The drone's current velocity (a copy)."""
        return self.data.qvel.copy()

    @property
    def time_s(self) -> float:
        """Simulated time since reset."""
        return float(self.data.time)

    def step(self, accel_mps2: np.ndarray) -> StepRecord:
        """Hold ``accel_mps2`` over one control step; stop early at the first contact."""
        model, data = self.model, self.data
        data.ctrl[:] = accel_mps2
        for k in range(self.substeps):
            mujoco.mj_step(model, data, nstep=1)
            self._positions[k] = data.qpos
            self._velocities[k] = data.qvel
            if data.ncon:
                obj = self._touched_object()
                if obj >= 0:
                    state = k - self._contact_lag
                    return StepRecord(
                        self._positions[: state + 1].copy(),
                        self._velocities[: state + 1].copy(),
                        state,
                        obj,
                    )
        return StepRecord(self._positions.copy(), self._velocities.copy(), -1, -1)

    def _touched_object(self) -> int:
        for g1, g2 in self.data.contact.geom[: self.data.ncon]:
            if self._drone_geom in (g1, g2):
                return int(self._geom_object[g2 if g1 == self._drone_geom else g1])
        return -1
