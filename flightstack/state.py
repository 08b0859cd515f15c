"""Rigid-body state of the vehicle, as the plant holds it and an estimator reports it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def _vec(n: int) -> np.ndarray:
    return np.zeros(n)


def _identity_quaternion() -> np.ndarray:
    return np.array([1.0, 0.0, 0.0, 0.0])


@dataclass
class VehicleState:
    """Position and velocity in the local NED frame, attitude and body rates in FRD.

    ``q_frd_to_ned`` is a Hamilton unit quaternion ``[w, x, y, z]`` that rotates body
    (FRD) vectors into the world (NED) frame.
    """

    pos_ned_m: np.ndarray = field(default_factory=lambda: _vec(3))
    vel_ned_mps: np.ndarray = field(default_factory=lambda: _vec(3))
    q_frd_to_ned: np.ndarray = field(default_factory=_identity_quaternion)
    omega_frd_radps: np.ndarray = field(default_factory=lambda: _vec(3))

    def copy(self) -> VehicleState:
        return VehicleState(
            self.pos_ned_m.copy(),
            self.vel_ned_mps.copy(),
            self.q_frd_to_ned.copy(),
            self.omega_frd_radps.copy(),
        )
