"""N vehicles advanced at once, vectorised over the vehicle axis, for Monte Carlo work.

Each row runs the same compiled RK4 kernel as ``sitl.plant.Plant``, so a batched vehicle
follows exactly the trajectory a single plant would; rows run in parallel threads.
"""

from __future__ import annotations

import numpy as np

from flightstack.airframe import STANDARD_GRAVITY_MPS2, Airframe
from sitl import dynamics
from sitl.clock import SimClock
from sitl.errors import InvalidInput, SimulationDiverged
from sitl.plant import check_time_step, diverged_message


class BatchedPlant:
    """``n`` vehicles of one airframe; ``states`` is an (n, STATE_SIZE) array."""

    def __init__(
        self,
        airframe: Airframe,
        n: int,
        dt_s: float = 0.001,
        states: np.ndarray | None = None,
        gravity_mps2: float = STANDARD_GRAVITY_MPS2,
        ground_effect: bool = True,
    ) -> None:
        if not isinstance(n, int) or n < 1:
            raise InvalidInput(f"number of vehicles n must be a positive integer, got {n!r}")
        self.n = n
        self.airframe = airframe
        self.clock = SimClock(check_time_step(dt_s, airframe))
        self.params = dynamics.pack_params(airframe, gravity_mps2, ground_effect=ground_effect)
        self.states = np.zeros((n, dynamics.STATE_SIZE))
        self._scratch = np.zeros((n, 5, dynamics.STATE_SIZE))
        self._status = np.zeros(n, dtype=np.int64)
        self._zeros = np.zeros((n, 3))
        self.reset(states)

    @property
    def time_s(self) -> float:
        return self.clock.time_s

    def reset(self, states: np.ndarray | None = None) -> None:
        if states is None:
            self.states[:] = 0.0
            self.states[:, dynamics.QUAT] = (1.0, 0.0, 0.0, 0.0)
        else:
            states = np.asarray(states, dtype=float)
            self._check("states", states, dynamics.STATE_SIZE)
            self.states[:] = states
            self.states[:, dynamics.QUAT] /= np.linalg.norm(states[:, dynamics.QUAT], axis=1)[
                :, None
            ]
        self.clock.reset()

    def _check(
        self, name: str, values: np.ndarray, width: int, allow_negative: bool = True
    ) -> None:
        if values.shape != (self.n, width):
            raise InvalidInput(f"{name} must have shape ({self.n}, {width}), got {values.shape}")
        bad = ~np.isfinite(values) if allow_negative else ~(np.isfinite(values) & (values >= 0))
        if bad.any():
            row, col = np.argwhere(bad)[0]
            rule = "finite" if allow_negative else "finite and >= 0"
            raise InvalidInput(f"{name}[{row}, {col}] must be {rule}, got {values[row, col]}")

    def step(
        self,
        rotor_cmds_radps: np.ndarray,
        winds_ned_mps: np.ndarray | None = None,
        forces_ext_ned_n: np.ndarray | None = None,
    ) -> None:
        cmds = np.asarray(rotor_cmds_radps, dtype=float)
        winds = self._zeros if winds_ned_mps is None else np.asarray(winds_ned_mps, dtype=float)
        forces = (
            self._zeros if forces_ext_ned_n is None else np.asarray(forces_ext_ned_n, dtype=float)
        )
        self._check("rotor_cmds_radps", cmds, dynamics.NUM_ROTORS, allow_negative=False)
        self._check("winds_ned_mps", winds, 3)
        self._check("forces_ext_ned_n", forces, 3)
        dynamics.rk4_step_batch(
            self.states,
            cmds,
            winds,
            forces,
            self.params,
            self.clock.dt_s,
            self._scratch,
            self._status,
        )
        self.clock.advance()
        if self._status.any():
            row = int(np.flatnonzero(self._status)[0])
            message = diverged_message(
                self.states[row], int(self._status[row]), self.time_s, f"rotor_cmd={cmds[row]}"
            )
            raise SimulationDiverged(f"vehicle {row}: {message}")
