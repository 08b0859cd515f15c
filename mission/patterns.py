"""The thesis's test patterns and plain waypoint lists as missions.

The helix (thesis §5.1) and the bow-tie (§5.2) are ``flightstack.reference`` trajectories;
here they are sampled into waypoints (NED around home) that a PX4-style mission flies:
take-off to the pattern's first altitude, ``DO_CHANGE_SPEED`` to the pattern's own speed,
one ``NAV_WAYPOINT`` per sample (acceptance radius a fraction of the sample spacing, so
the vehicle passes each), and return to launch.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from flightstack.geodetic import DEFAULT_HOME, Home, geodetic_to_ned, ned_to_geodetic
from flightstack.reference import BowTie, Helix
from mission.plan import LATLON_SCALE, Plan, plan_from_items
from sitl.vehicle import mission_items as mi
from sitl.vehicle.mission_items import MissionItem

#: Lowest waypoint the pattern planner accepts (m above home): the thesis patterns fly low
#: over a test field, but never into the ground effect of a few rotor radii.
MIN_PATTERN_ALT_M = 2.0
MAX_PATTERN_ALT_M = 120.0
MAX_SPEED_MPS = 12.0


class PatternError(ValueError):
    """Pattern or waypoint input that cannot become a mission; the message names it."""


def _positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise PatternError(f"{name} must be a positive number, got {value!r}")


def helix_waypoints_ned(helix: Helix, turns: float = 2.0, points_per_turn: int = 24) -> np.ndarray:
    """``(N, 3)`` NED samples of ``helix`` over ``turns`` turns (evenly spaced in time)."""
    _positive("turns", turns)
    if points_per_turn < 4:
        raise PatternError(f"points per turn must be >= 4, got {points_per_turn}")
    n = max(2, round(turns * points_per_turn) + 1)
    times = helix.start_s + np.linspace(0.0, turns * helix.period_s, n)
    return np.array([helix(float(t)).pos_ned_m for t in times])


def bowtie_waypoints_ned(
    bowtie: BowTie, loops: float = 1.0, points_per_loop: int = 32
) -> np.ndarray:
    """``(N, 3)`` NED samples of ``bowtie`` over ``loops`` full figure-eights."""
    _positive("loops", loops)
    if points_per_loop < 8:
        raise PatternError(f"points per loop must be >= 8, got {points_per_loop}")
    n = max(2, round(loops * points_per_loop) + 1)
    times = bowtie.start_s + np.linspace(0.0, loops * bowtie.period_s, n)
    return np.array([bowtie(float(t)).pos_ned_m for t in times])


def helix_speed_mps(helix: Helix) -> float:
    """The helix's constant speed: ``sqrt((2πr / T)² + climb²)``."""
    return math.hypot(2.0 * math.pi * helix.radius_m / helix.period_s, helix.climb_rate_mps)


def bowtie_speed_mps(bowtie: BowTie) -> float:
    """The bow-tie's mean speed over one loop (path length / period)."""
    pts = bowtie_waypoints_ned(bowtie, 1.0, 256)
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()) / bowtie.period_s


def waypoint_items(
    points_ned_m: np.ndarray,
    home: Home = DEFAULT_HOME,
    speed_mps: float | None = None,
    acceptance_m: float | None = None,
    hold_s: float = 0.0,
    return_to_launch: bool = True,
) -> list[MissionItem]:
    """Take-off, speed, one waypoint per NED point (altitude relative to home), RTL."""
    pts = np.asarray(points_ned_m, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise PatternError("expected at least one (north, east, down) waypoint")
    if not np.all(np.isfinite(pts)):
        raise PatternError("waypoints must be finite numbers")
    for k, (_, _, d) in enumerate(pts):
        alt = -d
        if not MIN_PATTERN_ALT_M <= alt <= MAX_PATTERN_ALT_M:
            raise PatternError(
                f"waypoint {k + 1}: altitude {alt:g} m is outside "
                f"{MIN_PATTERN_ALT_M:g}..{MAX_PATTERN_ALT_M:g} m above home"
            )
    if speed_mps is not None and not 0.0 < speed_mps <= MAX_SPEED_MPS:
        raise PatternError(f"speed {speed_mps!r} m/s must be > 0 and <= {MAX_SPEED_MPS:g}")
    if acceptance_m is not None:
        _positive("acceptance radius", acceptance_m)
    if not (math.isfinite(hold_s) and hold_s >= 0.0):
        raise PatternError(f"hold {hold_s!r} s must be >= 0")
    rel = mi.FRAME_GLOBAL_RELATIVE_ALT

    def item(command: int, frame: int, p: Sequence[float], lat: float, lon: float, z: float):
        x = round(lat * LATLON_SCALE) if frame != mi.FRAME_MISSION else 0
        y = round(lon * LATLON_SCALE) if frame != mi.FRAME_MISSION else 0
        return MissionItem(0, frame, command, 0, 1, p[0], p[1], p[2], p[3], x, y, z)

    items = [
        item(mi.NAV_TAKEOFF, rel, [0.0, 0.0, 0.0, math.nan], home.lat_deg, home.lon_deg,
             float(-pts[0, 2]))
    ]  # fmt: skip
    if speed_mps is not None:
        items.append(
            item(mi.DO_CHANGE_SPEED, mi.FRAME_MISSION, [1.0, speed_mps, -1.0, 0.0], 0, 0, 0)
        )
    accept = 0.0 if acceptance_m is None else acceptance_m
    for n, e, d in pts:
        lat, lon, _ = ned_to_geodetic(np.array([n, e, d]), home)
        items.append(item(mi.NAV_WAYPOINT, rel, [hold_s, accept, 0.0, math.nan], lat, lon, -d))
    if return_to_launch:
        items.append(item(mi.NAV_RETURN_TO_LAUNCH, mi.FRAME_MISSION, [0.0] * 4, 0, 0, 0))
    return items


def pattern_plan(
    points_ned_m: np.ndarray,
    home: Home = DEFAULT_HOME,
    speed_mps: float | None = None,
    acceptance_m: float | None = None,
    hold_s: float = 0.0,
    return_to_launch: bool = True,
) -> Plan:
    """A ``Plan`` of ``waypoint_items`` (home as the planned home)."""
    items = waypoint_items(points_ned_m, home, speed_mps, acceptance_m, hold_s, return_to_launch)
    hover = 5.0 if speed_mps is None else speed_mps
    return plan_from_items(items, (home.lat_deg, home.lon_deg, home.alt_m), 15.0, hover)


def sample_spacing_m(points_ned_m: np.ndarray) -> float:
    """The median distance between consecutive samples."""
    d = np.linalg.norm(np.diff(np.asarray(points_ned_m, dtype=float), axis=0), axis=1)
    return float(np.median(d)) if len(d) else 0.0


def geodetic_waypoints_ned(
    points: Sequence[tuple[float, float, float]], home: Home = DEFAULT_HOME
) -> np.ndarray:
    """``(lat_deg, lon_deg, alt_m above home)`` points to NED around ``home``."""
    out = []
    for k, (lat, lon, alt) in enumerate(points):
        try:
            n, e, _ = geodetic_to_ned(lat, lon, home.alt_m, home)
        except ValueError as exc:
            raise PatternError(f"waypoint {k + 1}: {exc}") from exc
        out.append((n, e, -alt))
    return np.array(out, dtype=float).reshape(-1, 3)
