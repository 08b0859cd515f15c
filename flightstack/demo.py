"""The demo flight, in one process: take off from the ground, hold, fly a climbing helix in
wind and turbulence, with the chosen controller fed by the Kalman estimate of the sensors."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightstack.airframe import load_airframe
from flightstack.controllers.catalog import build_controller
from flightstack.estimation import Ekf
from flightstack.plots import plot_path_3d, plot_position
from flightstack.reference import Helix, Hover, Sequenced
from sitl.closed_loop import FlightLog, SensorObserver, run_closed_loop
from sitl.plant import Plant
from sitl.sensors import GpsNoise, SensorSuite
from sitl.wind import Wind

HOVER_ALT_M = 5.0
HELIX_START_S = 10.0
HELIX_SETTLE_S = 5.0  # the helix RMSE leaves out its first seconds of transient


def takeoff_then_helix() -> Sequenced:
    """Climb to ``HOVER_ALT_M`` and hold until ``HELIX_START_S``, then fly a climbing helix."""
    start = (0.0, 0.0, -HOVER_ALT_M)
    helix = Helix((-3.0, 0.0, -HOVER_ALT_M), radius_m=3.0, period_s=20.0, start_s=HELIX_START_S)
    return Sequenced([0.0, HELIX_START_S], [Hover(start), helix])


@dataclass(frozen=True)
class DemoResult:
    log: FlightLog
    wall_s: float
    controller: str
    estimator: str
    wind_speed_mps: float
    plots: tuple[Path, ...]
    log_path: Path

    def summary(self) -> dict[str, float | str]:
        log = self.log
        altitude = -log.pos_ned_m[:, 2]
        reached = np.flatnonzero(altitude >= 0.95 * HOVER_ALT_M)
        helix = log.window(HELIX_START_S + HELIX_SETTLE_S)
        estimate_error = np.linalg.norm(log.estimate[:, :3] - log.pos_ned_m, axis=1)
        return {
            "controller": self.controller,
            "estimator": self.estimator,
            "sim_time_s": round(float(log.time_s[-1]), 3),
            "wall_time_s": round(self.wall_s, 3),
            "real_time_factor": round(float(log.time_s[-1]) / self.wall_s, 1),
            "takeoff_time_to_95pct_s": round(float(log.time_s[reached[0]]), 2)
            if reached.size
            else -1.0,
            "max_altitude_m": round(float(altitude.max()), 3),
            "helix_rmse_m": round(log.position_rmse_m(after_s=HELIX_START_S + HELIX_SETTLE_S), 4),
            "max_error_m": round(float(log.position_error_m[helix].max()), 4),
            "estimate_rmse_m": round(float(np.sqrt(np.mean(estimate_error[helix] ** 2))), 4),
            "wind_speed_mps": self.wind_speed_mps,
            "wind_flown_mean_mps": round(float(np.linalg.norm(log.wind_ned_mps.mean(axis=0))), 2),
            "plots": ", ".join(str(p) for p in self.plots),
            "log": str(self.log_path),
        }


def run_demo(
    out_dir: str | Path,
    airframe: str = "iris",
    wind_speed_mps: float = 5.0,
    wind_from_deg: float = 270.0,
    seed: int = 1,
    duration_s: float = 40.0,
    controller: str = "asmc",
    estimator: str = "ekf",
) -> DemoResult:
    """Fly the demo; ``estimator`` is ``"ekf"`` (sensors + Kalman filter) or ``"truth"``."""
    shortest = HELIX_START_S + HELIX_SETTLE_S
    if not duration_s > shortest:
        raise ValueError(
            f"duration must exceed {shortest:g} s (the helix starts at 10 s), got {duration_s:g}"
        )
    if estimator not in ("ekf", "truth"):
        raise ValueError(f"unknown estimator {estimator!r}: choose 'ekf' or 'truth'")
    frame = load_airframe(airframe)
    flight_controller = build_controller(controller, frame)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    wind_rng, sensor_rng = np.random.default_rng(seed).spawn(2)
    wind = Wind.from_config(
        wind_speed_mps, wind_from_deg, turbulence=wind_speed_mps > 0, gust=True, rng=wind_rng
    )
    observer = None
    if estimator == "ekf":
        sensors = SensorSuite(sensor_rng, gps_noise=GpsNoise.rtk())
        observer = SensorObserver(sensors, Ekf(sensors.home, sensors.mag.field_ned_ga))
    started = time.perf_counter()
    log = run_closed_loop(
        Plant(frame, dt_s=0.001),
        flight_controller,
        takeoff_then_helix(),
        duration_s,
        wind,
        4,
        observer,
    )
    wall = time.perf_counter() - started
    title = (
        f"{frame.name}, {controller} on {estimator}: takeoff, hover, helix; "
        f"wind {wind_speed_mps:g} m/s from {wind_from_deg:g}° + turbulence"
    )
    plots = (out / "position.png", out / "path3d.png")
    plot_position(log, plots[0], title)
    plot_path_3d({controller: log}, plots[1], title)
    log_path = out / "flight_log.npz"
    log.save(log_path)
    return DemoResult(log, wall, controller, estimator, wind_speed_mps, plots, log_path)
