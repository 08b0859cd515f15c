"""Flight controllers: each has ``update(estimate, setpoint, dt_s)`` and ``reset()``."""

from typing import Protocol

import numpy as np

from flightstack.reference import Setpoint
from flightstack.state import VehicleState


class Controller(Protocol):
    def update(self, estimate: VehicleState, setpoint: Setpoint, dt_s: float) -> np.ndarray:
        """Rotor speed commands (rad/s, PX4 motor order) for the next ``dt_s``."""
        ...

    def reset(self) -> None: ...
