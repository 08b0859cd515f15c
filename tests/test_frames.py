"""Frame conventions: NED/FRD, Hamilton quaternions body→world, Z-Y-X Euler angles."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from flightstack.frames import (
    quat_conjugate,
    quat_from_axis_angle,
    quat_from_dcm,
    quat_from_euler,
    quat_multiply,
    quat_to_dcm,
    quat_to_euler,
    rotate_body_to_world,
    rotate_world_to_body,
)

angles = st.tuples(
    st.floats(-math.pi + 1e-3, math.pi - 1e-3),
    st.floats(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3),
    st.floats(-math.pi + 1e-3, math.pi - 1e-3),
)


def test_named_rotations():
    east = rotate_body_to_world(quat_from_euler(0, 0, math.pi / 2), np.array([1.0, 0, 0]))
    assert np.allclose(east, [0, 1, 0])  # yaw 90°: the nose points east
    down = rotate_body_to_world(quat_from_euler(math.pi / 2, 0, 0), np.array([0, 1.0, 0]))
    assert np.allclose(down, [0, 0, 1])  # roll right 90°: the right wing points down
    up = rotate_body_to_world(quat_from_euler(0, math.pi / 2, 0), np.array([1.0, 0, 0]))
    assert np.allclose(up, [0, 0, -1])  # pitch up 90°: the nose points up


@settings(max_examples=200, deadline=None)
@given(angles)
def test_euler_quaternion_dcm_round_trips(rpy):
    q = quat_from_euler(*rpy)
    assert abs(np.linalg.norm(q) - 1) < 1e-12
    assert np.allclose(quat_to_euler(q), rpy, atol=1e-9)
    r = quat_to_dcm(q)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-12)
    q2 = quat_from_dcm(r)
    assert np.allclose(q2, q * math.copysign(1, q[0]), atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(angles, angles, st.tuples(*[st.floats(-10, 10)] * 3))
def test_hamilton_product_composes_rotations(a, b, v):
    qa, qb, v = quat_from_euler(*a), quat_from_euler(*b), np.array(v)
    composed = rotate_body_to_world(quat_multiply(qa, qb), v)
    assert np.allclose(composed, quat_to_dcm(qa) @ (quat_to_dcm(qb) @ v), atol=1e-9)
    back = rotate_world_to_body(qa, rotate_body_to_world(qa, v))
    assert np.allclose(back, v, atol=1e-9)
    assert np.allclose(quat_multiply(qa, quat_conjugate(qa)), [1, 0, 0, 0], atol=1e-12)


def test_axis_angle_matches_euler():
    assert np.allclose(quat_from_axis_angle(np.array([0, 0, 2.0]), 0.7), quat_from_euler(0, 0, 0.7))
