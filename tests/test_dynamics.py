"""The plant's physics shown right: each test is a law of mechanics or a property of the model."""

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from flightstack.airframe import STANDARD_GRAVITY_MPS2 as G
from flightstack.airframe import load_airframe, parse_airframe
from flightstack.frames import quat_from_euler, quat_to_dcm
from sitl import dynamics as d
from sitl.batch import BatchedPlant
from sitl.plant import Plant

ZERO = np.zeros(3)


def deriv(airframe_or_params, x, cmd, wind=ZERO, force=ZERO):
    p = (
        airframe_or_params
        if isinstance(airframe_or_params, np.ndarray)
        else d.pack_params(airframe_or_params)
    )
    dx = np.zeros(d.STATE_SIZE)
    d.derivative(x, np.asarray(cmd, float), wind, force, p, dx)
    return dx


def frictionless(table):
    """A variant with no drag of any kind and massless rotors."""
    table["aerodynamics"] = {k: [0.0, 0.0, 0.0] for k in table["aerodynamics"]}
    table["rotors"]["inertia_kgm2"] = 0.0
    return parse_airframe(table, "frictionless")


@pytest.mark.parametrize("name", ["iris", "x500"])
def test_hover_thrust_equals_weight(name):
    frame = load_airframe(name)
    x = d.hover_state(frame, (0, 0, -20))
    thrust = frame.thrust_coefficient * x[d.ROTORS] ** 2
    assert thrust.sum() == pytest.approx(frame.mass_kg * G, rel=1e-12)
    assert np.abs(deriv(frame, x, x[d.ROTORS])[d.VEL]).max() < 1e-12


def test_free_fall_with_motors_off_gives_g(iris_table):
    frame = frictionless(iris_table)
    plant = Plant(
        frame, dt_s=0.001, state=d.hover_state(frame, (0, 0, -100)) * ([1] * 13 + [0] * 4)
    )
    assert deriv(frame, plant.x, np.zeros(4))[5] == pytest.approx(G, rel=1e-12)
    for _ in range(1000):
        plant.step(np.zeros(4))
    assert plant.state.vel_ned_mps == pytest.approx([0, 0, G * 1.0], abs=1e-9)
    assert plant.state.pos_ned_m[2] == pytest.approx(-100 + 0.5 * G, abs=1e-9)
    # And the accelerometer of a falling body reads nothing.
    assert np.abs(plant.specific_force_frd_mps2).max() < 1e-9


def test_pure_yaw_torque_spins_about_z_only(iris):
    w = iris.hover_rotor_speed_radps
    # Counter-clockwise rotors (1, 2) faster, clockwise (3, 4) slower: yaw right, thrust kept.
    cmd = np.array([w * 1.05, w * 1.05, 0.0, 0.0])
    cmd[2:] = math.sqrt(2 * w**2 - cmd[0] ** 2)
    plant = Plant(iris, state=np.r_[0, 0, -20, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, cmd])
    for _ in range(2000):
        plant.step(cmd)
    omega = plant.state.omega_frd_radps
    assert omega[2] > 0.1
    assert np.abs(omega[:2]).max() < 1e-12
    assert np.abs(plant.state.pos_ned_m - [0, 0, -20]).max() < 1e-9


def test_torque_free_rotation_conserves_momentum_and_energy(iris_table):
    iris_table["inertia_kgm2"] = [0.02, 0.03, 0.045]  # three distinct axes: a tumbling body
    frame = frictionless(iris_table)
    plant = Plant(frame, dt_s=0.001, gravity_mps2=0.0)
    x = np.zeros(d.STATE_SIZE)
    x[d.POS] = (0, 0, -50)
    x[d.QUAT] = quat_from_euler(0.3, -0.2, 1.0)
    x[d.OMEGA] = (1.0, 0.5, 2.0)
    plant.reset(x)
    inertia = np.array(frame.inertia_kgm2)

    def momentum_and_energy():
        s = plant.state
        body = inertia * s.omega_frd_radps
        return quat_to_dcm(s.q_frd_to_ned) @ body, 0.5 * s.omega_frd_radps @ body

    h0, e0 = momentum_and_energy()
    for _ in range(10_000):
        plant.step(np.zeros(4))
    h1, e1 = momentum_and_energy()
    assert np.linalg.norm(h1 - h0) / np.linalg.norm(h0) < 1e-9
    assert abs(e1 - e0) / e0 < 1e-9
    assert abs(np.linalg.norm(plant.state.q_frd_to_ned) - 1) < 1e-14


def test_quaternion_norm_stays_one(iris):
    rng = np.random.default_rng(3)
    plant = Plant(iris, state=d.hover_state(iris, (0, 0, -500)))
    for _ in range(50):
        cmd = rng.uniform(0.7, 1.3, 4) * iris.hover_rotor_speed_radps
        for _ in range(100):
            plant.step(cmd)
            assert abs(np.linalg.norm(plant.state.q_frd_to_ned) - 1.0) < 1e-14


