"""The plant simulator: RK4, sub-steps, actuator lag, disturbance, validation, atomicity."""
import math

import numpy as np
import pytest

from controller.params import ParameterError
from controller.vehicle.plant import Plant


def _run(plant, t_end, dt, commands=(0.05, -0.05, 0, 0.02, 0.02, 1000.0)):
    plant.set_commands(commands)
    for _ in range(int(round(t_end / dt))):
        plant.step(dt)
    return np.array(plant.x)


def test_rk4_is_fourth_order():
    """Halving the step cuts the error ~16x (reference: 64 sub-steps)."""
    start = {"nu0[1]": 1.5, "nu0[6]": 0.05, "eta0[4]": 0.2, "actuator_lag": 0.0}
    ref = _run(Plant(start | {"substeps": 64}), 10.0, 0.2)
    e1 = np.linalg.norm(_run(Plant(start), 10.0, 0.2) - ref)
    e2 = np.linalg.norm(_run(Plant(start | {"substeps": 2}), 10.0, 0.2) - ref)
    assert 10.0 < e1 / e2 < 22.0


def test_substeps_equal_smaller_communication_steps():
    a = _run(Plant({"nu0[1]": 1.0, "substeps": 4}), 5.0, 0.04)
    b = _run(Plant({"nu0[1]": 1.0}), 5.0, 0.01)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_actuator_lag_is_first_order():
    """With T = 0.5 s the applied rudder reaches 1 - e^-1 of a step command after T."""
    plant = Plant({"actuator_lag": 0.5, "nu0[1]": 1.0})
    plant.set_commands([0.2, 0, 0, 0, 0, 0])
    for _ in range(50):
        plant.step(0.01)
    assert plant.act[0] == pytest.approx(0.2 * (1 - math.exp(-1.0)), rel=1e-9)
    # No lag: applied at once, and saturated at 20 deg.
    plant = Plant({"actuator_lag": 0.0})
    plant.set_commands([1.0, 0, 0, 0, 0, 3000.0])
    plant.step(0.01)
    assert plant.act[0] == pytest.approx(math.radians(20.0))
    assert plant.act[5] == 1500.0


def test_external_wrench_adds_to_actuators():
    """tau_ext alone accelerates the vehicle as M^-1 tau at rest."""
    plant = Plant({"actuator_lag": 0.0})
    plant.set_tau_ext([1000.0, 0, 0, 0, 0, 0])
    expected = plant.model.Minv @ np.array([1000.0, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(plant.nu_dot, expected, rtol=1e-12)
    plant.step(0.01)
    assert plant.x[0] == pytest.approx(expected[0] * 0.01, rel=1e-3)


def test_disturbance_is_seeded_and_zero_by_default():
    def trace(seed, level):
        plant = Plant({"disturbance_level": level, "disturbance_seed": seed, "nu0[1]": 1.0})
        out = []
        for _ in range(300):
            plant.step(0.05)
            out.append(list(plant.tau_dist))
        return np.array(out)

    assert np.all(trace(1, 0.0) == 0.0)
    a, b, c = trace(3, 1.0), trace(3, 1.0), trace(4, 1.0)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    # Band-limited: successive samples correlate (T_c = 10 s >> 0.05 s), std ~ level * unit.
    assert np.corrcoef(a[:-1, 0], a[1:, 0])[0, 1] > 0.95
    long = trace(9, 2.0)
    assert 50.0 < np.std(long[:, 1]) < 1500.0


def test_current_makes_the_vehicle_drift():
    """At rest in a 0.5 m/s current the water carries the vehicle along: its speed
    relative to the water decays and it is displaced along the current."""
    beta = math.radians(30.0)
    plant = Plant({"current_speed": 0.5, "current_direction": beta, "actuator_lag": 0.0})
    cur = np.array(plant.current_ned())

    def relative_speed(p):
        from controller.vehicle.kinematics import rotation_zyx
        R = rotation_zyx(*p.x[9:12])
        return np.linalg.norm(R @ np.array(p.x[0:3]) - cur)

    assert relative_speed(plant) == pytest.approx(0.5)
    for _ in range(6000):
        plant.step(0.02)
    assert relative_speed(plant) < 0.25
    displacement = np.array(plant.x[6:8])
    assert displacement @ cur[:2] / 0.5 > 0.5 * 0.5 * 120.0


@pytest.mark.parametrize("name,value,match", [
    ("actuator_lag", -1.0, "actuator_lag must be"),
    ("substeps", 0, "substeps must be"),
    ("substeps", 2.5, "substeps must be an integer"),
    ("added_mass_scale", 0.0, "added_mass_scale must be"),
    ("current_speed", math.nan, "current_speed must be"),
    ("disturbance_time_constant", 0.0, "disturbance_time_constant"),
    ("eta0[5]", math.pi / 2, "eta0\\[5\\]"),
    ("no_such", 1.0, "unknown parameter"),
])
def test_invalid_parameters_are_named(name, value, match):
    plant = Plant()
    before = plant.get_state()
    with pytest.raises(ParameterError, match=match) as info:
        plant.set_parameter(name, value)
    assert info.value.name == name
    assert plant.get_state() == before


def test_step_that_fails_leaves_state_unchanged():
    """Pitching through 90 deg mid-step raises and commits nothing."""
    plant = Plant({"eta0[5]": math.radians(89.9999), "nu0[5]": 0.5, "actuator_lag": 0.0,
                   "disturbance_level": 1.0})
    before = plant.get_state()
    with pytest.raises(ValueError, match="singular"):
        plant.step(0.1)
    assert plant.get_state() == before


def test_nan_input_is_refused():
    plant = Plant()
    with pytest.raises(ParameterError, match="commands\\[6\\]"):
        plant.set_commands([0, 0, 0, 0, 0, math.inf])
    with pytest.raises(ParameterError, match="tau_ext\\[2\\]"):
        plant.set_input("tau_ext", 1, math.nan)
    assert plant.commands == [0.0] * 6 and plant.tau_ext == [0.0] * 6


def test_state_round_trip_reproduces_trajectory():
    plant = Plant({"disturbance_level": 1.0, "disturbance_seed": 5, "nu0[1]": 1.0})
    plant.set_commands([0.1, 0.05, 0, 0, 0, 900])
    for _ in range(20):
        plant.step(0.05)
    saved = plant.get_state()
    first = [(plant.step(0.05), list(plant.x))[1] for _ in range(40)]
    plant.set_state(saved)
    again = [(plant.step(0.05), list(plant.x))[1] for _ in range(40)]
    assert first == again
