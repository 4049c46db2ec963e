import numpy as np
import pytest
from conftest import make_world

from navsim.config import DroneConfig, ScoringConfig, WorldConfig
from navsim.physics import WINDOW_M, Physics, physics_window
from navsim.world import BG, ID, OOD, generate_world


def test_constant_acceleration_gives_half_a_t_squared_exactly_with_rk4():
    drone = DroneConfig(integrator="rk4")
    physics = Physics(make_world([]), drone)
    p0 = np.array([10.0, 20.0, 5.0])
    v0 = np.array([0.5, -1.0, 0.0])
    physics.reset(p0, v0)
    accel = np.array([1.2, -0.7, 0.4])
    for step in range(1, 26):
        record = physics.step(accel)
        for k, (p, v) in enumerate(zip(record.positions_m, record.velocities_mps)):
            t = (step - 1) * drone.dt_s + (k + 1) * drone.physics_timestep_s
            np.testing.assert_allclose(p, p0 + v0 * t + 0.5 * accel * t**2, rtol=0, atol=1e-9)
            np.testing.assert_allclose(v, v0 + accel * t, rtol=0, atol=1e-9)
    assert physics.time_s == pytest.approx(25 * drone.dt_s)


def test_timestep_must_divide_control_step():
    with pytest.raises(ValueError, match="divide"):
        DroneConfig(physics_timestep_s=0.03)
    assert DroneConfig(physics_timestep_s=0.05).substeps == 4


def _fly_straight_into(cls, integrator="euler"):
    world = make_world([((10.0, 40.0, 12.0), 1.0, cls)])
    physics = Physics(world, DroneConfig(integrator=integrator))
    physics.reset(np.array([2.0, 40.0, 12.0]), np.array([2.0, 0.0, 0.0]))
    for _ in range(40):
        record = physics.step(np.zeros(3))
        if record.contact_object >= 0:
            return record, physics
    return record, physics


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
@pytest.mark.parametrize("cls", [ID, OOD])
def test_flying_into_a_physical_object_is_a_mujoco_contact(cls, integrator):
    record, _ = _fly_straight_into(cls, integrator)
    assert record.contact_object == 0
    # the first sub-step whose read-back position overlaps (centre distance < 1 + 0.25 m)
    x = record.positions_m[-1, 0]
    assert 10.0 - 1.25 <= x < 10.0 - 1.25 + 2.0 * 0.02
    assert record.positions_m[-2, 0] < 10.0 - 1.25


def test_background_objects_do_not_collide():
    record, physics = _fly_straight_into(BG)
    assert record.contact_object == -1
    assert physics.position_m[0] > 12.0


def test_constant_acceleration_gives_half_a_t_squared_with_the_default_euler():
    drone = DroneConfig()
    assert drone.integrator == "euler"
    physics = Physics(make_world([]), drone)
    p0, v0 = np.array([10.0, 20.0, 5.0]), np.array([0.5, -1.0, 0.0])
    physics.reset(p0, v0)
    accel = np.array([1.2, -0.7, 0.4])
    h = drone.physics_timestep_s
    for step in range(1, 26):
        record = physics.step(accel)
        for k, (p, v) in enumerate(zip(record.positions_m, record.velocities_mps)):
            t = (step - 1) * drone.dt_s + (k + 1) * h
            # semi-implicit Euler: v exact, p_n = p0 + v0 t + a t^2 / 2 + a h t / 2
            np.testing.assert_allclose(v, v0 + accel * t, rtol=0, atol=1e-9)
            exact = p0 + v0 * t + 0.5 * accel * t**2
            np.testing.assert_allclose(p, exact + 0.5 * accel * h * t, rtol=0, atol=1e-9)
            assert np.all(np.abs(p - exact) <= 0.5 * np.abs(accel) * h * t + 1e-9)


def test_unknown_integrator_is_rejected():
    with pytest.raises(ValueError, match="integrator"):
        DroneConfig(integrator="verlet")


def dense_world(n, size, seed):
    mid = (size[1] / 2, size[2] / 2)
    config = WorldConfig(size_m=size, start_m=(2.0, *mid), goal_m=(size[0] - 2.0, *mid))
    return generate_world(config, ScoringConfig(zone_id_m=0.0, zone_ood_m=0.0), n, seed)


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_a_window_of_the_world_gives_the_steps_and_contacts_of_the_whole_model(integrator):
    drone = DroneConfig(integrator=integrator)
    world = dense_world(900, (60.0, 60.0, 20.0), 4)  # 600 id/ood spheres
    rng = np.random.default_rng(11)
    contacts = rebuilds = 0
    for _ in range(24):
        start = rng.uniform(5.0, 55.0, 3) * np.array([1.0, 1.0, 1 / 3])
        whole, window = Physics(world, drone), Physics(world, drone, window_m=3.0)
        for physics in (whole, window):
            physics.reset(start)
        for _ in range(150):
            accel = rng.uniform(-2.5, 2.5, 3)
            a, b = whole.step(accel), window.step(accel)
            np.testing.assert_array_equal(a.positions_m, b.positions_m)
            np.testing.assert_array_equal(a.velocities_mps, b.velocities_mps)
            assert (a.contact_substep, a.contact_object) == (b.contact_substep, b.contact_object)
            if a.contact_object >= 0:
                contacts += 1
                break
        assert window.model.ngeom < whole.model.ngeom
        rebuilds += window.rebuilds
    assert contacts >= 5 and rebuilds >= 40  # the comparison had teeth


def test_worlds_of_many_objects_are_flown_in_a_window():
    assert physics_window(dense_world(60, (80.0, 80.0, 24.0), 0)) is None
    assert physics_window(dense_world(1200, (400.0, 400.0, 24.0), 0)) == WINDOW_M


def test_a_window_too_small_for_one_step_is_refused():
    with pytest.raises(ValueError, match="too small"):
        Physics(make_world([]), DroneConfig(), window_m=1.0)


@pytest.mark.parametrize("integrator", ["euler", "rk4"])  # rk4: both the Python loop
def test_the_compiled_substeps_give_the_python_loops_states_and_contacts(integrator):
    """MuJoCo's C mj_step called from the compiled loop, against mujoco.mj_step from Python."""
    from navsim.physics import step_function_address

    assert step_function_address() is not None  # the library the bindings ship is found
    drone = DroneConfig(integrator=integrator)
    world = dense_world(300, (60.0, 60.0, 20.0), 7)
    rng = np.random.default_rng(5)
    contacts = steps = 0
    for _ in range(20):
        start = rng.uniform(5.0, 55.0, 3) * np.array([1.0, 1.0, 1 / 3])
        compiled, python = Physics(world, drone), Physics(world, drone, compiled=False)
        for physics in (compiled, python):
            physics.reset(start)
        for _ in range(150):
            accel = rng.uniform(-2.5, 2.5, 3)
            a, b = compiled.step(accel), python.step(accel)
            steps += 1
            np.testing.assert_array_equal(a.positions_m, b.positions_m)
            np.testing.assert_array_equal(a.velocities_mps, b.velocities_mps)
            assert (a.contact_substep, a.contact_object) == (b.contact_substep, b.contact_object)
            np.testing.assert_array_equal(compiled.data.qpos, python.data.qpos)
            assert compiled.data.ncon == python.data.ncon
            if a.contact_object >= 0:
                contacts += 1
                break
    assert contacts >= 5 and steps >= 500  # the comparison had teeth
