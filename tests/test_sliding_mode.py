"""Sliding-mode position and attitude laws: signs, reaching law, adaptation, closed loop, guards."""

import math
from dataclasses import replace

import numpy as np
import pytest

from flightstack.controllers import AttitudeTarget
from flightstack.controllers.sliding_mode import (
    FixedGain,
    FuzzyAdaptiveGain,
    SlidingModeAttitude,
    SlidingModeGains,
    SlidingModePosition,
    SurfaceChannels,
    SurfaceGains,
    asmc_controller,
    asmc_gains,
    smc_controller,
    smc_gains,
)
from flightstack.frames import quat_from_euler, quat_to_dcm
from flightstack.reference import Helix, Hover, Sequenced, Setpoint
from flightstack.state import VehicleState
from sitl import dynamics
from sitl.closed_loop import run_closed_loop
from sitl.plant import Plant
from sitl.wind import Wind

DT = 0.004
GAIN_SETS = {
    "smc_sign": smc_gains(),
    "smc_boundary": smc_gains(boundary_layer=(0.2, 0.5)),
    "asmc": asmc_gains(),
}


def hover_state(alt_m: float = 5.0) -> VehicleState:
    return VehicleState(pos_ned_m=np.array([0.0, 0.0, -alt_m]))


def thrust_direction(target: AttitudeTarget) -> np.ndarray:
    return -quat_to_dcm(target.q_frd_to_ned)[:, 2]


# --- signs ---------------------------------------------------------------------------------


@pytest.mark.parametrize("name", GAIN_SETS)
@pytest.mark.parametrize("axis", [0, 1])
def test_a_horizontal_error_tilts_the_thrust_toward_the_target(iris, name, axis):
    for direction in (1.0, -1.0):
        loop = SlidingModePosition(iris, GAIN_SETS[name])
        goal = np.array([0.0, 0.0, -5.0])
        goal[axis] += direction
        target = loop.update(hover_state(), Setpoint(goal), DT)
        tilt = thrust_direction(target)
        assert direction * tilt[axis] > 0.05
        assert abs(tilt[1 - axis]) < 1e-9


@pytest.mark.parametrize("name", GAIN_SETS)
def test_a_target_above_asks_for_more_than_the_weight(iris, name):
    loop = SlidingModePosition(iris, GAIN_SETS[name])
    above = loop.update(hover_state(), Setpoint(np.array([0.0, 0.0, -6.0])), DT)
    loop.reset()
    below = loop.update(hover_state(), Setpoint(np.array([0.0, 0.0, -4.0])), DT)
    assert above.thrust_n > iris.weight_n > below.thrust_n


def test_a_climbing_vehicle_is_braked(iris):
    loop = SlidingModePosition(iris, asmc_gains())
    rising = VehicleState(np.array([0.0, 0.0, -5.0]), np.array([0.0, 0.0, -1.0]))
    assert loop.update(rising, Setpoint(np.array([0.0, 0.0, -5.0])), DT).thrust_n < iris.weight_n


@pytest.mark.parametrize("name", GAIN_SETS)
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_an_attitude_error_gives_a_torque_toward_the_target(iris, name, axis):
    loop = SlidingModeAttitude(iris, GAIN_SETS[name])
    euler = [0.0, 0.0, 0.0]
    euler[axis] = 0.1
    target = AttitudeTarget(quat_from_euler(*euler), iris.weight_n)
    torque = loop.update(VehicleState(), target, DT).torque_frd_nm
    assert torque[axis] > 0
    assert np.all(np.abs(np.delete(torque, axis)) < 1e-9)
    # A body rate short of the target's feed-forward also pushes toward it.
    loop.reset()
    ff = AttitudeTarget(np.array([1.0, 0, 0, 0]), iris.weight_n, np.eye(3)[axis])
    assert loop.update(VehicleState(), ff, DT).torque_frd_nm[axis] > 0


def test_the_attitude_law_cancels_the_gyroscopic_torque(iris):
    gains = replace(asmc_gains(), attitude=replace(asmc_gains().attitude, slope=(1.0, 1.0, 1.0)))
    loop = SlidingModeAttitude(iris, gains)
    w = np.array([1.0, 0.5, 0.0])
    state = VehicleState(omega_frd_radps=w)
    # Target spins with the vehicle: no error, so the torque is the rigid-body terms only.
    target = AttitudeTarget(np.array([1.0, 0, 0, 0]), iris.weight_n, w.copy())
    j = np.array(iris.inertia_kgm2)
    expected = np.cross(w, j * w) + np.array(iris.rotational_drag_nmspr) * w
    np.testing.assert_allclose(loop.update(state, target, DT).torque_frd_nm, expected, atol=1e-12)


