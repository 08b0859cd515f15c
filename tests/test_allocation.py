"""Allocation: exact inverse when feasible, PX4's priorities when not, always within limits."""

import math
import time

import numpy as np
import pytest

from flightstack.airframe import load_airframe
from flightstack.allocation import AXES, Allocator


@pytest.fixture(scope="module", params=["iris", "x500"])
def frame(request):
    return load_airframe(request.param)


def delivered(airframe, speeds):
    """[T, τx, τy, τz] the rotors produce at ``speeds``."""
    return airframe.allocation_matrix() @ speeds**2


def within_limits(airframe, speeds):
    lo, hi = airframe.rotor_speed_min_radps, airframe.rotor_speed_max_radps
    return bool(np.isfinite(speeds).all() and (speeds >= lo).all() and (speeds <= hi + 1e-9).all())


def test_round_trip_reproduces_feasible_wrenches_exactly(frame):
    alloc = Allocator(frame)
    rng = np.random.default_rng(0)
    for _ in range(200):
        thrust = frame.weight_n * rng.uniform(0.6, 1.4)
        torque = rng.uniform(-1, 1, 3) * np.array([0.3, 0.3, 0.05])
        speeds = alloc.rotor_speeds(thrust, torque)
        np.testing.assert_allclose(delivered(frame, speeds), [thrust, *torque], atol=1e-9)
        assert not alloc.saturation.any
        assert alloc.achieved_thrust_n == pytest.approx(thrust)
        np.testing.assert_allclose(alloc.achieved_torque_frd_nm, torque, atol=1e-12)


def test_hover_wrench_gives_hover_speed(frame):
    speeds = Allocator(frame).rotor_speeds(frame.weight_n, np.zeros(3))
    np.testing.assert_allclose(speeds, frame.hover_rotor_speed_radps)


def test_normalisation_matches_px4_mix_on_a_symmetric_x(iris):
    # PX4's normalised mix on a symmetric X: roll column ±1/√2, so one unit of roll torque is
    # 4 rotors × (L/√2 arm) × (1/√2 of full rotor thrust) = 2 L T_rotor_max.
    alloc = Allocator(iris)
    rotor_max_n = iris.thrust_coefficient * iris.rotor_speed_max_radps**2
    arm_m = math.hypot(*iris.rotors[0].position_frd_m[:2])
    np.testing.assert_allclose(
        alloc.normalised_unit,
        [4 * rotor_max_n, 2 * arm_m * rotor_max_n, 2 * arm_m * rotor_max_n,
         4 * iris.torque_coefficient * iris.rotor_speed_max_radps**2],
    )  # fmt: skip


def test_impossible_yaw_is_cut_and_thrust_roll_pitch_kept(frame):
    alloc = Allocator(frame)
    torque = np.array([0.2, -0.15, 50.0])  # 50 N m of yaw: far beyond any quad's authority
    speeds = alloc.rotor_speeds(frame.weight_n, torque)
    got = delivered(frame, speeds)
    assert within_limits(frame, speeds)
    np.testing.assert_allclose(got[1:3], torque[:2], atol=1e-9)  # roll and pitch exact
    assert 0.0 < got[3] < torque[2]  # yaw cut, same direction
    assert got[0] == pytest.approx(frame.weight_n, rel=1e-9)
    sat = alloc.saturation
    assert sat.axis("yaw") == (True, False)
    assert not any(sat.positive[1:3]) and not any(sat.negative[1:3])


def test_yaw_is_given_up_before_roll(frame):
    alloc = Allocator(frame)
    # Roll that moves each rotor by 0.4 of its range at hover, and a yaw that cannot fit.
    roll = alloc.normalised_unit[1] * 0.4 / math.sqrt(0.5)
    torque = np.array([roll, 0.0, -5.0])
    got = delivered(frame, alloc.rotor_speeds(frame.weight_n, torque))
    assert got[0] == pytest.approx(frame.weight_n, rel=1e-9)
    assert got[1] == pytest.approx(roll, rel=1e-9)
    assert torque[2] < got[3] < 0.0


def test_impossible_roll_at_hover_gets_the_most_roll_and_never_more_thrust(frame):
    alloc = Allocator(frame)
    speeds = alloc.rotor_speeds(frame.weight_n, np.array([100.0, 0.0, 0.0]))
    got = delivered(frame, speeds)
    assert within_limits(frame, speeds)
    # Both limits are hit. PX4 (airmode off) may only lower the collective, which its
    # k_min + k_max compromise does towards mid-range (where roll authority is largest), and
    # then scales roll down to what fits: roll ahead of thrust, thrust never raised.
    assert 0.85 * frame.weight_n < got[0] <= frame.weight_n + 1e-9
    # The most roll at the delivered thrust: one side at full, the other as low as it must.
    rotor_max_n = frame.thrust_coefficient * frame.rotor_speed_max_radps**2
    thrust_share = got[0] / frame.max_thrust_n
    spread = min(2 * (1 - thrust_share), 2 * thrust_share)
    arm_y_m = abs(frame.rotors[0].position_frd_m[1])
    assert got[1] >= 0.95 * 2 * arm_y_m * rotor_max_n * spread
    assert got[2] == pytest.approx(0.0, abs=1e-9) and got[3] == pytest.approx(0.0, abs=1e-9)
    assert alloc.saturation.axis("roll") == (True, False)


