"""The PX4-style PID cascade: parameters, signs per loop, anti-windup, tilt priority, flight."""

import dataclasses
import math

import flying
import numpy as np
import pytest

from flightstack.allocation import Allocator
from flightstack.controllers import AttitudeTarget
from flightstack.controllers.pid import (
    PID_PARAMETERS,
    PidAttitude,
    PidGains,
    PidPosition,
    attitude_rate_setpoint,
    pid_controller,
)
from flightstack.frames import quat_from_axis_angle, quat_from_euler, quat_multiply, quat_to_euler
from flightstack.reference import Hover, Setpoint
from flightstack.state import VehicleState
from sitl import dynamics
from sitl.closed_loop import run_closed_loop
from sitl.plant import Plant

DT_S = 0.004
PX4_DEFAULTS = {
    "MPC_XY_P": 0.95, "MPC_Z_P": 1.0,
    "MPC_XY_VEL_P_ACC": 1.8, "MPC_XY_VEL_I_ACC": 0.4, "MPC_XY_VEL_D_ACC": 0.2,
    "MPC_Z_VEL_P_ACC": 4.0, "MPC_Z_VEL_I_ACC": 2.0, "MPC_Z_VEL_D_ACC": 0.0,
    "MPC_TILTMAX_AIR": 45.0, "MPC_THR_MIN": 0.12, "MPC_THR_MAX": 1.0,
    "MC_ROLL_P": 4.0, "MC_PITCH_P": 4.0, "MC_YAW_P": 2.8, "MC_YAW_WEIGHT": 0.4,
    "MC_ROLLRATE_MAX": 220.0, "MC_PITCHRATE_MAX": 220.0, "MC_YAWRATE_MAX": 200.0,
    "MC_ROLLRATE_P": 0.15, "MC_ROLLRATE_I": 0.2, "MC_ROLLRATE_D": 0.003, "MC_RR_INT_LIM": 0.3,
    "MC_PITCHRATE_P": 0.15, "MC_PITCHRATE_I": 0.2, "MC_PITCHRATE_D": 0.003,
    "MC_PR_INT_LIM": 0.3,
    "MC_YAWRATE_P": 0.2, "MC_YAWRATE_I": 0.1, "MC_YAWRATE_D": 0.0, "MC_YR_INT_LIM": 0.3,
}  # fmt: skip


def level(pos=(0.0, 0.0, -5.0), vel=(0.0, 0.0, 0.0), q=None, omega=(0.0, 0.0, 0.0)):
    return VehicleState(
        np.array(pos, float),
        np.array(vel, float),
        np.array([1.0, 0.0, 0.0, 0.0]) if q is None else np.asarray(q, float),
        np.array(omega, float),
    )


def hover_at(pos=(0.0, 0.0, -5.0)):
    return Setpoint(np.array(pos, float))


# --- parameters -------------------------------------------------------------------------


def test_parameters_have_px4_names_and_defaults():
    gains = PidGains()
    names = {f.name for f in dataclasses.fields(gains)}
    assert names - {"mpc_thr_hover"} == set(PID_PARAMETERS)
    for px4_name, default in PX4_DEFAULTS.items():
        assert getattr(gains, px4_name.lower()) == default, px4_name
    assert gains.mpc_thr_hover is None  # taken from the airframe


@pytest.mark.parametrize(
    ("field", "value"),
    [("mpc_xy_p", -0.1), ("mc_yaw_weight", 1.5), ("mc_rollrate_p", math.nan),
     ("mpc_tiltmax_air", 95.0), ("mc_rr_int_lim", math.inf), ("mpc_z_vel_p_acc", "4")],
)  # fmt: skip
def test_invalid_gains_are_refused_naming_the_parameter(field, value):
    with pytest.raises(ValueError, match=field.upper()):
        PidGains(**{field: value})


def test_inconsistent_thrust_limits_are_refused(iris):
    with pytest.raises(ValueError, match="MPC_THR_MAX"):
        PidGains(mpc_thr_min=0.3, mpc_thr_max=0.2)
    with pytest.raises(ValueError, match="MPC_THR_HOVER"):
        PidGains(mpc_thr_hover=0.05)
    with pytest.raises(ValueError, match="MPC_THR_HOVER"):
        PidPosition(iris, PidGains(mpc_thr_max=0.5))  # Iris hovers at 0.52


# --- position loop ----------------------------------------------------------------------


def test_hover_at_the_setpoint_asks_for_weight_and_level(iris):
    target = PidPosition(iris).update(level(), hover_at(), DT_S)
    assert target.thrust_n == pytest.approx(iris.weight_n)
    np.testing.assert_allclose(target.q_frd_to_ned, [1, 0, 0, 0], atol=1e-12)


