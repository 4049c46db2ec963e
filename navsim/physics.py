"""The world built into a MuJoCo model, and the drone stepped through it.

The drone is one body on three slide joints (x, y, z) driven by force actuators, gravity off.
Under a force held constant over a control step the velocity follows the double integrator
exactly with either integrator; MuJoCo's semi-implicit Euler (the default) overshoots the
displacement by a h t / 2, RK4 (``drone.integrator = "rk4"``) reproduces p + v t + a t^2 / 2
exactly at three times the cost. MuJoCo adds the contacts. Object geoms are static children of
the world body; background geoms have no collision bits, so only id/ood objects can be hit,
and sit in their own geom group, so that line-of-sight rays can leave them out.

A control step's sub-steps run in one compiled call (``_substeps``): MuJoCo's own C ``mj_step``,
called from numba on the bindings' model and data (``step_function_address``), with the state
read back after each sub-step and a contact sensor on the drone saying when its contacts begin.
The Python loop over ``mujoco.mj_step`` gives the same states bit for bit and stays as the
fallback: with ``Physics(..., compiled=False)``, where the C library cannot be found, and under
RK4 (whose contacts come from its last stage, after the sensors are computed).

MuJoCo's sleeping is enabled: the static object geoms are then placed once, when the model is
made, instead of at every step (the drone's own tree never sleeps, so its motion is unchanged).

A world of many objects is flown in a window (``Physics(..., window_m=W)``, which
``physics_window`` chooses): the model holds the id/ood objects whose surface lies within W of
the window's centre, and is rebuilt around the drone before a control step could carry the drone
farther than W - drone radius from that centre. A drone within W - r of the centre can only touch
an object whose surface is within W of it, so every contact MuJoCo reports is one the whole world
would give, at the same sub-step: the drone's motion does not depend on the static geoms, and its
state (position, velocity, time) carries over to the new model unchanged.
"""

from __future__ import annotations

import ctypes
import functools
import weakref
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from navsim.config import DroneConfig
from navsim.world import BG, ID, OOD, World

WINDOW_M = 40.0
"""Radius of the physics window (a speed choice; contacts do not depend on it): the model is
rebuilt about every 39 m of flight."""

WINDOW_MIN_OBJECTS = 400
"""Worlds with more id/ood objects than this are flown in a window; smaller ones in one model,
which costs less than rebuilding (a model costs about 30 us per object to build)."""

DRONE_MASS_KG = 1.0
"""The drone's mass. Actuator gain equals the mass, so the control input is an acceleration."""

OBSTACLE_GEOM_GROUP = 0
"""MuJoCo geom group of the id/ood objects: what a line-of-sight ray tests (``mj_ray``)."""

BG_GEOM_GROUP = 1
"""MuJoCo geom group of the bg objects, left out of line-of-sight rays (they occlude nothing).
Groups 0-2 are drawn by MuJoCo's default visual options, so renders are unchanged."""

TOUCH_SENSOR = "drone_touch"
"""Name of the drone's contact sensor: its one value is the number of contacts the drone is in
(``mjSENS_CONTACT`` with the ``found`` field), computed within each ``mj_step`` as the contacts
are (so it is nonzero exactly when ``data.ncon`` is after that step)."""

CLASS_RGBA = {
    ID: (0.20, 0.45, 0.85, 1.0),
    OOD: (0.85, 0.25, 0.20, 1.0),
    BG: (0.60, 0.60, 0.60, 0.35),
}


def physics_window(world: World) -> float | None:
    """The window radius to fly ``world`` in (``WINDOW_M``), or None for one model of it all."""
    return WINDOW_M if int(np.count_nonzero(world.physical)) > WINDOW_MIN_OBJECTS else None


def build_model(
    world: World, drone: DroneConfig, objects: np.ndarray | None = None
) -> mujoco.MjModel:
    """Compile the world and a drone sphere into an MjModel (the drone's qpos is its position).

    Args:
        world: the objects.
        drone: the drone's size, timestep and integrator.
        objects: the indices of the objects to include, ascending (default: all).
    """
    spec = mujoco.MjSpec()
    spec.modelname = "navsim"
    spec.option.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.option.timestep = drone.physics_timestep_s
    spec.option.integrator = {
        "rk4": mujoco.mjtIntegrator.mjINT_RK4,
        "euler": mujoco.mjtIntegrator.mjINT_EULER,
    }[drone.integrator]
    body = spec.worldbody.add_body(name="drone")
    body.sleep = mujoco.mjtSleepPolicy.mjSLEEP_NEVER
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
    touch = spec.add_sensor(
        name=TOUCH_SENSOR,
        type=mujoco.mjtSensor.mjSENS_CONTACT,
        objtype=mujoco.mjtObj.mjOBJ_GEOM,
        objname="drone",
    )
    touch.intprm[0] = 1 << int(mujoco.mjtConDataField.mjCONDATA_FOUND)  # report: found
    touch.intprm[2] = 1  # one slot: the count of the drone's contacts
    indices = np.arange(world.n_objects) if objects is None else np.asarray(objects, dtype=int)
    centres, radii = world.centres_m[indices].tolist(), world.radii_m[indices].tolist()
    classes = world.classes[indices].tolist()
    for i, centre, radius, cls in zip(indices.tolist(), centres, radii, classes):
        bits = 0 if cls == BG else 1
        spec.worldbody.add_geom(
            name=f"object_{i}",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[radius, 0.0, 0.0],
            pos=centre,
            contype=bits,
            conaffinity=bits,
            group=BG_GEOM_GROUP if cls == BG else OBSTACLE_GEOM_GROUP,
            rgba=list(CLASS_RGBA[cls]),
        )
    return spec.compile()