# --- the design model (4.8): reaching law and Lyapunov function ------------------------------


def fly_design_model(law, steps, disturbance=0.0, d_rate=0.0, dt=1e-3, x0=1.0, switch_off=None):
    """m ẍ = U - C ẋ + m d, U from the shared surface code (4.12 corrected): x_d = 0."""
    m, c, a = 1.5, 0.26, 2.0
    surface = SurfaceChannels(SurfaceGains((a, a, a), (d_rate,) * 3, 10.0, 0.0), law)
    x, v = np.full(3, x0), np.zeros(3)
    s_log, k_log = [], []
    for n in range(steps):
        e, e_dot = -x, -v
        r = surface.update(a * e, a * e_dot, e_dot, dt, np.ones(3, dtype=bool))
        surface.commit()
        u = m * r + c * v
        d = 0.0 if switch_off is not None and n >= switch_off else disturbance
        acc = (u - c * v) / m + d
        v = v + acc * dt
        x = x + v * dt
        s_log.append(surface.s[0])
        k_log.append(surface.gain[0])
    return np.array(s_log), np.array(k_log), x


def test_reaching_law_holds_on_the_design_model():
    k = 3.0
    s, _, x = fly_design_model(FixedGain((k, k, k)), 3000)
    s_dot = np.diff(s) / 1e-3
    reaching = np.abs(s[:-1]) > 0.01
    # Exactly -k sign(S) up to the a·dt of the explicit integration.
    np.testing.assert_allclose(s_dot[reaching][1:], -k * np.sign(s[:-1][reaching][1:]), atol=0.01)
    v = 0.5 * s**2
    assert np.all(np.diff(v[: np.argmax(~reaching)]) < 0)  # V = S²/2 decreases while reaching
    assert np.max(np.abs(s[-500:])) < k * 2e-3  # then S stays in a band of width ~k·dt
    assert np.all(np.abs(x) < 0.01)


def test_asmc_law_reaches_and_slides_on_the_design_model():
    s, k, x = fly_design_model(asmc_gains().switching_pos, 5000)
    v = 0.5 * s**2
    assert v[-1] < 1e-8 and np.all(np.abs(x) < 1e-3)
    assert np.all(k > 0)


def test_adaptive_gain_grows_under_a_persistent_disturbance_and_leaks_back():
    law = asmc_gains().switching_pos
    _, k, _ = fly_design_model(law, 20000, disturbance=-4.0, x0=0.0, switch_off=8000)
    k0, kmax = law.k0[0], law.k_max[0]
    assert k[7999] > k0 + 0.5  # grew while the disturbance held S away from zero
    assert k[-1] == pytest.approx(k0, abs=0.05)  # and leaked back once it was gone
    assert np.all((k >= law.k_min[0]) & (k <= kmax) & (k > 0))


def test_adaptive_gain_stays_within_its_bounds():
    law = asmc_gains().switching_pos
    state = law.initial_state()
    for _ in range(2000):  # a huge surface for 8 s
        _, state = law.step(np.full(3, 50.0), np.zeros(3), state, DT)
    np.testing.assert_allclose(state[0], law.k_max)
    for _ in range(20000):
        _, state = law.step(np.zeros(3), np.zeros(3), state, DT)
    np.testing.assert_allclose(state[0], law.k0, atol=1e-3)
    low = replace(law, k0=law.k_min)
    _, state = low.step(np.zeros(3), np.zeros(3), np.array([[0.5, 0.5, 0.5]]), DT)
    assert np.all(state[0] >= law.k_min)


def test_disturbance_estimate_learns_a_steady_disturbance():
    law = asmc_gains().switching_pos
    _, _, x = fly_design_model(law, 20000, disturbance=-1.4, d_rate=8.0, x0=0.0)
    assert np.all(np.abs(x) < 1e-3)


# --- closed loop with the plant ------------------------------------------------------------


def start_in_hover(iris) -> Plant:
    x = np.zeros(dynamics.STATE_SIZE)
    x[dynamics.POS] = (0.0, 0.0, -5.0)
    x[dynamics.QUAT] = (1.0, 0.0, 0.0, 0.0)
    x[dynamics.ROTORS] = iris.hover_rotor_speed_radps
    return Plant(iris, dt_s=0.001, state=x)


def helix_after_hover() -> Sequenced:
    helix = Helix((-3.0, 0.0, -5.0), radius_m=3.0, period_s=20.0, start_s=2.0)
    return Sequenced([0.0, 2.0], [Hover((0.0, 0.0, -5.0)), helix])


