"""Controller evaluation in one process: the thesis's scenarios, seeded runs and their scores.

A ``Scenario`` fixes the reference, the wind and the GNSS grade; a ``Contender`` pairs a
controller with the estimator that feeds it (None: the true state). ``run`` flies one
contender through one scenario for one seed; ``score`` turns the log into the metrics of
``flightstack.metrics``, computed identically for everyone.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from flightstack import metrics
from flightstack.airframe import Airframe
from flightstack.controllers import Controller
from flightstack.estimation import ChannelKalman, Ekf, RawMeasurements, StateEstimator
from flightstack.frames import quat_to_euler
from flightstack.reference import BowTie, Helix, Reference, Step
from flightstack.state import VehicleState
from sitl import dynamics
from sitl.closed_loop import FlightLog, Observer, SensorObserver, run_closed_loop
from sitl.plant import Plant
from sitl.sensors import GpsNoise, SensorSuite
from sitl.wind import Wind

ALT_M = 5.0
HELIX = Helix((-3.0, 0.0, -ALT_M), radius_m=3.0, period_s=20.0, climb_rate_mps=0.2, start_s=0.0)
BOWTIE = BowTie((0.0, 0.0, -ALT_M), half_length_m=4.0, half_width_m=3.0, period_s=24.0)
STEP_END_NED_M = (1.0, 1.0, -ALT_M - 1.0)
# A 5 % band: the textbook 2 % of this 1 m step (2 cm) lies inside the RTK GNSS error, so no
# controller flying on an estimate could ever settle into it.
SETTLING_BAND = 0.05


@dataclass(frozen=True)
class Scenario:
    name: str
    reference: Reference
    duration_s: float
    wind_speed_mps: float = 0.0
    turbulence: bool = False
    gust: bool = False
    gnss: str = "rtk"  # "rtk" or "standard"
    score_after_s: float = 5.0  # leave out the start-up transient
    step: tuple[tuple[float, float, float], tuple[float, float, float], float] | None = None

    @property
    def start_ned_m(self) -> np.ndarray:
        return self.reference(0.0).pos_ned_m


def _step_scenario() -> Scenario:
    start = (0.0, 0.0, -ALT_M)
    step = Step(start, STEP_END_NED_M, step_s=2.0)
    return Scenario("step", step, 12.0, score_after_s=2.0, step=(start, STEP_END_NED_M, 2.0))


THESIS_SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        _step_scenario(),
        Scenario("helix_calm", HELIX, 40.0),
        Scenario("helix_gust", HELIX, 40.0, gust=True),
        Scenario("helix_wind", HELIX, 40.0, wind_speed_mps=5.0, turbulence=True),
        Scenario("bowtie_wind", BOWTIE, 48.0, wind_speed_mps=5.0, turbulence=True),
        Scenario(
            "helix_wind_gnss", HELIX, 40.0, wind_speed_mps=5.0, turbulence=True, gnss="standard"
        ),
    )
}

EstimatorFactory = Callable[[Airframe, SensorSuite, VehicleState], StateEstimator]


def navigation_filter(airframe: Airframe, sensors: SensorSuite, initial: VehicleState) -> Ekf:
    """The product's error-state EKF, initialising itself from the first readings."""
    return Ekf(sensors.home, sensors.mag.field_ned_ga)


def raw_measurements(
    airframe: Airframe, sensors: SensorSuite, initial: VehicleState
) -> RawMeasurements:
    """No filter: the state straight from the latest samples (the thesis's "without KF")."""
    return RawMeasurements(sensors.home, sensors.mag.field_ned_ga)


def channel_kalman(
    airframe: Airframe, sensors: SensorSuite, initial: VehicleState
) -> ChannelKalman:
    """The thesis's per-channel attitude Kalman filters (4.59) on the raw measurements."""
    return ChannelKalman(
        airframe,
        dt_s=1.0 / sensors.imu.rate_hz,
        home=sensors.home,
        field_ned_ga=sensors.mag.field_ned_ga,
    )


