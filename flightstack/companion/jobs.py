"""What the companion flies: a take-off, a pattern, a short hold; then the vehicle lands.

Every job is a reference in *job time* (vehicle seconds since the job started, at arming)
made of phases: ``takeoff`` (minimum-jerk climb from where the vehicle stands), ``settle``
(hold at the pattern's start), ``pattern`` (hover, the thesis's helix §5.1 or bow-tie §5.2,
a waypoint route) and ``hold`` before the hand-over to AUTO.LAND. The tracking metrics are
scored over the pattern after ``score_after_s``, as ``sitl.evaluation`` scores the same
patterns in process (its ``Scenario.score_after_s`` = 5 s).

``WaypointRoute`` is a reference whose remaining waypoints can change while it is flown
(issue #8 inserts inspection passes): the segment being flown always finishes; segments
after it are planned from the waypoint list as it is when the vehicle gets there.
"""

from __future__ import annotations

import csv
import json
import math
import threading
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flightstack.companion.errors import ConfigError
from flightstack.geodetic import Home, geodetic_to_ned
from flightstack.reference import BowTie, Helix, Hover, MinimumJerkPath, Reference, Setpoint

TRAJECTORIES = ("hover", "helix", "bowtie", "mission")
#: What a pattern may ask of the vehicle: horizontal acceleration within a 45° tilt
#: (PX4's MPC_TILTMAX_AIR default: g tan 45°), horizontal speed within MPC_XY_VEL_MAX
#: (12 m/s) and vertical speed within MPC_Z_VEL_MAX_UP (3 m/s). Beyond them no controller
#: here can follow the reference, so such parameters are refused before the flight.
MAX_HORIZONTAL_ACC_MPS2 = 9.81
MAX_HORIZONTAL_SPEED_MPS = 12.0
MAX_VERTICAL_SPEED_MPS = 3.0


@dataclass(frozen=True)
class JobParams:
    """The shape of a job; the defaults are the thesis scenarios of ``sitl.evaluation``."""

    altitude_m: float = 5.0
    takeoff_speed_mps: float = 1.0
    settle_s: float = 3.0
    hover_s: float = 10.0
    helix_radius_m: float = 3.0
    helix_period_s: float = 20.0
    helix_climb_mps: float = 0.2
    helix_duration_s: float = 40.0
    bowtie_half_length_m: float = 4.0
    bowtie_half_width_m: float = 3.0
    bowtie_period_s: float = 24.0
    bowtie_duration_s: float = 48.0
    waypoint_speed_mps: float = 3.0
    waypoint_acc_mps2: float = 2.0
    hold_after_s: float = 1.0
    score_after_s: float = 5.0

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            ok = ok and math.isfinite(value)
            minimum_zero = name in ("settle_s", "hold_after_s", "score_after_s", "helix_climb_mps")
            if not ok or (value < 0 if minimum_zero else value <= 0):
                bound = ">= 0" if minimum_zero else "> 0"
                raise ConfigError(f"trajectory parameter {name} must be finite and {bound}, "
                                  f"got {value!r}")  # fmt: skip
        if self.altitude_m > 120.0:
            raise ConfigError(f"altitude_m {self.altitude_m:g} is above the 120 m ceiling")
        self._check_flyable()

    def _check_flyable(self) -> None:
        """Peak speeds and accelerations of the patterns (upper bounds, from the closed
        forms of ``Helix`` and ``BowTie``) against the vehicle's limits."""
        w_helix = 2 * math.pi / self.helix_period_s
        w_bowtie = 2 * math.pi / self.bowtie_period_s
        a, b = self.bowtie_half_length_m, self.bowtie_half_width_m / 2
        demands = (
            ("helix", "speed", self.helix_radius_m * w_helix, MAX_HORIZONTAL_SPEED_MPS),
            ("helix", "acceleration", self.helix_radius_m * w_helix**2, MAX_HORIZONTAL_ACC_MPS2),
            ("bowtie", "speed", math.hypot(a * w_bowtie, 2 * b * w_bowtie),
             MAX_HORIZONTAL_SPEED_MPS),
            ("bowtie", "acceleration", math.hypot(a, 4 * b) * w_bowtie**2,
             MAX_HORIZONTAL_ACC_MPS2),
            ("waypoint", "speed", self.waypoint_speed_mps, MAX_HORIZONTAL_SPEED_MPS),
            ("waypoint", "acceleration", self.waypoint_acc_mps2, MAX_HORIZONTAL_ACC_MPS2),
            ("helix", "climb", self.helix_climb_mps, MAX_VERTICAL_SPEED_MPS),
            ("takeoff", "climb", self.takeoff_speed_mps, MAX_VERTICAL_SPEED_MPS),
        )  # fmt: skip
        for pattern, quantity, value, limit in demands:
            if value > limit:
                unit = "m/s²" if quantity == "acceleration" else "m/s"
                raise ConfigError(
                    f"the {pattern} parameters ask for a peak {quantity} of {value:.3g} {unit}, "
                    f"more than the vehicle's {limit:g} {unit}"
                )

    @classmethod
    def from_mapping(cls, values: dict[str, Any], where: str) -> JobParams:
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(
                f"{where}: unknown trajectory parameter(s) {', '.join(unknown)}; "
                f"known: {', '.join(sorted(known))}"
            )
        for name, value in values.items():
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"{where}: {name} must be a number, got {value!r}")
        return cls(**{k: float(v) for k, v in values.items()})