CONTROLLERS = {
    "smc_sign": (lambda af: smc_controller(af), 0.15),
    "smc_boundary": (lambda af: smc_controller(af, boundary_layer=(0.2, 0.5)), 0.05),
    "asmc": (lambda af: asmc_controller(af), 0.03),
}


@pytest.mark.parametrize("name", CONTROLLERS)
def test_each_controller_holds_hover_and_tracks_the_helix(iris, name):
    make, bound = CONTROLLERS[name]
    log = run_closed_loop(start_in_hover(iris), make(iris), helix_after_hover(), 9.0)
    hover = log.time_s < 2.0
    assert log.position_error_m[hover].max() < bound / 2
    assert log.position_rmse_m(after_s=4.0) < bound
    assert log.position_error_m.max() < 0.5  # including the helix's velocity step at 2 s


def test_asmc_tracks_the_helix_in_wind_and_adapts(iris):
    wind = Wind.from_config(5.0, 270.0, turbulence=True, gust=False, rng=np.random.default_rng(2))
    controller = asmc_controller(iris)
    log = run_closed_loop(start_in_hover(iris), controller, helix_after_hover(), 12.0, wind)
    assert log.position_rmse_m(after_s=7.0) < 0.03
    d_hat = controller.diagnostics["d_hat_pos"]
    assert d_hat[1] > 0.5  # wind from the west pushes east: the estimate learned it


def test_closed_loop_is_deterministic_for_a_seed(iris):
    def fly():
        wind = Wind.from_config(
            5.0, 270.0, turbulence=True, gust=False, rng=np.random.default_rng(5)
        )
        return run_closed_loop(
            start_in_hover(iris), asmc_controller(iris), helix_after_hover(), 3.0, wind
        )

    a, b = fly(), fly()
    np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(a.rotor_cmd_radps, b.rotor_cmd_radps)


def test_diagnostics_report_surfaces_and_gains_per_channel(iris):
    controller = asmc_controller(iris)
    controller.update(hover_state(), Setpoint(np.array([1.0, 0.0, -5.0])), DT)
    diag = controller.diagnostics
    for key in ("s_pos", "k_pos", "d_hat_pos", "s_att", "k_att", "d_hat_att"):
        assert diag[key].shape == (3,) and np.isfinite(diag[key]).all()
    assert diag["s_pos"][0] > 0 and np.all(diag["k_pos"] > 0)


# --- validation and guards --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda g: replace(g, position=replace(g.position, slope=(1.0, 0.0, 1.0))),
         r"gains\.position\.slope\[1\] must be finite and > 0"),
        (lambda g: replace(g, attitude=replace(g.attitude, slope=(1.0, 1.0, math.nan))),
         r"gains\.attitude\.slope\[2\]"),
        (lambda g: replace(g, switching_pos=replace(g.switching_pos, k_min=(0.0, 1.0, 1.0))),
         r"gains\.switching_pos\.k_min\[0\] must be finite and > 0"),
        (lambda g: replace(g, switching_pos=replace(g.switching_pos, k_max=(1.0, 20.0, 20.0))),
         r"gains\.switching_pos\.k_max\[0\] \(>= k0\)"),
        (lambda g: replace(g, switching_att=FixedGain((1.0, -1.0, 1.0))),
         r"gains\.switching_att\.k\[1\] must be finite and > 0"),
        (lambda g: replace(g, switching_att=FixedGain((1.0, 1.0, 1.0), (0.1, 0.1))),
         r"gains\.switching_att\.boundary_layer must be a tuple of 3"),
        (lambda g: replace(g, position=replace(g.position, disturbance_rate=(1.0, 1.0, -1.0))),
         r"gains\.position\.disturbance_rate\[2\] must be finite and >= 0"),
        (lambda g: replace(g, max_tilt_rad=2.0), r"gains\.max_tilt_rad must be < pi/2"),
    ],
)  # fmt: skip
def test_invalid_gains_are_refused_naming_the_gain(change, message):
    with pytest.raises(ValueError, match=message):
        change(asmc_gains())


def test_boundary_layer_must_be_positive(iris):
    with pytest.raises(ValueError, match=r"boundary_layer\[1\]"):
        smc_controller(iris, boundary_layer=(0.2, 0.0))
    with pytest.raises(ValueError, match="FixedGain"):
        smc_controller(iris, boundary_layer=(0.2, 0.5), gains=asmc_gains())


def _bad_states(fields):
    """Hover states with a NaN in one of ``fields`` (those the loop reads)."""
    good = hover_state()
    for field in fields:
        bad = good.copy()
        getattr(bad, field)[0] = math.nan
        yield bad