@dataclass(frozen=True)
class Contender:
    """A controller and what feeds it: an estimator on the sensors, or (None) the truth."""

    name: str
    controller: Callable[[Airframe], Controller]
    estimator: EstimatorFactory | None


def initial_hover(airframe: Airframe, pos_ned_m: np.ndarray) -> np.ndarray:
    return dynamics.hover_state(airframe, tuple(pos_ned_m))


def run(
    scenario: Scenario,
    contender: Contender,
    airframe: Airframe,
    seed: int,
    wind_from_deg: float = 270.0,
) -> FlightLog:
    """Fly one contender through one scenario, starting in hover at the reference's start."""
    wind_rng, sensor_rng = np.random.default_rng(seed).spawn(2)
    wind = Wind.from_config(
        scenario.wind_speed_mps,
        wind_from_deg,
        turbulence=scenario.turbulence,
        gust=scenario.gust,
        rng=wind_rng,
    )
    x0 = initial_hover(airframe, scenario.start_ned_m)
    plant = Plant(airframe, dt_s=0.001, state=x0)
    observer: Observer | None = None
    if contender.estimator is not None:
        gnss = GpsNoise.rtk() if scenario.gnss == "rtk" else GpsNoise.standard()
        sensors = SensorSuite(sensor_rng, gps_noise=gnss)
        observer = SensorObserver(sensors, contender.estimator(airframe, sensors, plant.state))
    controller = contender.controller(airframe)
    return run_closed_loop(
        plant, controller, scenario.reference, scenario.duration_s, wind, 4, observer
    )


def attitude_errors(log: FlightLog) -> tuple[np.ndarray, np.ndarray]:
    """Angle (rad) between flown and target attitude, and the Z-Y-X Euler differences (rad)."""
    dots = np.abs(np.sum(log.q_frd_to_ned * log.target_q_frd_to_ned, axis=1))
    angle = 2.0 * np.arccos(np.clip(dots, 0.0, 1.0))
    flown = np.array([quat_to_euler(q) for q in log.q_frd_to_ned])
    target = np.array([quat_to_euler(q) for q in log.target_q_frd_to_ned])
    euler = np.remainder(flown - target + math.pi, 2 * math.pi) - math.pi
    return angle, euler


def score(log: FlightLog, scenario: Scenario, airframe: Airframe) -> dict[str, float]:
    w = log.window(scenario.score_after_s)
    t, cmd = log.time_s[w], log.rotor_cmd_radps[w]
    error = log.pos_ned_m[w] - log.ref_pos_ned_m[w]
    angle, euler = attitude_errors(log)
    result = {
        "pos_rmse_m": metrics.rmse(error),
        "pos_max_m": metrics.max_abs(error),
        "att_rmse_deg": math.degrees(metrics.rmse(angle[w])),
        "roll_rmse_rad": metrics.rmse(euler[w, 0]),
        "pitch_rmse_rad": metrics.rmse(euler[w, 1]),
        "yaw_rmse_rad": metrics.rmse(euler[w, 2]),
        "chattering": metrics.chattering_index(
            t, cmd, airframe.rotor_speed_min_radps, airframe.rotor_speed_max_radps
        ),
        "hf_share": metrics.high_frequency_share(t, cmd),
        "effort": metrics.effort_s(t, cmd, airframe.rotor_speed_max_radps),
    }
    if scenario.step is not None:
        start, end, step_s = scenario.step
        settle, overshoot = [], []
        for axis in range(3):
            if end[axis] == start[axis]:
                continue
            y = log.pos_ned_m[:, axis]
            settle.append(
                metrics.settling_time_s(
                    log.time_s, y, start[axis], end[axis], step_s, SETTLING_BAND
                )
            )
            after = log.time_s >= step_s
            overshoot.append(
                metrics.overshoot_pct(log.time_s[after], y[after], start[axis], end[axis])
            )
        result["settling_s"] = max(settle)
        result["overshoot_pct"] = max(overshoot)
    return {k: float(v) for k, v in result.items()}