def test_tilting_right_accelerates_right(iris):
    """The sign test for the corrected 3.21: roll right (right side down) pushes east."""
    for yaw, direction in ((0.0, [0, 1, 0]), (math.pi / 2, [-1, 0, 0])):
        x = d.hover_state(iris, (0, 0, -20))
        x[d.QUAT] = quat_from_euler(math.radians(10), 0.0, yaw)
        acc = deriv(iris, x, x[d.ROTORS])[d.VEL]
        assert acc[:2] @ np.array(direction[:2]) > 1.0
        assert (
            np.linalg.norm(acc[:2] - np.dot(acc[:2], direction[:2]) * np.array(direction[:2]))
            < 1e-9
        )
    # Pitch nose-down moves forward (north at zero yaw).
    x = d.hover_state(iris, (0, 0, -20))
    x[d.QUAT] = quat_from_euler(0.0, math.radians(-10), 0.0)
    assert deriv(iris, x, x[d.ROTORS])[3] > 1.0


def test_rotor_torques_have_px4_signs(iris):
    w = iris.hover_rotor_speed_radps
    x = d.hover_state(iris, (0, 0, -20))

    def angular_acc(cmd):
        x[d.ROTORS] = cmd
        return deriv(iris, x, cmd)[d.OMEGA]

    # Left motors (2 rear-left, 3 front-left) faster: roll right (positive about x).
    assert angular_acc(np.array([w, 1.1 * w, 1.1 * w, w]))[0] > 0
    # Front motors (1, 3) faster: pitch nose up (positive about y).
    assert angular_acc(np.array([1.1 * w, w, 1.1 * w, w]))[1] > 0


def test_gyroscopic_moment_of_the_rotors(iris):
    w = iris.hover_rotor_speed_radps
    x = d.hover_state(iris, (0, 0, -20))
    cmd = np.array([w, w, 0.9 * w, 0.9 * w])  # net counter-clockwise rotor momentum
    x[d.ROTORS] = cmd
    x[d.OMEGA] = (1.0, 0.0, 0.0)
    spin = np.sum(cmd[:2]) - np.sum(cmd[2:])
    expected = iris.rotor_inertia_kgm2 * spin * 1.0 * -1.0  # -(ω × h_r)_y, h_r = -J_r Σ s ω e_z
    alpha_y = deriv(iris, x, cmd)[11]
    alpha_y_massless = deriv(d.pack_params(iris) * _rotor_inertia_mask(), x, cmd)[11]
    assert (alpha_y - alpha_y_massless) * iris.inertia_kgm2[1] == pytest.approx(expected, rel=1e-9)


def _rotor_inertia_mask():
    mask = np.ones(d.PARAM_SIZE)
    mask[d.P_JR] = 0.0
    return mask


def test_motor_time_constants_and_saturation(iris):
    plant = Plant(iris, dt_s=0.0005, state=d.hover_state(iris, (0, 0, -50)) * ([1] * 13 + [0] * 4))
    target = 600.0
    for _ in range(int(iris.motor_time_constant_up_s / plant.dt_s)):
        plant.step(np.full(4, target))
    assert plant.rotor_speeds_radps / target == pytest.approx(1 - math.exp(-1), abs=1e-4)
    for _ in range(200):
        plant.step(np.full(4, 5000.0))  # above the limit: the motor saturates
    assert plant.rotor_speeds_radps.max() <= iris.rotor_speed_max_radps
    start = plant.rotor_speeds_radps[0]
    for _ in range(int(iris.motor_time_constant_down_s / plant.dt_s)):
        plant.step(np.zeros(4))
    assert plant.rotor_speeds_radps[0] / start == pytest.approx(math.exp(-1), abs=1e-4)


def test_ground_effect_raises_thrust_near_ground_and_vanishes_above(iris):
    radius = iris.rotor_radius_m
    assert d.ground_effect_factor(1.0 * radius, radius) == pytest.approx(
        (1 - 1 / 576) / (1 - 1 / 16)
    )
    heights = np.linspace(0.5, 6.0, 50) * radius
    gains = [d.ground_effect_factor(h, radius) for h in heights]
    assert all(a > b for a, b in itertools.pairwise(gains))  # stronger nearer the ground
    assert d.ground_effect_factor(6.0 * radius, radius) == 1.0
    assert d.ground_effect_factor(3.0, radius) == 1.0
    # At hover speed just above the ground the vehicle climbs; 2 m up it holds.
    low = d.hover_state(iris, (0, 0, -0.05))
    high = d.hover_state(iris, (0, 0, -2.0))
    assert deriv(iris, low, low[d.ROTORS])[5] < -0.3
    assert deriv(iris, high, high[d.ROTORS])[5] == pytest.approx(0.0, abs=1e-12)


