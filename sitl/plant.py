"""The quadrotor plant: one vehicle's state, advanced by fixed RK4 steps of the dynamics."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flightstack.airframe import STANDARD_GRAVITY_MPS2, Airframe
from flightstack.state import VehicleState
from sitl import dynamics
from sitl.clock import SimClock
from sitl.errors import InvalidInput, SimulationDiverged

_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False


def max_time_step_s(airframe: Airframe) -> float:
    """The largest step accepted: the fastest motor time constant, so RK4 stays accurate."""
    return min(airframe.motor_time_constant_up_s, airframe.motor_time_constant_down_s)


@njit(cache=True)
def _first_bad(values, allow_negative):
    """Index of the first non-finite (or negative, unless allowed) value, or -1."""
    for i in range(values.shape[0]):
        v = values[i]
        if not math.isfinite(v) or (v < 0.0 and not allow_negative):
            return i
    return -1


@njit(cache=True)
def _inputs_ok(cmd, wind, force):
    return _first_bad(cmd, False) < 0 and _first_bad(wind, True) < 0 and _first_bad(force, True) < 0


@njit(cache=True)
def _checked_steps(x, cmd, wind, force, params, dt, steps, scratch, imu_sums):
    """``dynamics.rk4_steps`` if the inputs pass ``_inputs_ok`` (one compiled call for the
    control period), else -1 with nothing done."""
    if not _inputs_ok(cmd, wind, force):
        return -1
    return dynamics.rk4_steps(x, cmd, wind, force, params, dt, steps, scratch, imu_sums)


def check_vector(name: str, values: np.ndarray, size: int, allow_negative: bool = True) -> None:
    """Raise ``InvalidInput`` naming ``name`` unless ``values`` is ``size`` finite floats."""
    if values.shape != (size,):
        raise InvalidInput(f"{name} must have shape ({size},), got {values.shape}")
    bad = _first_bad(values, allow_negative)
    if bad >= 0:
        rule = "finite" if allow_negative else "finite and >= 0"
        raise InvalidInput(f"{name}[{bad}] must be {rule}, got {values[bad]}")


def check_time_step(dt_s: float, airframe: Airframe) -> float:
    limit = max_time_step_s(airframe)
    if not (isinstance(dt_s, int | float) and math.isfinite(dt_s) and 0.0 < dt_s <= limit):
        raise InvalidInput(
            f"time step dt_s must be in (0, {limit}] s for airframe '{airframe.name}' "
            f"(its fastest motor time constant), got {dt_s!r}"
        )
    return float(dt_s)


def diverged_message(x: np.ndarray, bad: int, time_s: float, inputs: str) -> str:
    name = dynamics.STATE_NAMES[bad - 1]
    return (
        f"state component '{name}' became {x[bad - 1]} at t={time_s:.6f} s "
        f"after a step with {inputs}"
    )


class Plant:
    """One quadrotor in simulation: ``step`` advances it by ``dt_s`` with inputs held.

    Rotor speed commands (rad/s, PX4 motor order) must be finite and non-negative; commands
    above the airframe's speed limit are clamped there (the motors saturate). Wind (m/s, NED)
    acts through airspeed in the drag model; ``force_ext_ned_n`` is an extra force on the
    centre of mass (the thesis gust 4.60).
    """

    def __init__(
        self,
        airframe: Airframe,
        dt_s: float = 0.001,
        state: np.ndarray | None = None,
        gravity_mps2: float = STANDARD_GRAVITY_MPS2,
        ground_effect: bool = True,
    ) -> None:
        self.airframe = airframe
        self.clock = SimClock(check_time_step(dt_s, airframe))
        self.params = dynamics.pack_params(airframe, gravity_mps2, ground_effect=ground_effect)
        self._scratch = np.zeros((5, dynamics.STATE_SIZE))
        self._x = np.zeros(dynamics.STATE_SIZE)
        self._inputs = (np.zeros(dynamics.NUM_ROTORS), _ZERO3, _ZERO3)
        x = self._x
        self._view = VehicleState(x[dynamics.POS], x[dynamics.VEL], x[dynamics.QUAT],
                                  x[dynamics.OMEGA])  # fmt: skip
        self.reset(state)

    @property
    def dt_s(self) -> float:
        return self.clock.dt_s

    @property
    def time_s(self) -> float:
        clock = self.clock  # ``clock.time_s``, without a second property call (read often)
        return clock.steps * clock.dt_s

    @property
    def x(self) -> np.ndarray:
        """A copy of the flat state vector (layout in ``sitl.dynamics``)."""
        return self._x.copy()

    @property
    def state(self) -> VehicleState:
        x = self._x
        return VehicleState(
            x[dynamics.POS].copy(),
            x[dynamics.VEL].copy(),
            x[dynamics.QUAT].copy(),
            x[dynamics.OMEGA].copy(),
        )

    @property
    def state_view(self) -> VehicleState:
        """The state as views of the plant's own vector, without copies: it changes with
        every step, so only for a reader that is done with it before the next one."""
        return self._view

    @property
    def rotor_speeds_radps(self) -> np.ndarray:
        return self._x[dynamics.ROTORS].copy()

    def reset(self, state: np.ndarray | None = None) -> None:
        """Start again at ``state`` (default: at rest on the ground, rotors stopped)."""
        if state is None:
            state = np.zeros(dynamics.STATE_SIZE)
            state[dynamics.QUAT] = (1.0, 0.0, 0.0, 0.0)
        state = np.asarray(state, dtype=float)
        check_vector("state", state, dynamics.STATE_SIZE)
        norm = np.linalg.norm(state[dynamics.QUAT])
        if not norm > 0.0:
            raise InvalidInput("state quaternion must not be zero")
        self._x[:] = state
        self._x[dynamics.QUAT] /= norm
        self._vel_before_step: np.ndarray | None = None
        self.clock.reset()

    def step(
        self,
        rotor_cmd_radps: np.ndarray,
        wind_ned_mps: np.ndarray | None = None,
        force_ext_ned_n: np.ndarray | None = None,
    ) -> None:
        cmd = np.asarray(rotor_cmd_radps, dtype=float)
        wind = _ZERO3 if wind_ned_mps is None else np.asarray(wind_ned_mps, dtype=float)
        force = _ZERO3 if force_ext_ned_n is None else np.asarray(force_ext_ned_n, dtype=float)
        shapes_ok = cmd.shape == (dynamics.NUM_ROTORS,) and wind.shape == force.shape == (3,)
        if not (shapes_ok and _inputs_ok(cmd, wind, force)):
            check_vector("rotor_cmd_radps", cmd, dynamics.NUM_ROTORS, allow_negative=False)
            check_vector("wind_ned_mps", wind, 3)
            check_vector("force_ext_ned_n", force, 3)
        self._vel_before_step = self._x[dynamics.VEL].copy()
        bad = dynamics.rk4_step(self._x, cmd, wind, force, self.params, self.dt_s, self._scratch)
        self._finish_steps(1, bad, cmd, wind, force)

    def step_many(
        self,
        steps: int,
        rotor_cmd_radps: np.ndarray,
        wind_ned_mps: np.ndarray,
        force_ext_ned_n: np.ndarray,
        imu_sums: np.ndarray,
    ) -> None:
        """``steps`` steps with the inputs held (one compiled call), adding each step's
        specific force and body rate (FRD) into ``imu_sums`` (6,) for an IMU to average."""
        cmd = np.asarray(rotor_cmd_radps, dtype=float)
        wind = np.asarray(wind_ned_mps, dtype=float)
        force = np.asarray(force_ext_ned_n, dtype=float)
        bad = -1
        if cmd.shape == (dynamics.NUM_ROTORS,) and wind.shape == force.shape == (3,):
            bad = _checked_steps(
                self._x, cmd, wind, force, self.params, self.dt_s, steps, self._scratch, imu_sums
            )
        if bad < 0:  # refused: say which input is wrong
            check_vector("rotor_cmd_radps", cmd, dynamics.NUM_ROTORS, allow_negative=False)
            check_vector("wind_ned_mps", wind, 3)
            check_vector("force_ext_ned_n", force, 3)
        self._vel_before_step = None
        self._finish_steps(steps, bad, cmd, wind, force)

    def _finish_steps(
        self, steps: int, bad: int, cmd: np.ndarray, wind: np.ndarray, force: np.ndarray
    ) -> None:
        self.clock.advance(steps)
        self._inputs = (cmd, wind, force)
        if bad:
            raise SimulationDiverged(
                diverged_message(
                    self._x, bad, self.time_s, f"rotor_cmd_radps={cmd}, wind={wind}, force={force}"
                )
            )

    def state_derivative(self) -> np.ndarray:
        """ẋ at the current state under the last step's inputs."""
        dx = np.zeros(dynamics.STATE_SIZE)
        dynamics.derivative(self._x, *self._inputs, self.params, dx)
        return dx

    @property
    def specific_force_frd_mps2(self) -> np.ndarray:
        """What an ideal accelerometer reads (m/s², FRD): about (0, 0, -g) at rest.

        After a step it is the step's mean acceleration (Δv / dt, as an IMU's delta-velocity
        integrates it), so impulses such as a touchdown are felt; before the first step it
        is the instantaneous one.
        """
        if self._vel_before_step is None:
            return dynamics.specific_force_frd(self._x, self.state_derivative(), self.params)
        dx = np.zeros(dynamics.STATE_SIZE)
        dx[dynamics.VEL] = (self._x[dynamics.VEL] - self._vel_before_step) / self.dt_s
        return dynamics.specific_force_frd(self._x, dx, self.params)
