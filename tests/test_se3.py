"""The geometric SE(3) controller (Lee, Leok, McClamroch 2010): errors, signs, feed-forward,
gains, robustness and flight."""

import dataclasses
import math

import flying
import numpy as np
import pytest

from flightstack.controllers import AttitudeTarget
from flightstack.controllers.se3 import (
    Se3Attitude,
    Se3Gains,
    Se3Position,
    attitude_errors,
    se3_controller,
    vee,
)
from flightstack.frames import quat_from_euler, quat_to_dcm, quat_to_euler
from flightstack.reference import Helix, Hover, Setpoint
from flightstack.state import VehicleState
from sitl import dynamics
from sitl.closed_loop import run_closed_loop
from sitl.plant import Plant

DT_S = 0.004


def state(pos=(0.0, 0.0, -5.0), vel=(0.0, 0.0, 0.0), q=(1.0, 0.0, 0.0, 0.0), omega=(0, 0, 0)):
    return VehicleState(
        np.array(pos, float), np.array(vel, float), np.array(q, float), np.array(omega, float)
    )


def hover_at(pos=(0.0, 0.0, -5.0)):
    return Setpoint(np.array(pos, float))


# --- errors and signs -------------------------------------------------------------------


def test_attitude_errors_vanish_at_the_target():
    r = quat_to_dcm(quat_from_euler(0.3, -0.2, 1.1))
    omega = np.array([0.1, -0.2, 0.3])
    e_r, e_w = attitude_errors(r, r, omega, omega)
    np.testing.assert_allclose(e_r, 0.0, atol=1e-15)
    np.testing.assert_allclose(e_w, 0.0, atol=1e-15)


