"""The plant's handling of bad input and of divergence: errors that say what and where."""

import math

import numpy as np
import pytest

from sitl import dynamics as d
from sitl.batch import BatchedPlant
from sitl.errors import InvalidInput, SimulationDiverged, SimulationError
from sitl.plant import Plant


@pytest.mark.parametrize(
    ("cmd", "message"),
    [
        ([1.0, 2.0, math.nan, 4.0], r"rotor_cmd_radps\[2\] must be finite and >= 0, got nan"),
        ([1.0, -2.0, 3.0, 4.0], r"rotor_cmd_radps\[1\] must be finite and >= 0, got -2.0"),
        ([1.0, 2.0, 3.0, math.inf], r"rotor_cmd_radps\[3\]"),
        ([1.0, 2.0, 3.0], r"rotor_cmd_radps must have shape \(4,\)"),
    ],
)
def test_bad_rotor_commands_are_refused(iris, cmd, message):
    plant = Plant(iris)
    with pytest.raises(InvalidInput, match=message):
        plant.step(np.array(cmd))
    assert plant.time_s == 0.0 and np.isfinite(plant.x).all()


def test_bad_wind_and_force_are_refused(iris):
    plant = Plant(iris)
    with pytest.raises(InvalidInput, match=r"wind_ned_mps\[0\] must be finite"):
        plant.step(np.zeros(4), wind_ned_mps=np.array([math.nan, 0, 0]))
    with pytest.raises(InvalidInput, match=r"force_ext_ned_n must have shape"):
        plant.step(np.zeros(4), force_ext_ned_n=np.zeros(2))


@pytest.mark.parametrize("dt", [0.0, -0.001, 0.5, math.nan, math.inf, "1ms"])
def test_absurd_time_steps_are_refused(iris, dt):
    with pytest.raises(InvalidInput, match="time step dt_s must be in"):
        Plant(iris, dt_s=dt)


def test_commands_above_the_speed_limit_are_clamped(iris):
    plant = Plant(iris, state=d.hover_state(iris, (0, 0, -10)))
    for _ in range(500):
        plant.step(np.full(4, 1e6))
    assert plant.rotor_speeds_radps == pytest.approx(
        np.full(4, iris.rotor_speed_max_radps), rel=1e-6
    )


def test_divergence_stops_with_the_component_that_blew_up(iris):
    x = d.hover_state(iris, (0, 0, -10))
    x[d.OMEGA] = (0.0, 0.0, 1e300)  # a body rate no float arithmetic survives
    plant = Plant(iris, state=x)
    with pytest.raises(
        SimulationDiverged, match=r"state component '\w+' became (nan|inf|-inf) at t=0.001000 s"
    ):
        plant.step(np.full(4, 800.0))
    assert issubclass(SimulationDiverged, SimulationError)


def test_batched_plant_refuses_bad_rows(iris):
    batch = BatchedPlant(iris, 3)
    cmds = np.full((3, 4), 500.0)
    cmds[2, 1] = -1.0
    with pytest.raises(InvalidInput, match=r"rotor_cmds_radps\[2, 1\] must be finite and >= 0"):
        batch.step(cmds)
    with pytest.raises(InvalidInput, match="number of vehicles"):
        BatchedPlant(iris, 0)


def test_reset_refuses_bad_states(iris):
    plant = Plant(iris)
    with pytest.raises(InvalidInput, match="state must have shape"):
        plant.reset(np.zeros(5))
    with pytest.raises(InvalidInput, match="quaternion must not be zero"):
        plant.reset(np.zeros(d.STATE_SIZE))


def test_step_many_is_the_same_steps_with_the_imu_input_summed(iris):
    one, many = Plant(iris), Plant(iris)
    cmd = np.full(4, iris.hover_rotor_speed_radps * 1.1) + np.array([0.0, 5.0, 0.0, -5.0])
    wind, force = np.array([3.0, -1.0, 0.2]), np.array([0.1, 0.0, 0.0])
    expected = np.zeros(6)
    for _ in range(4):
        one.step(cmd, wind, force)
        expected += np.concatenate([one.specific_force_frd_mps2, one.state.omega_frd_radps])
    sums = np.zeros(6)
    many.step_many(4, cmd, wind, force, sums)
    assert np.array_equal(many.x, one.x)
    assert many.time_s == one.time_s
    assert np.allclose(sums, expected, rtol=1e-12, atol=1e-12)
    with pytest.raises(InvalidInput, match="rotor_cmd_radps"):
        many.step_many(4, np.full(4, np.nan), wind, force, sums)
