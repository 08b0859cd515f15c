"""The compiled sliding-mode kernels against the NumPy reference, on random inputs."""

import math

import numpy as np
import pytest

from flightstack.controllers import AttitudeTarget
from flightstack.controllers import kernels as kn
from flightstack.controllers.geometry import desired_attitude
from flightstack.controllers.sliding_mode import (
    SlidingModeAttitude,
    SlidingModePosition,
    asmc_gains,
    smc_gains,
)
from flightstack.frames import quat_from_euler
from flightstack.reference import Setpoint
from flightstack.state import VehicleState

GAIN_SETS = {
    "asmc": asmc_gains(),
    "smc_sign": smc_gains(),
    "smc_boundary": smc_gains(boundary_layer=(0.2, 0.5)),
}


def random_state(rng: np.random.Generator) -> VehicleState:
    q = quat_from_euler(*rng.uniform(-0.6, 0.6, 2), rng.uniform(-math.pi, math.pi))
    return VehicleState(
        rng.normal(0.0, 3.0, 3), rng.normal(0.0, 2.0, 3), q, rng.normal(0.0, 1.0, 3)
    )


def random_setpoint(rng: np.random.Generator) -> Setpoint:
    return Setpoint(
        rng.normal(0.0, 3.0, 3), rng.normal(0.0, 2.0, 3), rng.normal(0.0, 2.0, 3),
        rng.normal(0.0, 1.0, 3), yaw_rad=float(rng.uniform(-3, 3)),
        yaw_rate_radps=float(rng.normal(0.0, 0.5)),
    )  # fmt: skip


def assert_same_surface(a, b) -> None:
    for name in ("s", "s_dot", "d_hat"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.law_state, b.law_state, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", GAIN_SETS)
def test_position_kernel_matches_the_reference(iris, name):
    rng = np.random.default_rng(7)
    fast = SlidingModePosition(iris, GAIN_SETS[name])
    slow = SlidingModePosition(iris, GAIN_SETS[name])
    slow.surface.compiled = False
    assert fast.surface.compiled
    for step in range(400):
        # Runs of small errors (adaptation, no cap) between random jumps (caps, tilt limit).
        if step % 50 == 0:
            estimate, setpoint = random_state(rng), random_setpoint(rng)
        estimate.pos_ned_m = estimate.pos_ned_m + rng.normal(0.0, 0.02, 3)
        a = fast.update(estimate, setpoint, 0.008)
        b = slow.update(estimate, setpoint, 0.008)
        np.testing.assert_allclose(a.q_frd_to_ned, b.q_frd_to_ned, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(a.thrust_n, b.thrust_n, rtol=1e-12)
        np.testing.assert_allclose(
            a.body_rate_frd_radps, b.body_rate_frd_radps, rtol=1e-10, atol=1e-12
        )
        np.testing.assert_array_equal(fast._saturated, slow._saturated)
        assert_same_surface(fast.surface, slow.surface)


@pytest.mark.parametrize("name", GAIN_SETS)
def test_attitude_kernel_matches_the_reference(iris, name):
    rng = np.random.default_rng(11)
    fast = SlidingModeAttitude(iris, GAIN_SETS[name])
    slow = SlidingModeAttitude(iris, GAIN_SETS[name])
    slow.surface.compiled = False
    for _ in range(400):
        estimate = random_state(rng)
        q_t = quat_from_euler(*rng.uniform(-0.6, 0.6, 3))
        target = AttitudeTarget(q_t, float(rng.uniform(5, 25)), rng.normal(0.0, 0.5, 3))
        a = fast.update(estimate, target, 0.004)
        b = slow.update(estimate, target, 0.004)
        np.testing.assert_allclose(a.torque_frd_nm, b.torque_frd_nm, rtol=1e-10, atol=1e-12)
        assert a.thrust_n == b.thrust_n
        assert_same_surface(fast.surface, slow.surface)


def test_kernels_hold_the_last_output_on_non_finite_input(iris):
    loop = SlidingModeAttitude(iris, asmc_gains())
    target = AttitudeTarget(np.array([1.0, 0.0, 0.0, 0.0]), 15.0)
    good = loop.update(VehicleState(omega_frd_radps=np.array([0.1, 0.0, 0.0])), target, 0.004)
    state = loop.surface._state.copy()
    bad = VehicleState(omega_frd_radps=np.array([math.nan, 0.0, 0.0]))
    assert loop.update(bad, target, 0.004) is good
    np.testing.assert_array_equal(loop.surface._state, state)
    position = SlidingModePosition(iris, asmc_gains())
    first = position.update(VehicleState(), Setpoint(np.array([0.0, 0.0, -1.0])), 0.008)
    assert position.update(VehicleState(), Setpoint(np.full(3, math.inf)), 0.008) is first
    assert position.update(VehicleState(), Setpoint(np.zeros(3)), 0.0) is first


def test_compiled_desired_attitude_matches_geometry():
    rng = np.random.default_rng(3)
    for _ in range(200):
        force = rng.normal(0.0, 5.0, 3) + np.array([0.0, 0.0, -15.0])
        yaw = float(rng.uniform(-4, 4))
        np.testing.assert_allclose(
            kn.desired_attitude(force, yaw), desired_attitude(force, yaw), atol=1e-14
        )