@dataclass(frozen=True)
class Waypoint:
    """A point to fly to, NED around home, with the speed to get there and a hold."""

    pos_ned_m: tuple[float, float, float]
    speed_mps: float | None = None
    hold_s: float = 0.0
    yaw_rad: float | None = None


class WaypointRoute:
    """Rest-to-rest minimum-jerk legs through a waypoint list that may change in flight."""

    def __init__(
        self,
        start_ned_m: Sequence[float],
        waypoints: Sequence[Waypoint],
        start_s: float,
        speed_mps: float,
        acc_mps2: float,
        yaw_rad: float = 0.0,
    ) -> None:
        self._lock = threading.Lock()
        self._speed, self._acc = speed_mps, acc_mps2
        self._pending = list(waypoints)
        here = (float(start_ned_m[0]), float(start_ned_m[1]), float(start_ned_m[2]))
        self._leg = MinimumJerkPath([here, here], start_s=start_s)  # a zero leg: start here
        self._leg_end_s = start_s
        self._here = Waypoint((here[0], here[1], here[2]), yaw_rad=yaw_rad)
        self.reached = 0

    def replace_pending(self, waypoints: Sequence[Waypoint]) -> None:
        """New waypoints after the leg being flown (which finishes first)."""
        with self._lock:
            self._pending = list(waypoints)

    def insert(self, index: int, waypoints: Sequence[Waypoint]) -> None:
        """Insert waypoints into the pending list (0: right after the current leg)."""
        with self._lock:
            self._pending[index:index] = list(waypoints)

    @property
    def pending(self) -> list[Waypoint]:
        with self._lock:
            return list(self._pending)

    def finished(self, time_s: float) -> bool:
        with self._lock:
            return not self._pending and time_s >= self._leg_end_s

    def _next_leg(self) -> None:
        target = self._pending.pop(0)
        a, b = self._here, target
        yaw_a = a.yaw_rad if a.yaw_rad is not None else 0.0
        yaw_b = b.yaw_rad if b.yaw_rad is not None else yaw_a
        self._leg = MinimumJerkPath(
            [a.pos_ned_m, b.pos_ned_m], [yaw_a, yaw_b], max_speed_mps=b.speed_mps or self._speed,
            max_acc_mps2=self._acc, start_s=self._leg_end_s,
        )  # fmt: skip
        self._leg_end_s = self._leg.start_s + self._leg.duration_s + target.hold_s
        self._here = Waypoint(b.pos_ned_m, yaw_rad=yaw_b)
        self.reached += 1

    def __call__(self, time_s: float) -> Setpoint:
        with self._lock:
            while time_s >= self._leg_end_s and self._pending:
                self._next_leg()
            return self._leg(time_s)


@dataclass
class Job:
    """A job's reference in job time and its phases' boundaries (see the module docstring)."""

    name: str
    takeoff: Reference
    pattern: Reference
    pattern_start_s: float
    pattern_end_s: float | None  # None: when the pattern says it is finished (routes)
    score_after_s: float
    hold_after_s: float
    settle_s: float = 0.0

    def _route(self) -> WaypointRoute | None:
        return self.pattern if isinstance(self.pattern, WaypointRoute) else None

    def end_s(self, time_s: float) -> float | None:
        """When the pattern ends (None while a route still has legs to fly)."""
        if self.pattern_end_s is not None:
            return self.pattern_end_s
        route = self._route()
        assert route is not None
        return time_s if route.finished(time_s) else None

    def phase(self, time_s: float) -> str:
        if time_s < self.pattern_start_s:
            return "takeoff" if time_s < self.pattern_start_s - self.settle_s else "settle"
        end = self.end_s(time_s)
        return "pattern" if end is None or time_s < end else "hold"

    def finished(self, time_s: float) -> bool:
        end = self.end_s(time_s)
        if end is None:
            return False
        if self.pattern_end_s is None:
            self.pattern_end_s = end  # a finished route: freeze its end
        return time_s >= end + self.hold_after_s

    def __call__(self, time_s: float) -> Setpoint:
        if time_s < self.pattern_start_s:
            return self.takeoff(time_s)
        if self.pattern_end_s is not None and time_s > self.pattern_end_s:
            return _still(self.pattern(self.pattern_end_s))
        return self.pattern(time_s)


