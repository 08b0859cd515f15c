"""Geometry every controller shares: desired attitude from a force, tilt limits, attitude error."""

from __future__ import annotations

import math

import numpy as np

from flightstack.airframe import STANDARD_GRAVITY_MPS2
from flightstack.frames import quat_conjugate, quat_from_dcm, quat_multiply

GRAVITY_NED = np.array([0.0, 0.0, STANDARD_GRAVITY_MPS2])


def desired_attitude(force_ned_n: np.ndarray, yaw_rad: float) -> np.ndarray:
    """The attitude whose thrust axis (body -z) points along ``force_ned_n``, at ``yaw_rad``.

    This is the corrected reading of the thesis's 4.5–4.7: the body z axis is opposite the
    desired force, and the heading is as close to ``yaw_rad`` as that tilt allows.
    """
    fx, fy, fz = force_ned_n
    norm = math.sqrt(fx * fx + fy * fy + fz * fz)
    b3 = (-fx / norm, -fy / norm, -fz / norm)
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    # b2 = b3 × heading, heading = (c, s, 0); b1 = b2 × b3 (written out: this runs at 250 Hz).
    b2 = (-b3[2] * s, b3[2] * c, b3[0] * s - b3[1] * c)
    n2 = math.sqrt(b2[0] ** 2 + b2[1] ** 2 + b2[2] ** 2)
    b2 = (b2[0] / n2, b2[1] / n2, b2[2] / n2)
    b1 = (
        b2[1] * b3[2] - b2[2] * b3[1],
        b2[2] * b3[0] - b2[0] * b3[2],
        b2[0] * b3[1] - b2[1] * b3[0],
    )
    rotation = np.array([[b1[0], b2[0], b3[0]], [b1[1], b2[1], b3[1]], [b1[2], b2[2], b3[2]]])
    return quat_from_dcm(rotation)


def limit_tilt(acc_ned_mps2: np.ndarray, max_tilt_rad: float) -> np.ndarray:
    """Clip a commanded acceleration so the thrust vector tilts at most ``max_tilt_rad``
    and the vehicle is never asked to fall faster than 0.8 g."""
    acc = acc_ned_mps2.copy()
    acc[2] = min(acc[2], 0.8 * STANDARD_GRAVITY_MPS2)
    lift = STANDARD_GRAVITY_MPS2 - acc[2]
    horizontal = math.hypot(acc[0], acc[1])
    limit = lift * math.tan(max_tilt_rad)
    if horizontal > limit:
        acc[:2] *= limit / horizontal
    return acc


def attitude_error_frd(q_frd_to_ned: np.ndarray, q_target: np.ndarray) -> np.ndarray:
    """Rotation vector (small-angle) from the current to the target attitude, in body axes."""
    q_err = quat_multiply(quat_conjugate(q_frd_to_ned), q_target)
    return 2.0 * math.copysign(1.0, q_err[0]) * q_err[1:]
