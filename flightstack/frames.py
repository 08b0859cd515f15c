"""Every rotation and frame conversion of the project, in one place.

Conventions: world frame NED, body frame FRD, Hamilton quaternions stored ``[w, x, y, z]``;
``q_frd_to_ned`` rotates body vectors into the world frame. The thesis writes z-up
(ENU/FLU); conversions from its equations happen where they are used, citing them.

The functions are compiled with numba so the plant's kernel can call them; from Python
they behave as ordinary NumPy functions on float arrays.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a ⊗ b``."""
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


@njit(cache=True)
def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


@njit(cache=True)
def quat_to_dcm(q: np.ndarray) -> np.ndarray:
    """Rotation matrix R with ``v_world = R @ v_body`` for ``q = q_body_to_world``."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    # Filled in place: a nested-list ``np.array`` costs a compiled caller ~8 temporary
    # allocations (its rows and lists), and this runs in every control and estimator step.
    r = np.empty((3, 3))
    r[0, 0], r[0, 1], r[0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    r[1, 0], r[1, 1], r[1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    r[2, 0], r[2, 1], r[2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    return r


@njit(cache=True)
def rotate_body_to_world(q: np.ndarray, v_body: np.ndarray) -> np.ndarray:
    return quat_to_dcm(q) @ v_body


@njit(cache=True)
def rotate_world_to_body(q: np.ndarray, v_world: np.ndarray) -> np.ndarray:
    return quat_to_dcm(q).T @ v_world


@njit(cache=True)
def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """``q_frd_to_ned`` from Z-Y-X (yaw, pitch, roll) Euler angles, as PX4's Eulerf."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


@njit(cache=True)
def quat_to_euler_tuple(q: np.ndarray) -> tuple[float, float, float]:
    """``quat_to_euler`` as a tuple of floats: a compiled call returning an array pays for
    its boxing, which the telemetry's 150 conversions a second need not."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(min(1.0, max(-1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


@njit(cache=True)
def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """Z-Y-X Euler angles ``[roll, pitch, yaw]`` in radians of ``q_frd_to_ned``."""
    roll, pitch, yaw = quat_to_euler_tuple(q)
    return np.array([roll, pitch, yaw])


@njit(cache=True)
def quat_from_axis_angle(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    n = math.sqrt(axis[0] ** 2 + axis[1] ** 2 + axis[2] ** 2)
    s = math.sin(angle_rad / 2) / n
    return np.array([math.cos(angle_rad / 2), axis[0] * s, axis[1] * s, axis[2] * s])


@njit(cache=True)
def quat_from_dcm(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's method, stable everywhere)."""
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = np.array(
            [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
        )
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = np.array(
            [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
        )
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = np.array(
            [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
        )
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = np.array(
            [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
        )
    if q[0] < 0.0:
        q = -q
    return q / math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)


def yaw_of(q_frd_to_ned: np.ndarray) -> float:
    """Heading (yaw) in radians, positive clockwise seen from above (NED)."""
    return float(quat_to_euler(np.asarray(q_frd_to_ned, dtype=float))[2])