def _still(s: Setpoint) -> Setpoint:
    return Setpoint(s.pos_ned_m, yaw_rad=s.yaw_rad)


def build_job(
    trajectory: str,
    start_ned_m: Sequence[float],
    yaw_rad: float,
    params: JobParams,
    waypoints: Sequence[Waypoint] | None = None,
) -> Job:
    """The job ``trajectory`` (hover, helix, bowtie, or a route when ``waypoints`` is given)
    starting on the ground at ``start_ned_m``."""
    n0, e0, d0 = (float(v) for v in start_ned_m)
    p = params
    if waypoints is not None:
        if not waypoints:
            raise ConfigError(f"{trajectory}: the waypoint list is empty")
        first = waypoints[0].pos_ned_m
        top = (first[0], first[1], first[2])
        climb_to = (n0, e0, top[2])  # climb in place, then fly the route
    else:
        climb_to = top = (n0, e0, d0 - p.altitude_m)
    takeoff = MinimumJerkPath(
        [(n0, e0, d0), climb_to], [yaw_rad, yaw_rad], max_speed_mps=p.takeoff_speed_mps,
        max_acc_mps2=1.0,
    )  # fmt: skip
    start = takeoff.duration_s + p.settle_s
    pattern: Reference
    end: float | None
    if waypoints is not None:
        pattern = WaypointRoute(
            climb_to, waypoints, start, p.waypoint_speed_mps, p.waypoint_acc_mps2, yaw_rad
        )
        end = None
    elif trajectory == "hover":
        pattern, end = Hover(top, yaw_rad), start + p.hover_s
    elif trajectory == "helix":
        centre = (top[0] - p.helix_radius_m, top[1], top[2])
        pattern = Helix(centre, p.helix_radius_m, p.helix_period_s, p.helix_climb_mps, start)
        end = start + p.helix_duration_s
    elif trajectory == "bowtie":
        pattern = BowTie(
            top, p.bowtie_half_length_m, p.bowtie_half_width_m, p.bowtie_period_s, start
        )
        end = start + p.bowtie_duration_s
    else:
        raise ConfigError(
            f"unknown trajectory {trajectory!r}: choose hover, helix, bowtie, mission or a FILE"
        )
    return Job(
        trajectory, takeoff, pattern, start, end, p.score_after_s, p.hold_after_s, p.settle_s
    )


# --- waypoint files ------------------------------------------------------------------------


def _number(entry: dict[str, Any], key: str, where: str) -> float:
    value = entry[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{where}: {key} must be a finite number, got {value!r}")
    return float(value)


def waypoint_from_entry(entry: dict[str, Any], home: Home | None, where: str) -> Waypoint:
    """One waypoint from a table: ``n, e, d`` (m, NED around home) or ``lat, lon, alt_m``
    (deg, m above home); optional ``speed_mps``, ``hold_s``, ``yaw_deg``."""
    if not isinstance(entry, dict):
        raise ConfigError(f"{where}: a waypoint must be a table, got {entry!r}")
    allowed = {"n", "e", "d", "lat", "lon", "alt_m", "speed_mps", "hold_s", "yaw_deg"}
    unknown = sorted(set(entry) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}")
    if {"n", "e", "d"} <= set(entry):
        pos = (_number(entry, "n", where), _number(entry, "e", where), _number(entry, "d", where))
    elif {"lat", "lon", "alt_m"} <= set(entry):
        lat, lon = _number(entry, "lat", where), _number(entry, "lon", where)
        alt = _number(entry, "alt_m", where)
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise ConfigError(f"{where}: lat/lon out of range: {lat}, {lon}")
        if home is None:
            raise ConfigError(f"{where}: a lat/lon waypoint needs the vehicle's home position")
        pos_arr = geodetic_to_ned(lat, lon, home.alt_m + alt, home)
        pos = (float(pos_arr[0]), float(pos_arr[1]), float(pos_arr[2]))
    else:
        raise ConfigError(f"{where}: a waypoint needs n, e, d or lat, lon, alt_m")
    if pos[2] > -1.0:
        raise ConfigError(f"{where}: waypoint altitude {-pos[2]:g} m is below 1 m above home")
    speed = _number(entry, "speed_mps", where) if "speed_mps" in entry else None
    if speed is not None and not 0 < speed <= 15:
        raise ConfigError(f"{where}: speed_mps must be in (0, 15], got {speed:g}")
    hold = _number(entry, "hold_s", where) if "hold_s" in entry else 0.0
    if hold < 0:
        raise ConfigError(f"{where}: hold_s must be >= 0, got {hold:g}")
    yaw = math.radians(_number(entry, "yaw_deg", where)) if "yaw_deg" in entry else None
    return Waypoint(pos, speed, hold, yaw)


def load_waypoints(path: str | Path, home: Home | None = None) -> list[Waypoint]:
    """A waypoint file: TOML or JSON (``[[waypoint]]`` tables / ``{"waypoints": [...]}``) or
    CSV with a header naming the same keys. ``ConfigError`` names file, entry and field."""
    file = Path(path)
    try:
        text = file.read_text()
    except OSError as exc:
        raise ConfigError(f"cannot read waypoint file {file}: {exc.strerror}") from None
    entries: list[Any]
    suffix = file.suffix.lower()
    try:
        if suffix == ".toml":
            doc = tomllib.loads(text)
            entries = doc.get("waypoint", doc.get("waypoints", []))
        elif suffix == ".json":
            doc = json.loads(text)
            entries = doc.get("waypoints", []) if isinstance(doc, dict) else doc
        elif suffix == ".csv":
            rows = list(csv.DictReader(text.splitlines()))
            entries = [
                {k.strip(): float(v) for k, v in row.items() if k and v not in (None, "")}
                for row in rows
            ]
        else:
            raise ConfigError(f"{file}: waypoint files are .toml, .json or .csv")
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, ValueError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"{file}: not a valid {suffix[1:]} waypoint file: {exc}") from None
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{file}: no waypoints (expected a list of waypoint tables)")
    return [
        waypoint_from_entry(e, home, f"{file}: waypoint {i + 1}") for i, e in enumerate(entries)
    ]