@pytest.mark.parametrize("name", GAIN_SETS)
def test_non_finite_inputs_never_poison_the_position_loop(iris, name):
    loop, fresh = (SlidingModePosition(iris, GAIN_SETS[name]) for _ in range(2))
    sp = Setpoint(np.array([1.0, -1.0, -5.5]), np.array([0.2, 0.0, 0.0]))
    first = loop.update(hover_state(), sp, DT)
    fresh.update(hover_state(), sp, DT)
    bad_inputs = [(s, sp, DT) for s in _bad_states(("pos_ned_m", "vel_ned_mps", "q_frd_to_ned"))]
    bad_inputs += [(hover_state(), Setpoint(np.array([math.nan, 0.0, 0.0])), DT)]
    bad_inputs += [(hover_state(), replace(sp, yaw_rad=math.inf), DT)]
    bad_inputs += [(hover_state(), sp, math.nan), (hover_state(), sp, 0.0)]
    for args in bad_inputs:
        out = loop.update(*args)
        assert np.isfinite(out.q_frd_to_ned).all() and math.isfinite(out.thrust_n)
        assert out is first  # the last valid target is held
    moved = VehicleState(np.array([0.1, 0.0, -5.0]), np.array([0.1, 0.0, 0.0]))
    a, b = loop.update(moved, sp, DT), fresh.update(moved, sp, DT)
    np.testing.assert_array_equal(a.q_frd_to_ned, b.q_frd_to_ned)
    assert a.thrust_n == b.thrust_n
    for key, value in loop.diagnostics.items():
        np.testing.assert_array_equal(value, fresh.diagnostics[key])


@pytest.mark.parametrize("name", GAIN_SETS)
def test_non_finite_inputs_never_poison_the_attitude_loop(iris, name):
    loop, fresh = (SlidingModeAttitude(iris, GAIN_SETS[name]) for _ in range(2))
    target = AttitudeTarget(quat_from_euler(0.1, -0.05, 0.2), iris.weight_n)
    loop.update(hover_state(), target, DT)
    fresh.update(hover_state(), target, DT)
    bad_targets = [
        AttitudeTarget(np.array([math.nan, 0, 0, 0]), iris.weight_n),
        AttitudeTarget(target.q_frd_to_ned, math.inf),
        AttitudeTarget(target.q_frd_to_ned, 1.0, np.array([0.0, math.nan, 0.0])),
    ]
    bad_states = _bad_states(("q_frd_to_ned", "omega_frd_radps"))
    for bad in [(s, target) for s in bad_states] + [(hover_state(), t) for t in bad_targets]:
        out = loop.update(*bad, DT)
        assert np.isfinite(out.torque_frd_nm).all() and math.isfinite(out.thrust_n)
    state = VehicleState(omega_frd_radps=np.array([0.1, 0.0, -0.1]))
    np.testing.assert_array_equal(
        loop.update(state, target, DT).torque_frd_nm, fresh.update(state, target, DT).torque_frd_nm
    )


def test_gains_are_frozen_and_compare_by_value():
    with pytest.raises(AttributeError):
        asmc_gains().max_tilt_rad = 1.0  # type: ignore[misc]
    assert asmc_gains() == asmc_gains()
    assert isinstance(asmc_gains().switching_pos, FuzzyAdaptiveGain)
    assert isinstance(smc_gains().switching_pos, FixedGain)
    assert isinstance(smc_gains(), SlidingModeGains)


def test_asmc_flies_a_windy_helix_on_the_ekf_estimate(iris):
    """Closed loop on the estimate: RTK GNSS + IMU + baro + mag → EKF → ASMC, 5 m/s wind.

    Loose bounds (the full 40-s figures are ~0.03–0.08 m, 0.6–0.8°, chattering 0.8): the
    position error is bounded below by the RTK fix's correlated error (2–3.5 cm 1σ), which no
    estimator removes; the attitude is flown against the target, both from the estimate.
    """
    from sitl import evaluation as ev

    short = replace(ev.THESIS_SCENARIOS["helix_wind"], duration_s=12.0)
    log = ev.run(short, ev.Contender("asmc_ekf", asmc_controller, ev.navigation_filter), iris, 1)
    result = ev.score(log, short, iris)
    assert result["pos_rmse_m"] < 0.15, result
    assert result["pos_max_m"] < 0.3, result
    assert result["att_rmse_deg"] < 2.0, result
    assert result["chattering"] < 4.0, result
    # The controller saw the estimate, not the truth.
    assert not np.allclose(log.estimate[:, :3], log.state[:, dynamics.POS])
