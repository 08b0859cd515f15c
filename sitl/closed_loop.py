"""Closed-loop runs in one process: plant + controller + reference + wind, returning a log.

The physics runs at the plant's step; the controller runs every ``control_period_steps``
steps and its command is held in between (zero-order hold), as on a real autopilot. What the
controller sees comes from an ``Observer``: the true state by default, or sensors and an
estimator (the controllers issue plugs those in).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Protocol

import numpy as np

from flightstack.controllers import Controller
from flightstack.reference import Reference
from flightstack.state import VehicleState
from sitl import dynamics
from sitl.errors import InvalidInput
from sitl.plant import Plant
from sitl.wind import Wind


class Observer(Protocol):
    def observe(self, plant: Plant) -> VehicleState:
        """The state estimate the controller gets, called once per physics step."""
        ...


class TrueState:
    """Give the controller the plant's true state (no sensors, no estimator)."""

    def observe(self, plant: Plant) -> VehicleState:
        return plant.state


@dataclass
class FlightLog:
    """Samples at the control rate: true state, command, reference and wind."""

    time_s: np.ndarray
    state: np.ndarray  # (T, STATE_SIZE), layout of sitl.dynamics
    rotor_cmd_radps: np.ndarray  # (T, 4)
    ref_pos_ned_m: np.ndarray  # (T, 3)
    ref_yaw_rad: np.ndarray  # (T,)
    wind_ned_mps: np.ndarray  # (T, 3)
    force_ext_ned_n: np.ndarray  # (T, 3)

    @property
    def pos_ned_m(self) -> np.ndarray:
        return self.state[:, dynamics.POS]

    @property
    def position_error_m(self) -> np.ndarray:
        return np.linalg.norm(self.pos_ned_m - self.ref_pos_ned_m, axis=1)

    def position_rmse_m(self, after_s: float = 0.0) -> float:
        window = self.time_s >= after_s
        return float(np.sqrt(np.mean(self.position_error_m[window] ** 2)))

    def save(self, path: str | Path) -> None:
        np.savez_compressed(path, **{f.name: getattr(self, f.name) for f in fields(self)})

    @classmethod
    def load(cls, path: str | Path) -> FlightLog:
        with np.load(path) as data:
            return cls(**{f.name: data[f.name] for f in fields(cls)})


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
    samples = steps // control_period_steps + 1
    log = FlightLog(
        time_s=np.zeros(samples),
        state=np.zeros((samples, dynamics.STATE_SIZE)),
        rotor_cmd_radps=np.zeros((samples, dynamics.NUM_ROTORS)),
        ref_pos_ned_m=np.zeros((samples, 3)),
        ref_yaw_rad=np.zeros(samples),
        wind_ned_mps=np.zeros((samples, 3)),
        force_ext_ned_n=np.zeros((samples, 3)),
    )
    controller.reset()
    command = np.zeros(dynamics.NUM_ROTORS)
    row = 0
    for k in range(steps):
        estimate = observer.observe(plant)
        air = wind.sample(plant.time_s, dt, plant.x[dynamics.POS], plant.x[dynamics.VEL])
        if k % control_period_steps == 0:
            setpoint = reference(plant.time_s)
            command = controller.update(estimate, setpoint, control_dt)
            log.time_s[row] = plant.time_s
            log.state[row] = plant.x
            log.rotor_cmd_radps[row] = command
            log.ref_pos_ned_m[row] = setpoint.pos_ned_m
            log.ref_yaw_rad[row] = setpoint.yaw_rad
            log.wind_ned_mps[row] = air.velocity_ned_mps
            log.force_ext_ned_n[row] = air.force_ned_n
            row += 1
        plant.step(command, air.velocity_ned_mps, air.force_ned_n)
    return _trimmed(log, row)


def _trimmed(log: FlightLog, rows: int) -> FlightLog:
    return FlightLog(**{f.name: getattr(log, f.name)[:rows] for f in fields(log)})