@functools.cache
def step_function_address() -> int | None:
    """The address of ``mj_step`` in the MuJoCo C library the bindings loaded, or None.

    The library ships inside the ``mujoco`` package; opening it again by its path returns the
    handle already loaded, so the function is the one ``mujoco.mj_step`` calls.
    """
    folder = Path(mujoco.__file__).parent
    for path in sorted(folder.glob("libmujoco.so*")) + sorted(folder.glob("libmujoco*.dylib")):
        try:
            library = ctypes.CDLL(str(path))
        except OSError:
            continue
        return ctypes.cast(library.mj_step, ctypes.c_void_p).value
    return None


@intrinsic
def _mj_step(typingctx, function, model, data):
    """Call ``void mj_step(const mjModel*, mjData*)`` at address ``function`` (all three ints)."""
    signature = types.void(types.intp, types.intp, types.intp)

    def codegen(context, builder, sig, args):
        address, model_pointer, data_pointer = args
        pointer = ir.IntType(8).as_pointer()
        function_type = ir.FunctionType(ir.VoidType(), [pointer, pointer])
        callee = builder.inttoptr(address, function_type.as_pointer())
        builder.call(
            callee,
            [builder.inttoptr(model_pointer, pointer), builder.inttoptr(data_pointer, pointer)],
        )
        return context.get_dummy_value()

    return signature, codegen


@numba.njit(cache=True)
def _substeps(function, model, data, qpos, qvel, touch, positions, velocities):
    """Step MuJoCo ``len(positions)`` times, recording qpos and qvel after each step.

    Stops after the first step whose contacts include the drone (``touch``: the contact
    sensor's value, a view of ``data.sensordata``) and returns its index; -1 without one.
    """
    for k in range(positions.shape[0]):
        _mj_step(function, model, data)
        for axis in range(3):
            positions[k, axis] = qpos[axis]
            velocities[k, axis] = qvel[axis]
        if touch[0] > 0.0:
            return k
    return -1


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


_WHOLE_MODELS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _whole_model(world: World, drone: DroneConfig) -> mujoco.MjModel:
    """``build_model`` of every object, kept while the world lives (agents share a world)."""
    models = _WHOLE_MODELS.setdefault(world, {})
    if drone not in models:
        models[drone] = build_model(world, drone)
    return models[drone]


