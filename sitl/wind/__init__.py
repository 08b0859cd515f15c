"""Wind for the SITL plant: mean wind, MIL-F-8785C Dryden turbulence, thesis gust (eq. 4.60).

The plant calls :meth:`Wind.sample` once per physics step; see :mod:`sitl.wind.field` for the
direction conventions.
"""

from sitl.wind.dryden import DrydenIntensities, DrydenTurbulence, intensities
from sitl.wind.field import Wind, WindSample
from sitl.wind.gust import ThesisGust

__all__ = [
    "DrydenIntensities",
    "DrydenTurbulence",
    "ThesisGust",
    "Wind",
    "WindSample",
    "intensities",
]