def test_position_loop_signs(iris):
    loop = PidPosition(iris)
    below = loop.update(level(pos=(0, 0, -4.0)), hover_at(), DT_S)  # 1 m too low
    assert below.thrust_n > iris.weight_n
    loop.reset()
    above = loop.update(level(pos=(0, 0, -6.0)), hover_at(), DT_S)
    assert above.thrust_n < iris.weight_n
    loop.reset()
    roll, pitch, _ = quat_to_euler(
        loop.update(level(pos=(-1, 0, -5)), hover_at(), DT_S).q_frd_to_ned
    )
    assert pitch < -0.05 and abs(roll) < 1e-9  # target north: nose down, accelerate north
    loop.reset()
    roll, pitch, _ = quat_to_euler(
        loop.update(level(pos=(0, -1, -5)), hover_at(), DT_S).q_frd_to_ned
    )
    assert roll > 0.05 and abs(pitch) < 1e-9  # target east: right side down
    loop.reset()
    moving_east = loop.update(level(vel=(0, 1.0, 0)), hover_at(), DT_S)
    assert quat_to_euler(moving_east.q_frd_to_ned)[0] < 0.0  # brake: lean west


def test_feed_forward_of_reference_velocity_and_acceleration(iris):
    loop = PidPosition(iris)
    ff = Setpoint(np.array([0, 0, -5.0]), np.zeros(3), np.array([2.0, 0.0, 0.0]))
    pitch = quat_to_euler(loop.update(level(), ff, DT_S).q_frd_to_ned)[1]
    assert pitch == pytest.approx(-math.atan2(2.0, 9.80665), abs=1e-6)
    loop.reset()
    ff = Setpoint(np.array([0, 0, -5.0]), np.array([0.0, 1.0, 0.0]))
    assert quat_to_euler(loop.update(level(vel=(0, 1.0, 0)), ff, DT_S).q_frd_to_ned)[0] == (
        pytest.approx(0.0, abs=1e-12)
    )


def test_tilt_is_limited_to_mpc_tiltmax_air(iris):
    loop = PidPosition(iris)
    target = loop.update(level(pos=(-100.0, 0, -5)), hover_at(), DT_S)
    roll, pitch, _ = quat_to_euler(target.q_frd_to_ned)
    assert math.degrees(math.hypot(roll, pitch)) == pytest.approx(45.0, abs=1e-6)
    assert target.thrust_n <= iris.max_thrust_n + 1e-9


def test_yaw_rate_feed_forward_about_world_down(iris):
    sp = Setpoint(np.array([0, 0, -5.0]), yaw_rad=0.3, yaw_rate_radps=0.5)
    target = PidPosition(iris).update(level(), sp, DT_S)
    np.testing.assert_allclose(target.body_rate_frd_radps, [0, 0, 0.5], atol=1e-12)


def test_vertical_integrator_does_not_wind_up_at_full_thrust(iris):
    loop = PidPosition(iris)
    for _ in range(500):
        target = loop.update(level(pos=(0, 0, 100.0)), hover_at(), DT_S)  # 105 m too low
    assert target.thrust_n == pytest.approx(iris.max_thrust_n)
    assert loop.diagnostics["pid_vel_int_mps2"][2] == 0.0
    # Horizontally the tracking anti-windup bounds the integral while the tilt is saturated.
    loop.reset()
    for _ in range(2500):
        loop.update(level(pos=(-100.0, 0, -5.0)), hover_at(), DT_S)
    assert abs(loop.diagnostics["pid_vel_int_mps2"][0]) < 10.0


# --- attitude and rate loops --------------------------------------------------------------


def test_attitude_loop_signs(iris):
    att = PidAttitude(iris)
    rolled_right = AttitudeTarget(quat_from_euler(0.2, 0.0, 0.0), iris.weight_n)
    wrench = att.update(level(), rolled_right, DT_S)
    assert wrench.torque_frd_nm[0] > 0 and wrench.thrust_n == iris.weight_n
    att.reset()
    nose_up = AttitudeTarget(quat_from_euler(0.0, 0.2, 0.0), iris.weight_n)
    assert att.update(level(), nose_up, DT_S).torque_frd_nm[1] > 0
    att.reset()
    yaw_right = AttitudeTarget(quat_from_euler(0.0, 0.0, 0.2), iris.weight_n)
    assert att.update(level(), yaw_right, DT_S).torque_frd_nm[2] > 0
    att.reset()
    spinning = level(omega=(0.5, -0.5, 0.5))
    torque = att.update(
        spinning, AttitudeTarget(np.array([1.0, 0, 0, 0]), 10.0), DT_S
    ).torque_frd_nm
    assert (np.sign(torque) == [-1, 1, -1]).all()  # rate loop damps the measured rates