def needs_home(path: str | Path) -> bool:
    """True if a waypoint file uses lat/lon (so it can be checked only once home is known)."""
    try:
        return "lat" in Path(path).read_text()
    except OSError:
        return False


def route_length_m(start_ned_m: Sequence[float], waypoints: Sequence[Waypoint]) -> float:
    points = np.array([start_ned_m, *(w.pos_ned_m for w in waypoints)], dtype=float)
    return float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))


# --- the vehicle's mission ------------------------------------------------------------------

_NAV_WAYPOINT, _NAV_LOITER_TIME, _NAV_RTL, _NAV_LAND, _NAV_TAKEOFF = 16, 19, 20, 21, 22
_DO_CHANGE_SPEED = 178
_GLOBAL_FRAMES = {0, 3, 5, 6}
_RELATIVE_FRAMES = {3, 6}


def waypoints_from_mission(items: Sequence[Any], home: Home) -> list[Waypoint]:
    """The route of a downloaded mission (MISSION_ITEM_INT fields: ``frame``, ``command``,
    ``param1..4``, ``x``/``y`` in 1e7 deg, ``z`` m): NAV_WAYPOINT and NAV_LOITER_TIME
    positions with their hold times, DO_CHANGE_SPEED's ground speed for the legs after it.
    NAV_TAKEOFF is the companion's own climb; the route ends at the first NAV_LAND or
    NAV_RETURN_TO_LAUNCH, where the vehicle's AUTO.LAND takes over (it lands where it is:
    a mission's return leg is not flown). Camera and other DO items are the vehicle's."""
    route: list[Waypoint] = []
    speed: float | None = None
    for item in items:
        where = f"mission item {item.seq}"
        if item.command in (_NAV_LAND, _NAV_RTL):
            break
        if item.command == _DO_CHANGE_SPEED:
            if math.isfinite(item.param2) and item.param2 > 0:
                speed = min(float(item.param2), 15.0)
            continue
        if item.command not in (_NAV_WAYPOINT, _NAV_LOITER_TIME):
            continue
        if item.frame not in _GLOBAL_FRAMES:
            raise ConfigError(f"{where}: frame {item.frame} is not a global frame")
        alt_m = float(item.z) if item.frame in _RELATIVE_FRAMES else float(item.z) - home.alt_m
        hold = float(item.param1) if math.isfinite(item.param1) and item.param1 > 0 else 0.0
        yaw = item.param4 if item.command == _NAV_WAYPOINT else math.nan
        entry: dict[str, Any] = {"lat": item.x * 1e-7, "lon": item.y * 1e-7, "alt_m": alt_m,
                                 "hold_s": hold}  # fmt: skip
        if speed is not None:
            entry["speed_mps"] = speed
        if math.isfinite(yaw):
            entry["yaw_deg"] = float(yaw)
        route.append(waypoint_from_entry(entry, home, where))
    if not route:
        raise ConfigError("the vehicle's mission has no waypoints to fly")
    return route