def test_attitude_error_sign_is_current_relative_to_desired():
    # R = R_d exp(θ x̂): rolled right of the target by θ → e_R ≈ (θ, 0, 0) and M_x < 0.
    theta = 0.1
    r_d = quat_to_dcm(quat_from_euler(0.0, 0.0, 0.7))
    r = r_d @ quat_to_dcm(quat_from_euler(theta, 0.0, 0.0))
    e_r, _ = attitude_errors(r, r_d, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(e_r, [math.sin(theta), 0, 0], atol=1e-12)
    assert vee(np.array([[0, -3, 2], [3, 0, -1], [-2, 1, 0.0]])).tolist() == [1, 2, 3]


def test_moment_signs(iris):
    att = Se3Attitude(iris)
    level = AttitudeTarget(np.array([1.0, 0, 0, 0]), iris.weight_n)
    at_target = att.update(state(), level, DT_S)
    np.testing.assert_allclose(at_target.torque_frd_nm, 0.0, atol=1e-15)
    assert at_target.thrust_n == iris.weight_n
    rolled_right = state(q=quat_from_euler(0.1, 0.0, 0.0))
    assert att.update(rolled_right, level, DT_S).torque_frd_nm[0] < 0
    nose_up = state(q=quat_from_euler(0.0, 0.1, 0.0))
    assert att.update(nose_up, level, DT_S).torque_frd_nm[1] < 0
    yawed_right = state(q=quat_from_euler(0.0, 0.0, 0.1))
    assert att.update(yawed_right, level, DT_S).torque_frd_nm[2] < 0
    spinning = state(omega=(0.5, -0.5, 0.5))
    assert (np.sign(att.update(spinning, level, DT_S).torque_frd_nm) == [-1, 1, -1]).all()


def test_position_loop_signs(iris):
    loop = Se3Position(iris)
    target = loop.update(state(), hover_at(), DT_S)
    assert target.thrust_n == pytest.approx(iris.weight_n)
    np.testing.assert_allclose(target.q_frd_to_ned, [1, 0, 0, 0], atol=1e-12)
    assert loop.update(state(pos=(0, 0, -4.0)), hover_at(), DT_S).thrust_n > iris.weight_n
    roll, pitch, _ = quat_to_euler(
        loop.update(state(pos=(-1, 0, -5)), hover_at(), DT_S).q_frd_to_ned
    )
    assert pitch < -0.05 and abs(roll) < 1e-9  # target north: nose down
    roll, pitch, _ = quat_to_euler(
        loop.update(state(pos=(0, -1, -5)), hover_at(), DT_S).q_frd_to_ned
    )
    assert roll > 0.05 and abs(pitch) < 1e-9  # target east: right side down
    heading = loop.update(state(), Setpoint(np.array([0, 0, -5.0]), yaw_rad=0.8), DT_S)
    assert quat_to_euler(heading.q_frd_to_ned)[2] == pytest.approx(0.8)


def test_thrust_is_the_force_along_the_current_thrust_axis(iris):
    tilted = state(q=quat_from_euler(0.3, 0.0, 0.0))
    target = Se3Position(iris).update(tilted, hover_at(), DT_S)
    assert target.thrust_n == pytest.approx(iris.weight_n * math.cos(0.3))


@pytest.mark.parametrize("yaw_rate_radps", [0.0, 0.7])
def test_body_rate_feed_forward_is_the_rate_of_the_desired_attitude(iris, yaw_rate_radps):
    """Ω_d from the jerk equals vee(R_dᵀ Ṙ_d) of the desired attitude along the reference."""
    loop = Se3Position(iris)
    helix = Helix((0.0, 0.0, -5.0), radius_m=2.0, period_s=6.0)

    def desired(t):
        sp = dataclasses.replace(
            helix(t), yaw_rad=0.4 + yaw_rate_radps * t, yaw_rate_radps=yaw_rate_radps
        )
        on_track = state(pos=sp.pos_ned_m, vel=sp.vel_ned_mps)
        return loop.update(on_track, sp, DT_S)

    h = 1e-5
    for t in (0.5, 1.7, 3.2):
        r0 = quat_to_dcm(desired(t - h).q_frd_to_ned)
        r1 = quat_to_dcm(desired(t + h).q_frd_to_ned)
        skew = quat_to_dcm(desired(t).q_frd_to_ned).T @ (r1 - r0) / (2 * h)  # R_dᵀ Ṙ_d
        numeric = vee((skew - skew.T) / 2)
        np.testing.assert_allclose(desired(t).body_rate_frd_radps, numeric, atol=2e-4)
        assert np.linalg.norm(numeric) > 0.05  # the check is not vacuous


def test_yaw_rate_feed_forward(iris):
    sp = Setpoint(np.array([0, 0, -5.0]), yaw_rad=0.2, yaw_rate_radps=0.4)
    target = Se3Position(iris).update(state(), sp, DT_S)
    np.testing.assert_allclose(target.body_rate_frd_radps, [0, 0, 0.4], atol=1e-12)


def test_gains_scale_with_mass_and_inertia(iris):
    heavy = dataclasses.replace(
        iris, mass_kg=2 * iris.mass_kg, inertia_kgm2=tuple(2 * j for j in iris.inertia_kgm2)
    )
    sp, low = hover_at(), state(pos=(0.2, -0.1, -4.5))
    t1, t2 = Se3Position(iris).update(low, sp, DT_S), Se3Position(heavy).update(low, sp, DT_S)
    assert t2.thrust_n == pytest.approx(2 * t1.thrust_n)
    np.testing.assert_allclose(t2.q_frd_to_ned, t1.q_frd_to_ned)
    tilted = state(q=quat_from_euler(0.1, -0.05, 0.2), omega=(0.2, 0.1, -0.1))
    m1 = Se3Attitude(iris).update(tilted, t1, DT_S).torque_frd_nm
    m2 = Se3Attitude(heavy).update(tilted, t1, DT_S).torque_frd_nm
    np.testing.assert_allclose(m2, 2 * m1)


@pytest.mark.parametrize(
    ("field", "value"),
    [("kx", (1.0, -1.0, 1.0)), ("kv", (1.0, 1.0)), ("kr", (math.nan, 1.0, 1.0)),
     ("kw", (0.0, 1.0, 1.0)), ("ki", (-0.1, 0.0, 0.0)), ("integral_limit_mps2", math.inf),
     ("max_tilt_rad", 2.0), ("kx", (1.0, True, 1.0)), ("min_thrust_fraction", 0.7),
     ("min_thrust_fraction", -0.1)],
)  # fmt: skip
def test_invalid_gains_are_refused_naming_the_parameter(field, value):
    with pytest.raises(ValueError, match=field):
        Se3Gains(**{field: value})


def test_position_integral_is_bounded(iris):
    loop = Se3Position(iris, Se3Gains(ki=(2.0, 2.0, 2.0), integral_limit_mps2=1.5))
    for _ in range(2000):
        loop.update(state(pos=(5.0, -5.0, 0.0)), hover_at(), DT_S)
    np.testing.assert_allclose(np.abs(loop.diagnostics["se3_pos_integral_mps2"]), 1.5)


def test_non_finite_inputs_hold_the_output_and_spare_the_state(iris):
    gains = Se3Gains(ki=(1.0, 1.0, 1.0))
    clean, dirty = Se3Position(iris, gains), Se3Position(iris, gains)
    clean_att, dirty_att = Se3Attitude(iris), Se3Attitude(iris)
    est = state(pos=(0.3, -0.2, -4.6), vel=(0.1, 0.2, -0.1), omega=(0.1, 0, -0.1))
    sp = hover_at()
    bad_sp = Setpoint(np.array([0, 0, -5.0]), jerk_ned_mps3=np.array([0, math.nan, 0]))
    bad_att = state(q=(math.nan, 0, 0, 0))
    for k in range(30):
        t_clean, t_dirty = clean.update(est, sp, DT_S), dirty.update(est, sp, DT_S)
        w_clean, w_dirty = (
            clean_att.update(est, t_clean, DT_S),
            dirty_att.update(est, t_dirty, DT_S),
        )
        if k % 3 == 0:
            for bad in (dirty.update(state(pos=(math.inf, 0, 0)), sp, DT_S),
                        dirty.update(est, bad_sp, DT_S), dirty.update(est, sp, 0.0)):  # fmt: skip
                assert np.isfinite(bad.q_frd_to_ned).all() and math.isfinite(bad.thrust_n)
            nan_target = AttitudeTarget(np.full(4, math.nan), 1.0)
            for bad in (dirty_att.update(bad_att, t_dirty, DT_S),
                        dirty_att.update(est, nan_target, DT_S)):  # fmt: skip
                assert np.isfinite(bad.torque_frd_nm).all() and math.isfinite(bad.thrust_n)
    np.testing.assert_array_equal(t_clean.q_frd_to_ned, t_dirty.q_frd_to_ned)
    np.testing.assert_array_equal(w_clean.torque_frd_nm, w_dirty.torque_frd_nm)
    np.testing.assert_array_equal(
        clean.diagnostics["se3_pos_integral_mps2"], dirty.diagnostics["se3_pos_integral_mps2"]
    )


# --- closed loop with the plant -----------------------------------------------------------

HELIX = flying.HELIX
EVAL_AFTER_S = 7.0


def fly(airframe, reference, duration_s, wind_mps=0.0, seed=3, gains=None):
    controller = se3_controller(airframe, gains)
    return flying.fly(controller, airframe, reference, duration_s, wind_mps, seed)


@pytest.fixture(scope="module")
def helix_calm(iris):
    return fly(iris, HELIX, 22.0)


@pytest.fixture(scope="module")
def helix_windy(iris):
    return fly(iris, HELIX, 22.0, wind_mps=5.0)


def test_hover_hold(iris):
    calm = fly(iris, Hover((0.0, 0.0, -5.0)), 3.0)
    assert calm.position_error_m.max() < 1e-3
    windy = fly(iris, Hover((0.0, 0.0, -5.0)), 8.0, wind_mps=5.0)
    assert windy.position_rmse_m(after_s=3.0) < 0.15
    assert np.isfinite(windy.rotor_cmd_radps).all()


def test_helix_tracking_calm(helix_calm):
    assert helix_calm.position_rmse_m(after_s=EVAL_AFTER_S) < 0.03  # ~0.7 cm measured
    assert helix_calm.position_error_m[helix_calm.window(EVAL_AFTER_S)].max() < 0.05


def test_helix_tracking_in_wind_and_turbulence(helix_windy):
    assert helix_windy.position_rmse_m(after_s=EVAL_AFTER_S) < 0.1  # ~4 cm measured
    assert helix_windy.position_error_m[helix_windy.window(EVAL_AFTER_S)].max() < 0.2


def test_recovers_from_a_near_inverted_attitude(iris):
    x = np.zeros(dynamics.STATE_SIZE)
    x[dynamics.POS] = (0.0, 0.0, -30.0)
    x[dynamics.QUAT] = quat_from_euler(2.3, 0.3, 0.5)  # 132° of roll
    x[dynamics.ROTORS] = iris.hover_rotor_speed_radps
    plant = Plant(iris, 0.001, x)
    log = run_closed_loop(plant, se3_controller(iris), Hover((0.0, 0.0, -30.0)), 6.0)
    assert -log.pos_ned_m[:, 2].max() > 20.0  # never near the ground
    assert log.position_error_m[-1] < 0.1


def test_deterministic(iris):
    first = fly(iris, HELIX, 3.0, wind_mps=5.0, seed=7)
    second = fly(iris, HELIX, 3.0, wind_mps=5.0, seed=7)
    np.testing.assert_array_equal(first.state, second.state)
    np.testing.assert_array_equal(first.rotor_cmd_radps, second.rotor_cmd_radps)