def test_rate_gains_act_on_px4_normalised_torque(iris):
    att = PidAttitude(iris, PidGains(mc_rollrate_i=0.0, mc_pitchrate_i=0.0, mc_yawrate_i=0.0))
    wrench = att.update(
        level(omega=(-1.0, 0, 0)), AttitudeTarget(np.array([1.0, 0, 0, 0]), 10.0), DT_S
    )
    unit = Allocator(iris).normalised_unit[1]
    assert wrench.torque_frd_nm[0] == pytest.approx(0.15 * unit)  # MC_ROLLRATE_P × 1 rad/s


def test_rate_setpoint_is_limited(iris):
    gains = PidGains()
    rate = attitude_rate_setpoint(
        np.array([1.0, 0, 0, 0]), quat_from_euler(2.0, 0, 0), np.array([4.0, 4.0, 2.8]), 0.4,
        np.radians([220.0, 220.0, 200.0]), np.zeros(3),
    )  # fmt: skip
    assert rate[0] == pytest.approx(math.radians(gains.mc_rollrate_max))


def test_tilt_error_shrinks_before_yaw_error():
    """Fly the attitude law kinematically (rates tracked perfectly) from a combined error."""
    gains = PidGains()
    p = np.array([gains.mc_roll_p, gains.mc_pitch_p, gains.mc_yaw_p])
    limits = np.radians([220.0, 220.0, 200.0])
    target = np.array([1.0, 0.0, 0.0, 0.0])
    q = quat_from_euler(0.5, 0.3, 1.2)

    def errors(q):
        tilt = math.acos(min(1.0, abs(1 - 2 * (q[1] ** 2 + q[2] ** 2))))  # body z vs down
        return tilt, abs(quat_to_euler(q)[2])

    tilt0, yaw0 = errors(q)
    dt = 0.002
    for k in range(1, 251):
        omega = attitude_rate_setpoint(q, target, p, gains.mc_yaw_weight, limits, np.zeros(3))
        angle = float(np.linalg.norm(omega)) * dt
        if angle > 0:
            q = quat_multiply(q, quat_from_axis_angle(omega, angle))
        tilt, yaw = errors(q)
        assert tilt / tilt0 <= yaw / yaw0 + 1e-9, f"step {k}"
    assert tilt / tilt0 < 0.15 and yaw / yaw0 > 0.2


def test_rate_integrator_anti_windup_from_allocator_saturation(iris):
    # A high-thrust target with a roll error the rotors cannot meet: the allocator flags roll
    # saturated and the integrator stops growing that way; unflagged, it winds to its limit.
    target = AttitudeTarget(quat_from_euler(1.0, 0.0, 0.0), 0.97 * iris.max_thrust_n)
    allocator = Allocator(iris)
    guarded = PidAttitude(iris, saturation_source=allocator)
    unguarded = PidAttitude(iris)
    history = []
    for _ in range(2000):
        wrench = guarded.update(level(), target, DT_S)
        allocator.rotor_speeds(wrench.thrust_n, wrench.torque_frd_nm)
        unguarded.update(level(), target, DT_S)
        history.append(guarded.diagnostics["pid_rate_int"][0])
    assert allocator.saturation.axis("roll") == (True, False)
    # It integrates while lowering thrust still buys roll, and stops once roll saturates:
    # here at ~0.13, where the roll torque spans the whole rotor range (0.707 τ > 1/2).
    assert history[-1] == pytest.approx(history[1000]) and history[-1] < 0.2
    assert unguarded.diagnostics["pid_rate_int"][0] == pytest.approx(PidGains().mc_rr_int_lim)


def test_saturation_freezes_only_the_saturated_direction(iris):
    att = PidAttitude(iris)
    att.set_saturation(np.array([True, False, False]), np.array([False, False, False]))
    target = AttitudeTarget(np.array([1.0, 0, 0, 0]), iris.weight_n)
    for _ in range(50):
        att.update(level(omega=(-0.5, -0.5, 0)), target, DT_S)  # positive error on roll, pitch
    integral = att.diagnostics["pid_rate_int"]
    assert integral[0] == 0.0 and integral[1] > 0.0
    for _ in range(50):
        att.update(level(omega=(0.5, 0, 0)), target, DT_S)  # negative error: allowed
    assert att.diagnostics["pid_rate_int"][0] < 0.0


# --- robustness -------------------------------------------------------------------------


