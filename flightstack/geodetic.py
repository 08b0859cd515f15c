"""Geodetic conversions around a home point, and the small pieces every sensor shares.

Local positions are NED metres around ``Home``; geodetic positions are WGS-84 latitude and
longitude in degrees and altitude in metres above mean sea level (AMSL). The conversions go
through pymap3d. pymap3d works with heights above the ellipsoid; we pass AMSL heights
straight through, which treats the geoid as locally flat: over a survey area of a few
kilometres the geoid undulation changes by centimetres, far below GNSS noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymap3d

from flightstack.checks import require_finite, require_latitude, require_longitude, require_vector3


@dataclass(frozen=True)
class Home:
    """Origin of the local NED frame: WGS-84 latitude/longitude (deg), altitude AMSL (m)."""

    lat_deg: float
    lon_deg: float
    alt_m: float

    def __post_init__(self) -> None:
        require_latitude("lat_deg", self.lat_deg)
        require_longitude("lon_deg", self.lon_deg)
        require_finite("alt_m", self.alt_m)


#: Near Dire Dawa, Ethiopia: desert-locust breeding and survey country (FAO DLIS).
DEFAULT_HOME = Home(lat_deg=9.6, lon_deg=41.85, alt_m=1200.0)

#: The earth's magnetic field at ``DEFAULT_HOME`` (WMM-2025, epoch 2026.0), NED, Gauss:
#: declination +1.76°, inclination +5.63°, 36315 nT (near the dip equator).
DEFAULT_FIELD_NED_GA = np.array([0.36123, 0.01108, 0.03562])


def ned_to_geodetic(pos_ned_m: np.ndarray, home: Home = DEFAULT_HOME) -> tuple[float, float, float]:
    """Local NED position (m) around ``home`` to ``(lat_deg, lon_deg, alt_m)`` (alt AMSL)."""
    n, e, d = require_vector3("pos_ned_m", pos_ned_m)
    lat, lon, alt = pymap3d.ned2geodetic(n, e, d, home.lat_deg, home.lon_deg, home.alt_m)
    return float(lat), float(lon), float(alt)


def geodetic_to_ned(
    lat_deg: float, lon_deg: float, alt_m: float, home: Home = DEFAULT_HOME
) -> np.ndarray:
    """``(lat_deg, lon_deg, alt_m AMSL)`` to the local NED position (m) around ``home``."""
    lat = require_latitude("lat_deg", lat_deg)
    lon = require_longitude("lon_deg", lon_deg)
    alt = require_finite("alt_m", alt_m)
    n, e, d = pymap3d.geodetic2ned(lat, lon, alt, home.lat_deg, home.lon_deg, home.alt_m)
    return np.array([float(n), float(e), float(d)])