def test_roll_near_full_thrust_lowers_thrust_to_keep_roll(frame):
    alloc = Allocator(frame)
    thrust = 0.95 * frame.max_thrust_n
    torque = np.array([0.0, -0.3 * alloc.normalised_unit[2], 0.0])  # pitch fits the range
    got = delivered(frame, alloc.rotor_speeds(thrust, torque))
    np.testing.assert_allclose(got[1:], torque, atol=1e-9)
    assert got[0] < thrust
    sat = alloc.saturation
    assert sat.axis("thrust") == (True, False)
    assert not any(sat.positive[1:]) and not any(sat.negative[1:])


def test_roll_near_idle_does_not_raise_thrust(frame):
    # Airmode disabled: thrust is never increased to unsaturate the bottom; roll is cut.
    alloc = Allocator(frame)
    thrust = 0.05 * frame.max_thrust_n
    torque = np.array([0.3 * alloc.normalised_unit[1], 0.0, 0.0])
    got = delivered(frame, alloc.rotor_speeds(thrust, torque))
    assert got[0] <= thrust + 1e-9
    assert 0.0 < got[1] < torque[0]
    assert alloc.saturation.axis("roll") == (True, False)


def test_output_always_within_limits_and_finite(frame):
    alloc = Allocator(frame)
    rng = np.random.default_rng(1)
    for _ in range(2000):
        thrust = rng.uniform(-0.5, 2.0) * frame.max_thrust_n
        torque = rng.normal(0.0, 1.0, 3) * 10.0 ** rng.uniform(-3, 2, 3)
        speeds = alloc.rotor_speeds(thrust, torque)
        assert within_limits(frame, speeds)
        np.testing.assert_allclose(
            delivered(frame, speeds),
            [alloc.achieved_thrust_n, *alloc.achieved_torque_frd_nm],
            atol=1e-9 * frame.max_thrust_n,
        )
        sat = alloc.saturation
        for k in range(len(AXES)):
            assert not (sat.positive[k] and sat.negative[k])


def test_saturation_sign_follows_the_unmet_demand(iris):
    alloc = Allocator(iris)
    alloc.rotor_speeds(iris.weight_n, np.array([0.0, 0.0, -50.0]))
    assert alloc.saturation.axis("yaw") == (False, True)
    alloc.rotor_speeds(iris.weight_n, np.array([0.0, -100.0, 0.0]))
    assert alloc.saturation.axis("pitch") == (False, True)
    assert alloc.saturation.axis("yaw") == (False, False)
    alloc.rotor_speeds(3 * iris.max_thrust_n, np.zeros(3))
    assert alloc.saturation.axis("thrust") == (True, False)


def test_non_finite_demand_gives_non_finite_speeds_for_the_cascade_to_catch(iris):
    alloc = Allocator(iris)
    assert np.isnan(alloc.rotor_speeds(math.nan, np.zeros(3))).all()
    assert np.isnan(alloc.rotor_speeds(iris.weight_n, np.array([0.0, math.inf, 0.0]))).all()
    assert not alloc.saturation.any
    speeds = alloc.rotor_speeds(iris.weight_n, np.zeros(3))
    np.testing.assert_allclose(speeds, iris.hover_rotor_speed_radps)


def test_returns_a_fresh_array_each_call(iris):
    alloc = Allocator(iris)
    first = alloc.rotor_speeds(iris.weight_n, np.zeros(3))
    alloc.rotor_speeds(2 * iris.weight_n, np.zeros(3))
    np.testing.assert_allclose(first, iris.hover_rotor_speed_radps)


def test_cheap(iris):
    alloc = Allocator(iris)
    torque = np.array([3.0, -2.0, 4.0])  # saturating: every desaturation step runs
    alloc.rotor_speeds(iris.weight_n, torque)
    n = 2000
    start = time.perf_counter()
    for _ in range(n):
        alloc.rotor_speeds(iris.weight_n, torque)
    per_call_us = (time.perf_counter() - start) / n * 1e6
    assert per_call_us < 40.0  # ~2 µs measured; generous for loaded CI machines
