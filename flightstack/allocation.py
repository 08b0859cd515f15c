"""Motor allocation: collective thrust and body torques to rotor speeds for the X frame."""

from __future__ import annotations

import numpy as np

from flightstack.airframe import Airframe


class Allocator:
    """Inverts the airframe's allocation matrix, ``[T, τ] = A ω²``, clamping to the speed limits."""

    def __init__(self, airframe: Airframe) -> None:
        self._inverse = np.linalg.inv(airframe.allocation_matrix())
        self._w2_min = airframe.rotor_speed_min_radps**2
        self._w2_max = airframe.rotor_speed_max_radps**2

    def rotor_speeds(self, thrust_n: float, torque_frd_nm: np.ndarray) -> np.ndarray:
        wrench = np.array([thrust_n, torque_frd_nm[0], torque_frd_nm[1], torque_frd_nm[2]])
        return np.sqrt(np.clip(self._inverse @ wrench, self._w2_min, self._w2_max))