class Physics:
    """A MuJoCo model of one world with the drone in it; stepped one control step at a time.

    Args:
        world: the objects.
        drone: the drone.
        window_m: None for one model of every object; else the radius of the window of id/ood
            objects the model holds about the drone (see the module docstring).
        compiled: step through the compiled sub-step loop where MuJoCo's C library is found
            and the integrator is Euler (the same states and contacts as the Python loop, bit
            for bit); False: always the Python loop.
    """

    def __init__(
        self,
        world: World,
        drone: DroneConfig,
        *,
        window_m: float | None = None,
        compiled: bool = True,
    ) -> None:
        # the sensor is computed at a step's start, where Euler's contacts are detected too;
        # RK4's are those of its last stage, so RK4 steps through the Python loop
        euler = drone.integrator == "euler"
        self._step_function = step_function_address() if compiled and euler else None
        self._world = world
        self._drone = drone
        self._window_m = window_m
        self._window_centre = np.zeros(3)
        self.substeps = drone.substeps
        self._positions = np.empty((self.substeps, 3))
        self._velocities = np.empty((self.substeps, 3))
        # Euler's mj_step detects contacts on the state it starts from; RK4's final stage
        # evaluates them on the state it ends in
        self._contact_lag = 1 if drone.integrator == "euler" else 0
        self.rebuilds = 0
        if window_m is None:
            self._load(None)
        else:
            if not window_m > drone.radius_m + drone.dt_s * (
                drone.max_speed_mps + drone.max_accel_mps2 * drone.dt_s
            ):
                raise ValueError(f"a physics window of {window_m} m is too small for one step")
            self._load(np.zeros(3))

    def _load(self, centre: np.ndarray | None) -> None:
        """Build the model (of every object, or of the window about ``centre``) and its data."""
        world = self._world
        objects = None
        if centre is not None:
            near = world.index.near_point(centre, self._window_m + world.index.max_radius_m)
            gap = np.linalg.norm(world.centres_m[near] - centre, axis=1) - world.radii_m[near]
            objects = near[world.physical[near] & (gap <= self._window_m)]
            self._window_centre = np.array(centre, dtype=float)
        self.model = (
            build_model(world, self._drone, objects)
            if objects is not None
            else (_whole_model(world, self._drone))
        )
        self.data = mujoco.MjData(self.model)
        self._qpos, self._qvel, self._ctrl = self.data.qpos, self.data.qvel, self.data.ctrl
        touch = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SENSOR, TOUCH_SENSOR)
        self._touch = self.data.sensordata[self.model.sensor_adr[touch] :][:1]
        self._drone_geom = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "drone")
        self._geom_object = np.full(self.model.ngeom, -1, dtype=np.int64)
        for i in range(world.n_objects) if objects is None else objects.tolist():
            geom = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, f"object_{i}")
            self._geom_object[geom] = i

    def _recentre(self, position: np.ndarray) -> None:
        """Rebuild the window about ``position``, carrying the drone's state over."""
        qpos, qvel, time = self.data.qpos.copy(), self.data.qvel.copy(), self.data.time
        self._load(position)
        self.data.qpos[:], self.data.qvel[:], self.data.time = qpos, qvel, time
        mujoco.mj_forward(self.model, self.data)
        self.rebuilds += 1

    def reset(self, position_m: np.ndarray, velocity_mps: np.ndarray | None = None) -> None:
        """Place the drone at rest (or at ``velocity_mps``) at ``position_m``, time zero."""
        if self._window_m is not None:
            self._load(np.asarray(position_m, dtype=float))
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
        if self._window_m is not None:
            self._keep_in_window(np.asarray(accel_mps2, dtype=float))
        model, data = self.model, self.data
        positions, velocities = self._positions, self._velocities
        self._ctrl[:] = accel_mps2
        if self._step_function is not None:
            touched = _substeps(self._step_function, model._address, data._address, self._qpos,
                                self._qvel, self._touch, positions, velocities)  # fmt: skip
        else:
            touched = self._python_substeps()
        if touched >= 0:
            return self.contact_record(touched)
        return StepRecord(positions.copy(), velocities.copy(), -1, -1)

    def contact_record(self, touched: int) -> StepRecord:
        """The record of a step whose sub-step ``touched`` (0-based) found the drone's contact.

        MuJoCo's data is as that sub-step left it; the record ends at the first state in
        contact (Euler detects a contact on the state a sub-step starts from).
        """
        obj = self._touched_object()
        if obj < 0:  # the model holds the drone and object geoms only
            raise RuntimeError("MuJoCo reported a contact of the drone with no object")
        state = touched - self._contact_lag
        positions, velocities = self._positions, self._velocities
        return StepRecord(positions[: state + 1].copy(), velocities[: state + 1].copy(), state, obj)

    def _python_substeps(self) -> int:
        """``_substeps`` through the bindings: the first step in contact (-1: none)."""
        model, data = self.model, self.data
        qpos, qvel = self._qpos, self._qvel
        positions, velocities = self._positions, self._velocities
        for k in range(self.substeps):
            mujoco.mj_step(model, data)
            positions[k] = qpos
            velocities[k] = qvel
            if data.ncon:
                return k
        return -1

    def _keep_in_window(self, accel: np.ndarray) -> None:
        """Recentre the window unless the whole coming step stays within W - r of its centre.

        Under a constant acceleration a the speed at time t of the step is at most |v| + |a| t,
        so no sub-step state lies farther than dt (|v| + |a| dt) from the step's start.
        """
        p, v = self.data.qpos, self.data.qvel
        dt = self._drone.dt_s
        reach = dt * (float(np.linalg.norm(v)) + float(np.linalg.norm(accel)) * dt)
        offset = float(np.linalg.norm(p - self._window_centre))
        if offset + reach > self._window_m - self._drone.radius_m:
            self._recentre(p.copy())

    def _touched_object(self) -> int:
        """The lowest object index among the drone's contacts (-1: none with an object)."""
        touched = -1
        for g1, g2 in self.data.contact.geom[: self.data.ncon]:
            if self._drone_geom in (g1, g2):
                obj = int(self._geom_object[g2 if g1 == self._drone_geom else g1])
                if obj >= 0 and (touched < 0 or obj < touched):
                    touched = obj
        return touched
