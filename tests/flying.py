"""A closed-loop flight from hover at 5 m, the way the controller tests fly."""

import numpy as np

from flightstack.reference import Helix
from sitl import dynamics
from sitl.closed_loop import FlightLog, run_closed_loop
from sitl.plant import Plant
from sitl.wind import Wind

HELIX = Helix((-3.0, 0.0, -5.0), radius_m=3.0, period_s=20.0, start_s=2.0)


def fly(controller, airframe, reference, duration_s, wind_mps=0.0, seed=3) -> FlightLog:
    """Fly ``controller`` from hover at 5 m, in calm air or ``wind_mps`` with turbulence."""
    wind = None
    if wind_mps:
        rng = np.random.default_rng(seed)
        wind = Wind.from_config(wind_mps, 270.0, turbulence=True, gust=False, rng=rng)
    plant = Plant(airframe, 0.001, dynamics.hover_state(airframe, (0.0, 0.0, -5.0)))
    return run_closed_loop(plant, controller, reference, duration_s, wind)