def test_non_finite_inputs_hold_the_output_and_spare_the_integrators(iris):
    clean, dirty = PidPosition(iris), PidPosition(iris)
    clean_att, dirty_att = PidAttitude(iris), PidAttitude(iris)
    est = level(pos=(0.3, -0.2, -4.6), vel=(0.1, 0.2, -0.1), omega=(0.1, 0, -0.1))
    sp = hover_at()
    bad_est = level(pos=(math.nan, 0, -5))
    bad_sp = Setpoint(np.array([0, 0, -5.0]), acc_ned_mps2=np.array([math.inf, 0, 0]))
    for k in range(40):
        t_clean = clean.update(est, sp, DT_S)
        w_clean = clean_att.update(est, t_clean, DT_S)
        t_dirty = dirty.update(est, sp, DT_S)
        w_dirty = dirty_att.update(est, t_dirty, DT_S)
        if k % 3 == 0:  # garbage between good samples
            for bad in (dirty.update(bad_est, sp, DT_S), dirty.update(est, bad_sp, DT_S),
                        dirty.update(est, sp, math.nan)):  # fmt: skip
                assert np.isfinite(bad.q_frd_to_ned).all() and math.isfinite(bad.thrust_n)
            nan_target = AttitudeTarget(np.full(4, math.nan), math.nan)
            bad_att = level(q=(math.nan, 0, 0, 0), omega=(0, math.inf, 0))
            for bad in (dirty_att.update(bad_att, t_dirty, DT_S),
                        dirty_att.update(est, nan_target, DT_S),
                        dirty_att.update(est, t_dirty, -1.0)):  # fmt: skip
                assert np.isfinite(bad.torque_frd_nm).all() and math.isfinite(bad.thrust_n)
    np.testing.assert_array_equal(t_clean.q_frd_to_ned, t_dirty.q_frd_to_ned)
    np.testing.assert_array_equal(w_clean.torque_frd_nm, w_dirty.torque_frd_nm)
    for a, b in ((clean, dirty), (clean_att, dirty_att)):
        for key, value in a.diagnostics.items():
            np.testing.assert_array_equal(value, b.diagnostics[key])


# --- closed loop with the plant -----------------------------------------------------------

HELIX = flying.HELIX
EVAL_AFTER_S = 7.0


def fly(airframe, reference, duration_s, wind_mps=0.0, seed=3):
    return flying.fly(pid_controller(airframe), airframe, reference, duration_s, wind_mps, seed)


@pytest.fixture(scope="module")
def helix_calm(iris):
    return fly(iris, HELIX, 22.0)


@pytest.fixture(scope="module")
def helix_windy(iris):
    return fly(iris, HELIX, 22.0, wind_mps=5.0)


def test_hover_hold(iris):
    calm = fly(iris, Hover((0.0, 0.0, -5.0)), 3.0)
    assert calm.position_error_m.max() < 1e-3
    # The wind sets in at once; PX4's slow velocity integrator (MPC_XY_VEL_I_ACC 0.4) needs
    # some seconds to take it over.
    windy = fly(iris, Hover((0.0, 0.0, -5.0)), 14.0, wind_mps=5.0)
    assert windy.position_error_m.max() < 1.0
    assert windy.position_rmse_m(after_s=10.0) < 0.3  # turbulence σ ≈ 1 m/s
    assert np.isfinite(windy.rotor_cmd_radps).all()


def test_helix_tracking_calm(helix_calm):
    assert helix_calm.position_rmse_m(after_s=EVAL_AFTER_S) < 0.15  # 8-9 cm measured
    assert helix_calm.position_error_m[helix_calm.window(EVAL_AFTER_S)].max() < 0.25


def test_helix_tracking_in_wind_and_turbulence(helix_windy):
    assert helix_windy.position_rmse_m(after_s=EVAL_AFTER_S) < 0.3  # 15-16 cm measured
    assert helix_windy.position_error_m[helix_windy.window(EVAL_AFTER_S)].max() < 0.6


def test_recovers_from_a_near_inverted_attitude(iris):
    x = np.zeros(dynamics.STATE_SIZE)
    x[dynamics.POS] = (0.0, 0.0, -30.0)
    x[dynamics.QUAT] = quat_from_euler(2.3, 0.3, 0.5)  # 132° of roll
    x[dynamics.ROTORS] = iris.hover_rotor_speed_radps
    plant = Plant(iris, 0.001, x)
    log = run_closed_loop(plant, pid_controller(iris), Hover((0.0, 0.0, -30.0)), 6.0)
    assert -log.pos_ned_m[:, 2].max() > 20.0  # never near the ground
    assert log.position_error_m[-1] < 0.3  # PX4's gentle gains: ~0.15 m left after 6 s


def test_deterministic(iris):
    first = fly(iris, HELIX, 3.0, wind_mps=5.0, seed=7)
    second = fly(iris, HELIX, 3.0, wind_mps=5.0, seed=7)
    np.testing.assert_array_equal(first.state, second.state)
    np.testing.assert_array_equal(first.rotor_cmd_radps, second.rotor_cmd_radps)