def test_rests_on_ground_without_sinking_or_bouncing_then_takes_off(iris):
    plant = Plant(iris)
    idle = np.full(4, 0.5 * iris.hover_rotor_speed_radps)
    for _ in range(3000):
        plant.step(idle)
        assert plant.state.pos_ned_m[2] == 0.0
    assert np.abs(plant.state.vel_ned_mps).max() == 0.0
    assert plant.specific_force_frd_mps2 == pytest.approx([0, 0, -G])
    for _ in range(2000):
        plant.step(np.full(4, 1.2 * iris.hover_rotor_speed_radps))
    assert plant.state.pos_ned_m[2] < -1.0


def test_drop_onto_ground_does_not_bounce(iris):
    plant = Plant(iris, state=d.hover_state(iris, (0, 0, -2.0)) * ([1] * 13 + [0] * 4))
    for _ in range(3000):
        plant.step(np.zeros(4))
        assert plant.state.pos_ned_m[2] <= 0.0
    assert plant.state.pos_ned_m[2] == 0.0
    assert np.abs(plant.state.vel_ned_mps).max() == 0.0
    assert plant.state.q_frd_to_ned == pytest.approx([1, 0, 0, 0])


def test_wind_acts_through_airspeed(iris):
    still = d.hover_state(iris, (0, 0, -20))
    wind = np.array([0.0, 5.0, 0.0])  # air moving east
    acc = deriv(iris, still, still[d.ROTORS], wind)[d.VEL]
    assert acc[1] > 0.5 and abs(acc[0]) < 1e-12
    moving = still.copy()
    moving[d.VEL] = wind  # drifting with the air: no drag at all
    assert np.abs(deriv(iris, moving, moving[d.ROTORS], wind)[d.VEL]).max() < 1e-12
    expected = -(0.26 * 5 + 0.03 * 25) / iris.mass_kg  # linear + quadratic drag of the file
    assert deriv(iris, moving, moving[d.ROTORS])[4] == pytest.approx(expected)


def scripted_commands(iris, seconds=10.0, hold_s=0.05, seed=7):
    rng = np.random.default_rng(seed)
    n = round(seconds / hold_s)
    return rng.uniform(0.9, 1.1, (n, 4)) * iris.hover_rotor_speed_radps


def test_fixed_step_integrator_agrees_with_solve_ivp(iris):
    commands = scripted_commands(iris)
    hold_s, dt = 0.05, 0.001
    x0 = d.hover_state(iris, (0, 0, -200))
    x0[d.OMEGA] = (0.1, -0.05, 0.2)
    plant = Plant(iris, dt_s=dt, state=x0)
    p = plant.params
    reference = x0.copy()
    for cmd in commands:
        for _ in range(round(hold_s / dt)):
            plant.step(cmd)

        def f(t, x, cmd=cmd):
            dx = np.zeros(d.STATE_SIZE)
            d.derivative(x, cmd, ZERO, ZERO, p, dx)
            return dx

        reference = solve_ivp(f, (0, hold_s), reference, method="DOP853", rtol=1e-11, atol=1e-11).y[
            :, -1
        ]
    x = plant.x
    assert np.linalg.norm(reference[d.POS]) > 1.0  # the inputs did move it
    assert np.abs(x[d.POS] - reference[d.POS]).max() < 1e-6
    assert np.abs(x[d.VEL] - reference[d.VEL]).max() < 1e-6
    assert np.abs(x[d.QUAT] - reference[d.QUAT] / np.linalg.norm(reference[d.QUAT])).max() < 1e-8
    assert np.abs(x[d.ROTORS] / reference[d.ROTORS] - 1).max() < 1e-8


def test_batched_and_single_vehicle_steppers_agree_exactly(iris):
    rng = np.random.default_rng(11)
    n = 8
    starts = np.tile(d.hover_state(iris, (0, 0, -30)), (n, 1))
    starts[:, d.POS] += rng.normal(0, 1, (n, 3))
    starts[:, d.OMEGA] = rng.normal(0, 0.3, (n, 3))
    commands = rng.uniform(0.85, 1.15, (200, n, 4)) * iris.hover_rotor_speed_radps
    winds = rng.normal(0, 3, (200, n, 3))
    batch = BatchedPlant(iris, n, states=starts)
    for k in range(200):
        batch.step(commands[k], winds[k])
    for i in range(n):
        single = Plant(iris, state=starts[i])
        for k in range(200):
            single.step(commands[k, i], winds[k, i])
        assert np.array_equal(single.x, batch.states[i])


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4),
    st.tuples(*[st.floats(-15.0, 15.0)] * 3),
)
def test_any_valid_command_keeps_the_state_finite_and_unit(iris, throttle, wind):
    """Whatever rotor speeds (0 to the limit) and wind: finite state, unit quaternion."""
    plant = Plant(iris, state=d.hover_state(iris, (0, 0, -30)))
    cmd = np.array(throttle) * iris.rotor_speed_max_radps
    for _ in range(500):
        plant.step(cmd, np.array(wind))
    assert np.isfinite(plant.x).all()
    assert abs(np.linalg.norm(plant.state.q_frd_to_ned) - 1) < 1e-12
    assert plant.state.pos_ned_m[2] <= 0.0
