"""A plain cascaded PD controller: the simplest member of the controller family.

Position PD with acceleration feed-forward gives a desired force; the desired attitude
points the thrust axis along it with the reference heading; a quaternion-error PD gives
body torques.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightstack.airframe import Airframe
from flightstack.allocation import Allocator
from flightstack.controllers import AttitudeTarget, Cascade, Wrench
from flightstack.controllers.geometry import (
    GRAVITY_NED,
    attitude_error_frd,
    desired_attitude,
    limit_tilt,
)
from flightstack.frames import quat_to_dcm
from flightstack.reference import Setpoint
from flightstack.state import VehicleState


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
