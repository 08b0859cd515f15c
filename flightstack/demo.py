"""The demo flight: take off, hold, fly a climbing helix in wind, all in one process."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightstack.airframe import load_airframe
from flightstack.controllers.pd import pd_controller
from flightstack.plots import plot_position
from flightstack.reference import Helix, Hover, Sequenced
from sitl.closed_loop import FlightLog, run_closed_loop
from sitl.plant import Plant
from sitl.wind import Wind

HOVER_ALT_M = 5.0
HELIX_SETTLE_S = 5.0  # the helix RMSE leaves out its first seconds of transient


HELIX_START_S = 10.0


def takeoff_then_helix() -> Sequenced:
    """Climb to ``HOVER_ALT_M`` and hold until ``HELIX_START_S``, then fly a climbing helix."""
    start = (0.0, 0.0, -HOVER_ALT_M)
    helix = Helix((-3.0, 0.0, -HOVER_ALT_M), radius_m=3.0, period_s=20.0, start_s=HELIX_START_S)
    return Sequenced([0.0, HELIX_START_S], [Hover(start), helix])


@dataclass(frozen=True)
class DemoResult:
    log: FlightLog
    wall_s: float
    helix_start_s: float
    wind_speed_mps: float
    plot_path: Path
    log_path: Path

    def summary(self) -> dict[str, float | str]:
        log = self.log
        altitude = -log.pos_ned_m[:, 2]
        reached = np.flatnonzero(altitude >= 0.95 * HOVER_ALT_M)
        return {
            "sim_time_s": round(float(log.time_s[-1]), 3),
            "wall_time_s": round(self.wall_s, 3),
            "real_time_factor": round(float(log.time_s[-1]) / self.wall_s, 1),
            "takeoff_time_to_95pct_s": round(float(log.time_s[reached[0]]), 2)
            if reached.size
            else -1.0,
            "max_altitude_m": round(float(altitude.max()), 3),
            "helix_rmse_m": round(
                log.position_rmse_m(after_s=self.helix_start_s + HELIX_SETTLE_S), 3
            ),
            "max_error_m": round(
                float(log.position_error_m[log.time_s > self.helix_start_s].max()), 3
            ),
            "wind_speed_mps": self.wind_speed_mps,
            "wind_flown_mean_mps": round(float(np.linalg.norm(log.wind_ned_mps.mean(axis=0))), 2),
            "plot": str(self.plot_path),
            "log": str(self.log_path),
        }


def run_demo(
    out_dir: str | Path,
    airframe: str = "iris",
    wind_speed_mps: float = 5.0,
    wind_from_deg: float = 270.0,
    seed: int = 1,
    duration_s: float = 40.0,
) -> DemoResult:
    reference = takeoff_then_helix()
    shortest = HELIX_START_S + HELIX_SETTLE_S
    if not duration_s > shortest:
        raise ValueError(
            f"duration must exceed {shortest:g} s (the helix starts at 10 s), got {duration_s:g}"
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    frame = load_airframe(airframe)
    rng = np.random.default_rng(seed)
    wind = Wind.from_config(
        wind_speed_mps, wind_from_deg, turbulence=wind_speed_mps > 0, gust=True, rng=rng
    )
    started = time.perf_counter()
    log = run_closed_loop(
        Plant(frame, dt_s=0.001), pd_controller(frame), reference, duration_s, wind
    )
    wall = time.perf_counter() - started
    plot_path, log_path = out / "position.png", out / "flight_log.npz"
    title = (
        f"{frame.name}: takeoff, hover, helix; wind {wind_speed_mps:g} m/s from {wind_from_deg:g}°"
    )
    plot_position(log, plot_path, title)
    log.save(log_path)
    return DemoResult(log, wall, HELIX_START_S, wind_speed_mps, plot_path, log_path)
