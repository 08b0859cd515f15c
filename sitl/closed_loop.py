"""Closed-loop runs in one process: plant + controller + reference + wind, returning a log.

The physics runs at the plant's step; the controller runs every ``control_period_steps``
steps and its command is held in between (zero-order hold), as on a real autopilot. What the
controller sees comes from an ``Observer``: the true state (``TrueState``), or the vehicle's
sensors feeding a state estimator (``SensorObserver``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Protocol

import numpy as np

from flightstack.controllers import Controller
from flightstack.estimation import StateEstimator
from flightstack.reference import Reference
from flightstack.state import VehicleState
from sitl import dynamics
from sitl.errors import InvalidInput
from sitl.plant import Plant
from sitl.sensors import SensorSuite
from sitl.wind import Wind

ESTIMATE_SIZE = 13  # pos, vel, quaternion, body rates


class Observer(Protocol):
    def observe(self, plant: Plant) -> VehicleState:
        """The state estimate the controller gets, called once per physics step."""
        ...


class TrueState:
    """Give the controller the plant's true state (no sensors, no estimator)."""

    def observe(self, plant: Plant) -> VehicleState:
        return plant.state


class SensorObserver:
    """Sample the vehicle's sensors every physics step and feed them to an estimator."""

    def __init__(self, sensors: SensorSuite, estimator: StateEstimator) -> None:
        self.sensors = sensors
        self.estimator = estimator

    def observe(self, plant: Plant) -> VehicleState:
        readings = self.sensors.sample(plant.time_s, plant.state, plant.specific_force_frd_mps2)
        self.estimator.update(readings)
        return self.estimator.state


def _flat(state: VehicleState) -> np.ndarray:
    return np.concatenate(
        (state.pos_ned_m, state.vel_ned_mps, state.q_frd_to_ned, state.omega_frd_radps)
    )


@dataclass
class FlightLog:
    """Samples at the control rate: true state, estimate, commands, reference and wind."""

    time_s: np.ndarray
    state: np.ndarray  # (T, STATE_SIZE), layout of sitl.dynamics
    estimate: np.ndarray  # (T, 13): pos, vel, q, omega as the controller saw them
    rotor_cmd_radps: np.ndarray  # (T, 4)
    target_q_frd_to_ned: np.ndarray  # (T, 4): the attitude the position loop asked for
    ref_pos_ned_m: np.ndarray  # (T, 3)
    ref_yaw_rad: np.ndarray  # (T,)
    wind_ned_mps: np.ndarray  # (T, 3)
    force_ext_ned_n: np.ndarray  # (T, 3)
    diagnostics: dict[str, np.ndarray] = field(default_factory=dict)  # controller internals

    @property
    def pos_ned_m(self) -> np.ndarray:
        return self.state[:, dynamics.POS]

    @property
    def q_frd_to_ned(self) -> np.ndarray:
        return self.state[:, dynamics.QUAT]

    @property
    def position_error_m(self) -> np.ndarray:
        return np.linalg.norm(self.pos_ned_m - self.ref_pos_ned_m, axis=1)

    def window(self, after_s: float) -> np.ndarray:
        return self.time_s >= after_s

    def position_rmse_m(self, after_s: float = 0.0) -> float:
        return float(np.sqrt(np.mean(self.position_error_m[self.window(after_s)] ** 2)))

    def save(self, path: str | Path) -> None:
        arrays = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "diagnostics"}
        arrays.update({f"diag_{k}": v for k, v in self.diagnostics.items()})
        np.savez_compressed(path, **arrays)

    @classmethod
    def load(cls, path: str | Path) -> FlightLog:
        with np.load(path) as data:
            names = [f.name for f in fields(cls) if f.name != "diagnostics"]
            diagnostics = {k[5:]: data[k] for k in data.files if k.startswith("diag_")}
            return cls(**{n: data[n] for n in names}, diagnostics=diagnostics)


def run_closed_loop(
    plant: Plant,
    controller: Controller,
    reference: Reference,
    duration_s: float,
    wind: Wind | None = None,
    control_period_steps: int = 4,
    observer: Observer | None = None,
) -> FlightLog:
    """Fly ``controller`` after ``reference`` for ``duration_s`` of simulation time."""
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise InvalidInput(f"duration_s must be finite and > 0, got {duration_s!r}")
    if not (isinstance(control_period_steps, int) and control_period_steps >= 1):
        raise InvalidInput(
            f"control_period_steps must be an integer >= 1, got {control_period_steps!r}"
        )
    wind = wind or Wind.calm()
    observer = observer or TrueState()
    dt = plant.dt_s
    control_dt = dt * control_period_steps
    steps = round(duration_s / dt)
    rows = steps // control_period_steps + 1
    log = FlightLog(
        time_s=np.zeros(rows),
        state=np.zeros((rows, dynamics.STATE_SIZE)),
        estimate=np.zeros((rows, ESTIMATE_SIZE)),
        rotor_cmd_radps=np.zeros((rows, dynamics.NUM_ROTORS)),
        target_q_frd_to_ned=np.zeros((rows, 4)),
        ref_pos_ned_m=np.zeros((rows, 3)),
        ref_yaw_rad=np.zeros(rows),
        wind_ned_mps=np.zeros((rows, 3)),
        force_ext_ned_n=np.zeros((rows, 3)),
    )
    diagnostics: dict[str, list[np.ndarray]] = {}
    controller.reset()
    command = np.zeros(dynamics.NUM_ROTORS)
    row = 0
    for k in range(steps):
        estimate = observer.observe(plant)
        air = wind.sample(plant.time_s, dt, plant.x[dynamics.POS], plant.x[dynamics.VEL])
        if k % control_period_steps == 0:
            setpoint = reference(plant.time_s)
            command = controller.update(estimate, setpoint, control_dt)
            target = getattr(controller, "target", None)
            log.time_s[row] = plant.time_s
            log.state[row] = plant.x
            log.estimate[row] = _flat(estimate)
            log.rotor_cmd_radps[row] = command
            log.target_q_frd_to_ned[row] = (1, 0, 0, 0) if target is None else target.q_frd_to_ned
            log.ref_pos_ned_m[row] = setpoint.pos_ned_m
            log.ref_yaw_rad[row] = setpoint.yaw_rad
            log.wind_ned_mps[row] = air.velocity_ned_mps
            log.force_ext_ned_n[row] = air.force_ned_n
            for name, value in getattr(controller, "diagnostics", {}).items():
                diagnostics.setdefault(name, []).append(np.atleast_1d(np.asarray(value, float)))
            row += 1
        plant.step(command, air.velocity_ned_mps, air.force_ned_n)
    log.diagnostics = {k: np.array(v) for k, v in diagnostics.items() if len(v) == row}
    return _trimmed(log, row)


def _trimmed(log: FlightLog, rows: int) -> FlightLog:
    arrays = {f.name: getattr(log, f.name)[:rows] for f in fields(log) if f.name != "diagnostics"}
    return FlightLog(**arrays, diagnostics=log.diagnostics)
