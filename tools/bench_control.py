"""Cost of one full control step: estimator update + ASMC position + attitude (with the fuzzy
gain adaptation) + allocation, on readings recorded from a real closed-loop flight.

    python tools/bench_control.py [--steps N]

The last line is one JSON object with ``step_us_median`` and ``step_us_p99``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from flightstack.airframe import load_airframe
from flightstack.controllers.sliding_mode import asmc_controller
from flightstack.estimation import Ekf
from flightstack.measurements import SensorReadings
from flightstack.reference import Setpoint
from sitl.evaluation import HELIX, initial_hover
from sitl.plant import Plant
from sitl.sensors import GpsNoise, SensorSuite

CONTROL_PERIOD_STEPS = 4  # 250 Hz control on the 1 kHz plant


def record(steps: int, seed: int = 0) -> tuple[list[list[SensorReadings]], list[Setpoint]]:
    """Sensor readings between control ticks and the setpoint at each tick, from a flight."""
    airframe = load_airframe("iris")
    plant = Plant(airframe, state=initial_hover(airframe, HELIX(0.0).pos_ned_m))
    sensors = SensorSuite(np.random.default_rng(seed), gps_noise=GpsNoise.rtk())
    controller = asmc_controller(airframe)
    ekf = Ekf(sensors.home, sensors.mag.field_ned_ga)
    readings, setpoints = [], []
    command = np.full(4, airframe.hover_rotor_speed_radps)
    for _ in range(steps):
        batch = []
        for _ in range(CONTROL_PERIOD_STEPS):
            r = sensors.sample(plant.time_s, plant.state, plant.specific_force_frd_mps2)
            ekf.update(r)
            batch.append(r)
            plant.step(command)
        setpoint = HELIX(plant.time_s)
        command = controller.update(ekf.state, setpoint, CONTROL_PERIOD_STEPS * plant.dt_s)
        readings.append(batch)
        setpoints.append(setpoint)
    return readings, setpoints


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="control steps to time")
    args = parser.parse_args(argv)
    if args.steps < 10:
        parser.error("--steps must be >= 10")
    readings, setpoints = record(args.steps)
    airframe = load_airframe("iris")
    controller = asmc_controller(airframe)
    ekf = Ekf()
    dt = CONTROL_PERIOD_STEPS * 0.001
    timings = np.empty(args.steps)
    for k, (batch, setpoint) in enumerate(zip(readings, setpoints, strict=True)):
        started = time.perf_counter()
        for r in batch:
            ekf.update(r)
        controller.update(ekf.state, setpoint, dt)
        timings[k] = time.perf_counter() - started
    timings_us = timings[args.steps // 10 :] * 1e6  # leave out the warm-up
    figures = {
        "steps": int(timings_us.size),
        "step_us_median": round(float(np.median(timings_us)), 1),
        "step_us_p99": round(float(np.percentile(timings_us, 99)), 1),
        "step_us_mean": round(float(timings_us.mean()), 1),
        "control_rate_hz": 1.0 / dt,
        "core_share_at_rate_pct": round(float(np.median(timings_us)) * 1e-6 / dt * 100, 1),
    }
    print(
        f"one control step (EKF on {CONTROL_PERIOD_STEPS} plant steps of readings + ASMC + "
        f"allocation): median {figures['step_us_median']} µs, p99 {figures['step_us_p99']} µs; "
        f"{figures['core_share_at_rate_pct']} % of a core at {figures['control_rate_hz']:.0f} Hz"
    )
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
