"""A plain cascaded PD controller: the simplest member of the controller family.

Position PD with acceleration feed-forward gives a desired force; the desired attitude
points the thrust axis along it with the reference heading (``desired_attitude``); a
quaternion-error PD gives body torques.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightstack.airframe import STANDARD_GRAVITY_MPS2, Airframe
from flightstack.allocation import Allocator
from flightstack.controllers import AttitudeTarget, Cascade, Wrench
from flightstack.frames import quat_conjugate, quat_from_dcm, quat_multiply, quat_to_dcm
from flightstack.reference import Setpoint
from flightstack.state import VehicleState

GRAVITY_NED = np.array([0.0, 0.0, STANDARD_GRAVITY_MPS2])


def desired_attitude(force_ned_n: np.ndarray, yaw_rad: float) -> np.ndarray:
    """The attitude whose thrust axis (body -z) points along ``force_ned_n``, at ``yaw_rad``.

    This is the corrected reading of the thesis's 4.5–4.7: the body z axis is opposite the
    desired force, and the heading is as close to ``yaw_rad`` as that tilt allows.
    """
    b3 = -force_ned_n / np.linalg.norm(force_ned_n)
    heading = np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
    b2 = np.cross(b3, heading)
    b2 /= np.linalg.norm(b2)
    b1 = np.cross(b2, b3)
    return quat_from_dcm(np.column_stack((b1, b2, b3)))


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


@dataclass(frozen=True)
class PdGains:
    pos_p: tuple[float, float, float] = (2.0, 2.0, 4.0)  # 1/s²
    pos_d: tuple[float, float, float] = (2.5, 2.5, 4.0)  # 1/s
    att_p: float = 60.0  # 1/s²  (scaled by inertia)
    att_d: float = 12.0  # 1/s
    max_tilt_rad: float = math.radians(35.0)


class PdPosition:
    def __init__(self, airframe: Airframe, gains: PdGains | None = None) -> None:
        self.mass_kg = airframe.mass_kg
        self.gains = gains or PdGains()

    def reset(self) -> None:
        """Stateless."""

    def update(self, estimate: VehicleState, setpoint: Setpoint, dt_s: float) -> AttitudeTarget:
        g = self.gains
        acc = (
            setpoint.acc_ned_mps2
            + np.array(g.pos_p) * (setpoint.pos_ned_m - estimate.pos_ned_m)
            + np.array(g.pos_d) * (setpoint.vel_ned_mps - estimate.vel_ned_mps)
        )
        force = self.mass_kg * (limit_tilt(acc, g.max_tilt_rad) - GRAVITY_NED)
        body_z = quat_to_dcm(estimate.q_frd_to_ned)[:, 2]
        thrust = max(float(-force @ body_z), 0.0)  # what the current tilt can deliver
        return AttitudeTarget(desired_attitude(force, setpoint.yaw_rad), thrust)


class PdAttitude:
    def __init__(self, airframe: Airframe, gains: PdGains | None = None) -> None:
        self.inertia = np.array(airframe.inertia_kgm2)
        self.gains = gains or PdGains()

    def reset(self) -> None:
        """Stateless."""

    def update(self, estimate: VehicleState, target: AttitudeTarget, dt_s: float) -> Wrench:
        g = self.gains
        error = attitude_error_frd(estimate.q_frd_to_ned, target.q_frd_to_ned)
        rate_error = target.body_rate_frd_radps - estimate.omega_frd_radps
        return Wrench(target.thrust_n, self.inertia * (g.att_p * error + g.att_d * rate_error))


def pd_controller(airframe: Airframe, gains: PdGains | None = None) -> Cascade:
    """The PD position and attitude loops with the airframe's allocator."""
    return Cascade(
        PdPosition(airframe, gains),
        PdAttitude(airframe, gains),
        Allocator(airframe),
        airframe.hover_rotor_speed_radps,
    )
