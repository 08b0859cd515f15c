"""A plain cascaded PD controller: the placeholder flight controller of the foundation.

Position PD with acceleration feed-forward gives a desired force; the desired attitude
points the thrust axis along it with the reference heading; a quaternion-error PD gives
body torques; the allocator turns thrust and torques into rotor speeds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightstack.airframe import STANDARD_GRAVITY_MPS2, Airframe
from flightstack.allocation import Allocator
from flightstack.frames import quat_conjugate, quat_from_dcm, quat_multiply, quat_to_dcm
from flightstack.reference import Setpoint
from flightstack.state import VehicleState


@dataclass(frozen=True)
class PdGains:
    pos_p: tuple[float, float, float] = (2.0, 2.0, 4.0)  # 1/s²
    pos_d: tuple[float, float, float] = (2.5, 2.5, 4.0)  # 1/s
    att_p: float = 60.0  # 1/s²  (scaled by inertia)
    att_d: float = 12.0  # 1/s
    max_tilt_rad: float = math.radians(35.0)


def desired_attitude(force_ned_n: np.ndarray, yaw_rad: float) -> np.ndarray:
    """The attitude whose thrust axis (body -z) points along ``force_ned_n``, at ``yaw_rad``."""
    b3 = -force_ned_n / np.linalg.norm(force_ned_n)
    heading = np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
    b2 = np.cross(b3, heading)
    b2 /= np.linalg.norm(b2)
    b1 = np.cross(b2, b3)
    return quat_from_dcm(np.column_stack((b1, b2, b3)))


class PdController:
    def __init__(self, airframe: Airframe, gains: PdGains | None = None) -> None:
        self.airframe = airframe
        self.gains = gains or PdGains()
        self.allocator = Allocator(airframe)
        self._inertia = np.array(airframe.inertia_kgm2)

    def reset(self) -> None:
        """The controller keeps no state."""

    def update(self, estimate: VehicleState, setpoint: Setpoint, dt_s: float) -> np.ndarray:
        g = self.gains
        acc = (
            setpoint.acc_ned_mps2
            + np.array(g.pos_p) * (setpoint.pos_ned_m - estimate.pos_ned_m)
            + np.array(g.pos_d) * (setpoint.vel_ned_mps - estimate.vel_ned_mps)
        )
        acc[2] = min(acc[2], 0.8 * STANDARD_GRAVITY_MPS2)  # never ask to fall faster than 0.2 g
        lift = STANDARD_GRAVITY_MPS2 - acc[2]
        horizontal = math.hypot(acc[0], acc[1])
        limit = lift * math.tan(g.max_tilt_rad)
        if horizontal > limit:
            acc[:2] *= limit / horizontal
        force = self.airframe.mass_kg * (acc - np.array([0.0, 0.0, STANDARD_GRAVITY_MPS2]))

        q = estimate.q_frd_to_ned
        q_d = desired_attitude(force, setpoint.yaw_rad)
        thrust = float(-force @ quat_to_dcm(q)[:, 2])
        q_err = quat_multiply(quat_conjugate(q), q_d)
        err_frd = 2.0 * math.copysign(1.0, q_err[0]) * q_err[1:]
        torque = self._inertia * (g.att_p * err_frd - g.att_d * estimate.omega_frd_radps)
        return self.allocator.rotor_speeds(max(thrust, 0.0), torque)
