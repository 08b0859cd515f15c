"""The vehicle's navigator: PX4's navigator module and auto flight tasks, reduced to one class.

Given the mode the vehicle is in (take-off, hold, land, return, mission), the state estimate
and the mission, ``Navigator.update`` returns the position ``Setpoint`` the position controller
flies, and queues events for the MAVLink layer (``pop_events``). It is pure library code: time
comes in as ``time_s``, nothing here reads a clock, prints or opens a socket.

What follows PX4 (src/modules/navigator and flight_mode_manager/tasks/Auto):

- Mission item reaching is ``MissionBlock::is_mission_item_reached`` (mission_block.cpp):
  horizontal acceptance radius (the item's param2 if > 0, else NAV_ACC_RAD) and altitude
  acceptance NAV_MC_ALT_RAD; a multicopter take-off needs only its altitude (with the
  acceptance halved for take-offs lower than it); then the yaw (MIS_YAW_ERR, MIS_YAW_TMT) if
  the item gives one; then the hold time (``get_time_inside``: waypoint param1, loiter-time
  param1). DO_* and camera items are reached at once; a land item when the vehicle has landed.
- Take-off (takeoff.cpp): climb at MPC_TKO_SPEED where the vehicle is, to the requested
  altitude but at least MIS_TAKEOFF_ALT above home; then hold (PX4 switches to AUTO.LOITER).
- Hold (loiter.cpp ``setLoiterItemFromCurrentPositionWithBreaking``): stop smoothly and hold
  the point where the braking ends, or fly to a given point.
- Land (land.cpp, FlightTaskAuto ``_prepareLandSetpoints``): descend where the vehicle is at
  ``math::gradual(height, MPC_LAND_ALT2, MPC_LAND_ALT1, MPC_LAND_SPEED, MPC_Z_V_AUTO_DN)``.
  A mission land item with a position first flies there at the current altitude
  (mission.cpp ``do_need_move_to_land``).
- Return (rtl.cpp ``calculate_return_alt_from_cone_half_angle``, rtl_direct.cpp): climb to the
  return altitude (RTL_RETURN_ALT, lowered inside RTL_MIN_DIST by the RTL_CONE_ANG cone, never
  below 2 NAV_ACC_RAD outside the acceptance radius, never below the current altitude), fly
  home at MPC_XY_CRUISE, then, if RTL_LAND_DELAY != 0, descend to RTL_DESCEND_ALT and wait
  RTL_LAND_DELAY s (-1: forever), and land. With RTL_LAND_DELAY = 0 a multicopter lands
  straight from the return altitude, the land speed profile doing the fast descent.
- Heading (FlightTaskAuto ``_set_heading_from_mode``, MPC_YAW_MODE 0): a waypoint's yaw if
  given, else face the waypoint when it is farther than the acceptance radius, else keep it;
  the yaw setpoint turns at most MPC_YAWRAUTO_MAX (``_limitYawRate``).
- DO_CHANGE_SPEED (navigator_main.cpp): param2 > 0 sets the mission cruise speed (capped at
  MPC_XY_VEL_MAX), -2 restores MPC_XY_CRUISE, -1 / NaN change nothing. Return and the other
  modes fly MPC_XY_CRUISE (``Navigator::get_cruising_speed`` outside missions).
- Camera: DO_SET_CAM_TRIGG_DIST, IMAGE_START_CAPTURE and IMAGE_STOP_CAPTURE items set the
  vehicle's ``CaptureSchedule`` (capture_schedule.py), which the navigator runs while it
  flies; the autopilot runs it in the other modes, and takes the same commands directly.

Setpoints are smooth: straight legs follow a jerk-limited S-curve (minimum-jerk velocity
ramps, cruise, ramps) within the horizontal/vertical speed, acceleration (MPC_ACC_HOR,
MPC_ACC_UP_MAX, MPC_ACC_DOWN_MAX) and jerk (MPC_JERK_AUTO) limits; a command arriving while
the setpoint moves first brakes it along a quintic from its current position, velocity and
acceleration. Legs stop at each waypoint (no corner cutting).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import Enum

import numpy as np

from flightstack.frames import yaw_of
from flightstack.geodetic import Home, geodetic_to_ned
from flightstack.reference import Setpoint
from flightstack.state import VehicleState
from sitl.vehicle import mission_items as mi
from sitl.vehicle.capture_schedule import CameraTrigger, CaptureSchedule

# ---------------------------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------------------------

_INF = math.inf


@dataclass(frozen=True)
class _Param:
    field: str
    minimum: float
    maximum: float


#: PX4 parameter name -> (NavigatorConfig field, min, max), PX4's limits.
NAVIGATOR_PARAMS: dict[str, _Param] = {
    "MIS_TAKEOFF_ALT": _Param("takeoff_alt_m", 0.0, _INF),
    "MPC_TKO_SPEED": _Param("takeoff_speed_mps", 1.0, 5.0),
    "MPC_LAND_SPEED": _Param("land_speed_mps", 0.6, 4.0),
    "MPC_LAND_ALT1": _Param("land_alt1_m", 0.0, 122.0),
    "MPC_LAND_ALT2": _Param("land_alt2_m", 0.0, 122.0),
    "MPC_XY_CRUISE": _Param("cruise_speed_mps", 3.0, 20.0),
    "MPC_XY_VEL_MAX": _Param("xy_speed_max_mps", 0.5, 20.0),
    "MPC_Z_V_AUTO_UP": _Param("climb_speed_mps", 0.5, 8.0),
    "MPC_Z_V_AUTO_DN": _Param("descent_speed_mps", 0.5, 4.0),
    "MPC_Z_VEL_MAX_UP": _Param("climb_speed_max_mps", 0.5, 8.0),
    "MPC_Z_VEL_MAX_DN": _Param("descent_speed_max_mps", 0.5, 4.0),
    "MPC_ACC_HOR": _Param("acc_hor_mps2", 2.0, 15.0),
    "MPC_ACC_UP_MAX": _Param("acc_up_mps2", 1.0, 15.0),
    "MPC_ACC_DOWN_MAX": _Param("acc_down_mps2", 1.0, 15.0),
    "MPC_JERK_AUTO": _Param("jerk_mps3", 1.0, 80.0),
    "MPC_YAWRAUTO_MAX": _Param("yaw_rate_max_degps", 5.0, 360.0),
    "MPC_YAWRAUTO_ACC": _Param("yaw_acc_max_degps2", 5.0, 360.0),
    "NAV_ACC_RAD": _Param("acceptance_radius_m", 0.05, 200.0),
    "NAV_MC_ALT_RAD": _Param("alt_acceptance_radius_m", 0.05, 200.0),
    "MIS_YAW_ERR": _Param("yaw_error_deg", 0.0, 90.0),
    "MIS_YAW_TMT": _Param("yaw_timeout_s", -1.0, 20.0),
    "MIS_DIST_1WP": _Param("first_wp_max_dist_m", -1.0, 10000.0),
    "RTL_RETURN_ALT": _Param("rtl_return_alt_m", 0.0, _INF),
    "RTL_DESCEND_ALT": _Param("rtl_descend_alt_m", 0.0, _INF),
    "RTL_LAND_DELAY": _Param("rtl_land_delay_s", -1.0, _INF),
    "RTL_MIN_DIST": _Param("rtl_min_dist_m", 0.5, _INF),
    "RTL_CONE_ANG": _Param("rtl_cone_ang_deg", 0.0, 90.0),
    "LNDMC_TRIG_TIME": _Param("land_trigger_time_s", 0.1, 10.0),
}


@dataclass(frozen=True)
class NavigatorConfig:
    """The PX4 parameters the navigator uses, with PX4's defaults for a multicopter.

    Defaults are the parameter files' (mc_pos_control/*_params.yaml, navigator/*_params.yaml)
    with the multicopter overrides of ROMFS rc.mc_defaults: NAV_ACC_RAD 2 m (module default
    10 m), RTL_RETURN_ALT 30 m and RTL_DESCEND_ALT 10 m (module defaults 60 m and 30 m).
    """

    takeoff_alt_m: float = 2.5  # MIS_TAKEOFF_ALT
    takeoff_speed_mps: float = 1.5  # MPC_TKO_SPEED
    land_speed_mps: float = 0.7  # MPC_LAND_SPEED
    land_alt1_m: float = 10.0  # MPC_LAND_ALT1: above it, descend at MPC_Z_V_AUTO_DN
    land_alt2_m: float = 5.0  # MPC_LAND_ALT2: below it, descend at MPC_LAND_SPEED
    cruise_speed_mps: float = 5.0  # MPC_XY_CRUISE
    xy_speed_max_mps: float = 12.0  # MPC_XY_VEL_MAX
    climb_speed_mps: float = 3.0  # MPC_Z_V_AUTO_UP
    descent_speed_mps: float = 1.5  # MPC_Z_V_AUTO_DN
    climb_speed_max_mps: float = 3.0  # MPC_Z_VEL_MAX_UP
    descent_speed_max_mps: float = 1.5  # MPC_Z_VEL_MAX_DN
    acc_hor_mps2: float = 3.0  # MPC_ACC_HOR
    acc_up_mps2: float = 4.0  # MPC_ACC_UP_MAX
    acc_down_mps2: float = 3.0  # MPC_ACC_DOWN_MAX
    jerk_mps3: float = 4.0  # MPC_JERK_AUTO
    yaw_rate_max_degps: float = 60.0  # MPC_YAWRAUTO_MAX
    yaw_acc_max_degps2: float = 20.0  # MPC_YAWRAUTO_ACC
    acceptance_radius_m: float = 2.0  # NAV_ACC_RAD (rc.mc_defaults)
    alt_acceptance_radius_m: float = 0.8  # NAV_MC_ALT_RAD
    yaw_error_deg: float = 12.0  # MIS_YAW_ERR
    yaw_timeout_s: float = -1.0  # MIS_YAW_TMT (-1: wait for the heading)
    first_wp_max_dist_m: float = 900.0  # MIS_DIST_1WP (<= 0: no check)
    rtl_return_alt_m: float = 30.0  # RTL_RETURN_ALT (rc.mc_defaults)
    rtl_descend_alt_m: float = 10.0  # RTL_DESCEND_ALT (rc.mc_defaults)
    rtl_land_delay_s: float = 0.0  # RTL_LAND_DELAY (-1: loiter, do not land)
    rtl_min_dist_m: float = 10.0  # RTL_MIN_DIST
    rtl_cone_ang_deg: float = 45.0  # RTL_CONE_ANG
    land_trigger_time_s: float = 1.0  # LNDMC_TRIG_TIME

    def __post_init__(self) -> None:
        defaults = NavigatorConfig.__dataclass_fields__
        for param in NAVIGATOR_PARAMS.values():
            value = getattr(self, param.field)
            if not _in_range(value, param.minimum, param.maximum):
                object.__setattr__(self, param.field, defaults[param.field].default)

    @classmethod
    def from_params(cls, params: Mapping[str, float]) -> NavigatorConfig:
        """Build from PX4-named parameters; unknown names are ignored, and a non-finite or
        out-of-range value keeps the default (PX4 refuses such a ``param set``)."""
        values: dict[str, float] = {}
        for name, value in params.items():
            param = NAVIGATOR_PARAMS.get(name)
            if param is None:
                continue
            try:
                number = float(value)
            except (TypeError, ValueError):
                continue
            if _in_range(number, param.minimum, param.maximum):
                values[param.field] = number
        return cls(**values)

    def as_params(self) -> dict[str, float]:
        """The configuration as PX4-named parameters."""
        return {name: float(getattr(self, p.field)) for name, p in NAVIGATOR_PARAMS.items()}


def _in_range(value: object, low: float, high: float) -> bool:
    return (
        isinstance(value, int | float)
        and not isinstance(value, bool)
        and math.isfinite(value)
        and low <= value <= high
    )


# ---------------------------------------------------------------------------------------------
# Modes and events
# ---------------------------------------------------------------------------------------------


class NavMode(Enum):
    """What the navigator is doing (PX4's navigation states it serves)."""

    IDLE = "idle"  # not in control (manual, offboard, disarmed)
    TAKEOFF = "takeoff"  # AUTO.TAKEOFF
    LOITER = "loiter"  # AUTO.LOITER (hold)
    MISSION = "mission"  # AUTO.MISSION
    RTL = "rtl"  # AUTO.RTL
    LAND = "land"  # AUTO.LAND


class RtlPhase(Enum):
    """The return's steps (rtl_direct.cpp ``RTLState``)."""

    CLIMB = "climb"
    RETURN = "return"
    DESCEND = "descend"  # LOITER_DOWN
    HOLD = "hold"  # LOITER_HOLD (RTL_LAND_DELAY)
    LAND = "land"
    DONE = "done"


@dataclass(frozen=True)
class ItemReached:
    """A mission item was reached (MISSION_ITEM_REACHED.seq)."""

    seq: int
    time_s: float


@dataclass(frozen=True)
class CurrentChanged:
    """The current mission item changed (MISSION_CURRENT.seq)."""

    seq: int
    time_s: float


@dataclass(frozen=True)
class MissionFinished:
    """The mission ran past its last item (MISSION_CURRENT.mission_state COMPLETE)."""

    time_s: float


@dataclass(frozen=True)
class ItemSkipped:
    """An item the navigator cannot fly was skipped (unknown command, bad frame or position)."""

    seq: int
    command: int
    reason: str
    time_s: float


@dataclass(frozen=True)
class ModeChanged:
    """The navigator changed mode on its own (take-off done -> loiter, mission RTL item)."""

    mode: NavMode
    time_s: float


@dataclass(frozen=True)
class Landed:
    """Touchdown detected while landing: the vehicle should disarm (``wants_disarm``)."""

    time_s: float
    pos_ned_m: tuple[float, float, float]


NavEvent = (
    ItemReached
    | CurrentChanged
    | MissionFinished
    | ItemSkipped
    | CameraTrigger
    | ModeChanged
    | Landed
)


# ---------------------------------------------------------------------------------------------
# Smooth motion primitives
# ---------------------------------------------------------------------------------------------

# Minimum-jerk (smoothstep) ramp s(τ) = 10τ³ - 15τ⁴ + 6τ⁵: peak s' = 15/8, peak |s''| = 10/√3.
_RAMP_PEAK_RATE = 15.0 / 8.0
_RAMP_PEAK_CURVE = 10.0 / math.sqrt(3.0)
_ZERO3 = np.zeros(3)
_EPS = 1e-9

Kinematics = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # pos, vel, acc, jerk


def _smoothstep(tau: float) -> tuple[float, float, float, float]:
    """s, s', s'', s''' of the minimum-jerk ramp and S = ∫s, for τ in [0, 1]."""
    t = min(max(tau, 0.0), 1.0)
    s = t**3 * (10 - 15 * t + 6 * t * t)
    ds = 30 * t * t * (1 - t) ** 2
    dds = 60 * t * (1 - t) * (1 - 2 * t)
    integral = t**4 * (2.5 - 3 * t + t * t)
    return integral, s, ds, dds


def _ramp_time(speed: float, acc: float, jerk: float) -> float:
    """Shortest smoothstep ramp 0 -> ``speed`` within ``acc`` and ``jerk``."""
    return max(_RAMP_PEAK_RATE * speed / acc, math.sqrt(_RAMP_PEAK_CURVE * speed / jerk), 1e-3)


class _Line:
    """Rest-to-rest straight move: velocity ramps up, cruises, ramps down (jerk-limited)."""

    def __init__(self, p0: np.ndarray, p1: np.ndarray, speed: float, acc: float, jerk: float):
        start = p0.astype(float)
        self.end = p1.astype(float).copy()
        delta = self.end - start
        self.length = float(np.linalg.norm(delta))
        unit = delta / self.length if self.length > _EPS else np.zeros(3)
        # Start and direction as floats for ``sample`` (125 Hz): four NumPy products of
        # 3-vectors cost more than the move.
        self._start_xyz: tuple[float, ...] = tuple(start.tolist())
        self._unit_xyz: tuple[float, ...] = tuple(unit.tolist())
        if self.length <= _EPS:
            self.speed = self.ramp_s = self.cruise_s = 0.0
            self.duration_s = 0.0
            return
        v = speed
        ramp = _ramp_time(v, acc, jerk)
        if v * ramp > self.length:  # too short to reach the speed: lower it
            v_acc = math.sqrt(self.length * acc / _RAMP_PEAK_RATE)
            v_jerk = (self.length / math.sqrt(_RAMP_PEAK_CURVE / jerk)) ** (2.0 / 3.0)
            v = min(v, v_acc, v_jerk)
            ramp = _ramp_time(v, acc, jerk)
            v = min(v, self.length / ramp)
        self.speed = v
        self.ramp_s = ramp
        self.cruise_s = max((self.length - v * ramp) / v, 0.0)
        self.duration_s = 2 * ramp + self.cruise_s

    def sample(self, t: float) -> Kinematics:
        if self.duration_s <= 0.0 or t >= self.duration_s:
            return self.end.copy(), _ZERO3.copy(), _ZERO3.copy(), _ZERO3.copy()
        v, tr, tc = self.speed, self.ramp_s, self.cruise_s
        if t <= 0.0:
            s = ds = dds = ddds = 0.0
        elif t < tr:
            integral, r, dr, ddr = _smoothstep(t / tr)
            s, ds, dds, ddds = v * tr * integral, v * r, v * dr / tr, v * ddr / tr**2
        elif t < tr + tc:
            s, ds, dds, ddds = v * tr / 2 + v * (t - tr), v, 0.0, 0.0
        else:
            tau = (t - tr - tc) / tr
            integral, r, dr, ddr = _smoothstep(tau)
            s = v * tr / 2 + v * tc + v * tr * (tau - integral)
            ds, dds, ddds = v * (1 - r), -v * dr / tr, -v * ddr / tr**2
        # ``start + s u``, ``ds u``, ... on floats: the same IEEE products and sums, per axis.
        ux, uy, uz = self._unit_xyz
        x0, y0, z0 = self._start_xyz
        return (
            np.array((x0 + s * ux, y0 + s * uy, z0 + s * uz)),
            np.array((ds * ux, ds * uy, ds * uz)),
            np.array((dds * ux, dds * uy, dds * uz)),
            np.array((ddds * ux, ddds * uy, ddds * uz)),
        )


def _quintic(p0: np.ndarray, v0: np.ndarray, a0: np.ndarray, p1: np.ndarray, duration: float):
    """Coefficients c0..c5 of the quintic from (p0, v0, a0) to (p1, 0, 0) over ``duration``."""
    t = duration
    d = p1 - p0
    c3 = (20 * d - 12 * v0 * t - 3 * a0 * t * t) / (2 * t**3)
    c4 = (-30 * d + 16 * v0 * t + 3 * a0 * t * t) / (2 * t**4)
    c5 = (12 * d - 6 * v0 * t - a0 * t * t) / (2 * t**5)
    return (p0, v0, a0 / 2, c3, c4, c5)


def _quintic_eval(c, t: float) -> Kinematics:
    c0, c1, c2, c3, c4, c5 = c
    pos = c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
    vel = c1 + t * (2 * c2 + t * (3 * c3 + t * (4 * c4 + t * 5 * c5)))
    acc = 2 * c2 + t * (6 * c3 + t * (12 * c4 + t * 20 * c5))
    jerk = 6 * c3 + t * (24 * c4 + t * 60 * c5)
    return pos, vel, acc, jerk


class _Brake:
    """Bring a moving setpoint to rest smoothly (quintic from its position, velocity and
    acceleration), like PX4's braking stop point (``calculate_breaking_stop``)."""

    def __init__(self, p0: np.ndarray, v0: np.ndarray, a0: np.ndarray, acc: float, jerk: float):
        speed = float(np.linalg.norm(v0))
        duration = max(
            _RAMP_PEAK_RATE * speed / acc,
            math.sqrt(_RAMP_PEAK_CURVE * speed / jerk),
            2.0 * float(np.linalg.norm(a0)) / jerk,
            0.2,
        )
        for _ in range(40):
            end = p0 + v0 * duration / 2 + a0 * duration**2 / 12
            coeffs = _quintic(p0, v0, a0, end, duration)
            times = np.linspace(0.0, duration, 41)
            peak_acc = max(float(np.linalg.norm(_quintic_eval(coeffs, t)[2])) for t in times)
            if peak_acc <= 1.05 * max(acc, float(np.linalg.norm(a0))):
                break
            duration *= 1.2
        self.coeffs = coeffs
        self.end = end
        self.duration_s = duration

    def sample(self, t: float) -> Kinematics:
        if t >= self.duration_s:
            return self.end.copy(), _ZERO3.copy(), _ZERO3.copy(), _ZERO3.copy()
        return _quintic_eval(self.coeffs, max(t, 0.0))


class _Motion:
    """A chain of segments, then a hold at the end point."""

    def __init__(self, start_s: float, segments: Sequence[_Line | _Brake], hold: np.ndarray):
        self.starts: list[float] = []
        self.segments = list(segments)
        t = start_s
        for seg in self.segments:
            self.starts.append(t)
            t += seg.duration_s
        self.end_s = t
        self.end = hold.astype(float).copy()

    def sample(self, time_s: float) -> Kinematics:
        for start, seg in zip(self.starts, self.segments, strict=True):
            if time_s < start + seg.duration_s:
                return seg.sample(time_s - start)
        return self.end.copy(), _ZERO3.copy(), _ZERO3.copy(), _ZERO3.copy()

    def finished(self, time_s: float) -> bool:
        return time_s >= self.end_s


class _Yaw:
    """Heading setpoint: a quintic turn from the current yaw, rate and acceleration to the
    target, as slow as MPC_YAWRAUTO_MAX / MPC_YAWRAUTO_ACC ask (FlightTaskAuto _limitYawRate)."""

    def __init__(self, yaw: float) -> None:
        self._start_s = 0.0
        self._duration = 0.0
        self._coeffs = None
        self._float_coeffs: tuple[float, ...] = ()  # ``_coeffs`` as floats, for ``sample``
        self._end = yaw

    @property
    def target(self) -> float:
        return self._end

    def sample(self, time_s: float) -> tuple[float, float, float]:
        if self._coeffs is None or time_s >= self._start_s + self._duration:
            return self._end, 0.0, 0.0
        # On the coefficients as floats: the same IEEE operations as on the 1-element arrays.
        pos, vel, acc, _ = _quintic_eval(self._float_coeffs, max(time_s - self._start_s, 0.0))
        return pos, vel, acc

    def turn_to(self, time_s: float, yaw: float, rate_max: float, acc_max: float) -> None:
        y0, r0, a0 = self.sample(time_s)
        target = y0 + math.remainder(yaw - y0, 2 * math.pi)
        if abs(target - self._end) < 1e-6 and self._coeffs is not None:
            return
        delta = abs(target - y0)
        if delta < 1e-6 and abs(r0) < 1e-6:
            self._coeffs, self._end = None, target
            return
        duration = max(
            _RAMP_PEAK_RATE * delta / rate_max,
            math.sqrt(_RAMP_PEAK_CURVE * delta / acc_max),
            2.0 * abs(r0) / acc_max,
            0.05,
        )
        p0, v0, c0 = np.array([y0]), np.array([r0]), np.array([a0])
        p1 = np.array([target])
        for _ in range(40):
            coeffs = _quintic(p0, v0, c0, p1, duration)
            times = np.linspace(0.0, duration, 41)
            peak = max(abs(float(_quintic_eval(coeffs, t)[1][0])) for t in times)
            if peak <= 1.05 * max(rate_max, abs(r0)):
                break
            duration *= 1.2
        self._start_s, self._duration, self._coeffs, self._end = time_s, duration, coeffs, target
        self._float_coeffs = tuple(float(c[0]) for c in coeffs)


def _gradual(x: float, x_low: float, x_high: float, y_low: float, y_high: float) -> float:
    """PX4 ``math::gradual``: y_low below x_low, y_high above x_high, linear in between."""
    if x <= x_low:
        return y_low
    if x >= x_high:
        return y_high
    return y_low + (x - x_low) / (x_high - x_low) * (y_high - y_low)


class _Descent:
    """Descend at the land speed profile until touchdown (FlightTaskAuto _prepareLandSetpoints).

    The vertical setpoint is integrated from the speed profile, ramped in smoothly, and slowed
    to a stop while it runs more than ``_LAG_START_M`` below the vehicle (as PX4's trajectory
    generator slows with tracking error, MPC_XY_ERR_MAX), so after touchdown it rests a little
    below the ground and keeps the vehicle pressed down until it disarms.
    """

    _LAG_START_M = 0.5
    _LAG_STOP_M = 1.5

    def __init__(self, time_s: float, pos: np.ndarray, config: NavigatorConfig) -> None:
        self.config = config
        self.start_s = time_s
        self.last_s = time_s
        self.pos = pos.astype(float).copy()
        self.speed = 0.0
        self.acc = 0.0
        self.touched_down = False
        top = max(config.descent_speed_mps, config.land_speed_mps)
        self.ramp_s = _ramp_time(top, config.acc_down_mps2, config.jerk_mps3)

    def _target_speed(self, down_m: float) -> float:
        c = self.config
        alt2 = min(c.land_alt2_m, c.land_alt1_m)
        return _gradual(-down_m, alt2, c.land_alt1_m, c.land_speed_mps, c.descent_speed_mps)

    def current(self) -> Kinematics:
        vel = np.array([0.0, 0.0, self.speed])
        return self.pos.copy(), vel, np.array([0.0, 0.0, self.acc]), _ZERO3.copy()

    def step(self, time_s: float, vehicle_down_m: float | None) -> Kinematics:
        dt = time_s - self.last_s
        if dt > 0.0:
            _, ramp, _, _ = _smoothstep((time_s - self.start_s) / self.ramp_s)
            lag = 0.0 if vehicle_down_m is None else self.pos[2] - vehicle_down_m
            slow = (lag - self._LAG_START_M) / (self._LAG_STOP_M - self._LAG_START_M)
            follow = 1.0 - min(max(slow, 0.0), 1.0)
            speed = self._target_speed(self.pos[2]) * ramp * follow
            self.acc = (speed - self.speed) / dt
            self.pos[2] += 0.5 * (speed + self.speed) * dt
            self.speed = speed
            self.last_s = time_s
        return self.current()


# ---------------------------------------------------------------------------------------------
# The navigator
# ---------------------------------------------------------------------------------------------

_DO_COMMANDS = frozenset(
    {mi.DO_CHANGE_SPEED, mi.DO_SET_CAM_TRIGG_DIST, mi.IMAGE_START_CAPTURE, mi.IMAGE_STOP_CAPTURE}
)
_POSITION_COMMANDS = frozenset({mi.NAV_WAYPOINT, mi.NAV_LOITER_TIME, mi.NAV_TAKEOFF, mi.NAV_LAND})

_F64 = np.dtype(np.float64)
# The vehicle counts as airborne once this high above home (m); the land detector's limits
# (land_detector_params: LNDMC_Z_VEL_MAX 0.25 m/s doubled for margin, LNDMC_XY_VEL_MAX 1.5 m/s).
_AIRBORNE_HEIGHT_M = 0.5
_LAND_Z_SPEED_MPS = 0.5
_LAND_XY_SPEED_MPS = 1.5
_LAND_LAG_M = 0.3


def _finite(value: float, default: float) -> float:
    return value if isinstance(value, int | float) and math.isfinite(value) else default


@dataclass
class _ItemRun:
    """The mission item being flown and its reaching state (MissionBlock's flags)."""

    index: int
    item: mi.MissionItem
    target: np.ndarray
    acceptance_m: float
    hold_s: float
    yaw_rad: float | None
    position_reached: bool = False
    yaw_reached: bool = False
    reached_s: float = 0.0


class Navigator:
    """PX4's navigator + auto flight tasks for one multicopter (see the module docstring).

    Call one of the mode methods (``takeoff``, ``loiter``, ``land``, ``return_to_launch``,
    ``start_mission``) when the vehicle enters that mode, ``deactivate`` when it leaves the
    auto modes, and ``update`` at the controller rate; drain ``pop_events`` after each update.
    Positions are NED metres around ``home``; heights are above home (the ground at home).
    """

    def __init__(
        self, config: NavigatorConfig, home: Home, camera: CaptureSchedule | None = None
    ) -> None:
        self.config = config
        self.home = home
        self.mode = NavMode.IDLE
        self.rtl_phase: RtlPhase | None = None
        self.landed = True
        self.wants_disarm = False
        self._events: list[NavEvent] = []
        self._time_s = 0.0
        self._motion: _Motion | None = None
        self._descent: _Descent | None = None
        self._descend_when_stopped = False
        self._yaw = _Yaw(0.0)
        self._last_estimate: VehicleState | None = None
        self._last_setpoint: Setpoint | None = None
        self._touchdown_since: float | None = None
        # Mission
        self._items: tuple[mi.MissionItem, ...] = ()
        self._index = 0
        self._reported_current: int | None = None
        self._run: _ItemRun | None = None
        self._pending_current: int | None = None
        self._mission_done = False
        self._mission_speed_mps: float | None = None
        # Take-off and return
        self._takeoff_height_m = 0.0
        self._rtl_height_m = 0.0
        self._phase_target: np.ndarray | None = None
        self._phase_start_s = 0.0
        self.camera = camera if camera is not None else CaptureSchedule()

    # ----- queries -----------------------------------------------------------------------

    @property
    def mission_current(self) -> int:
        """The current mission item's index (MISSION_CURRENT.seq)."""
        return self._index

    @property
    def mission_finished(self) -> bool:
        return self._mission_done

    @property
    def mission_items(self) -> tuple[mi.MissionItem, ...]:
        """The items of the mission last started (empty before any)."""
        return self._items

    @property
    def cruise_speed_mps(self) -> float:
        """The horizontal speed legs are flown at now (mission DO_CHANGE_SPEED or cruise)."""
        if self.mode is NavMode.MISSION and self._mission_speed_mps is not None:
            return self._mission_speed_mps
        return min(self.config.cruise_speed_mps, self.config.xy_speed_max_mps)

    def pop_events(self) -> list[NavEvent]:
        """The events since the last call, oldest first."""
        events, self._events = self._events, []
        return events

    # ----- mode commands -----------------------------------------------------------------

    def deactivate(self) -> None:
        """The vehicle left the auto modes (manual, offboard, disarmed): stop steering."""
        self._set_mode(NavMode.IDLE, None, announce=False)
        self._motion = None
        self._descent = None
        self._descend_when_stopped = False
        self._run = None

    def takeoff(
        self,
        time_s: float,
        estimate: VehicleState,
        altitude_m: float | None = None,
        yaw_rad: float | None = None,
    ) -> None:
        """AUTO.TAKEOFF: climb where the vehicle is to ``altitude_m`` above home (default and
        minimum MIS_TAKEOFF_ALT), then hold there (takeoff.cpp)."""
        self._begin(time_s, estimate)
        self._set_mode(NavMode.TAKEOFF, None, announce=False)
        self.wants_disarm = False
        height = _finite(altitude_m if altitude_m is not None else math.nan, 0.0)
        self._takeoff_height_m = max(height, self.config.takeoff_alt_m)
        pos = self._setpoint_pos(time_s)
        target = np.array([pos[0], pos[1], -self._takeoff_height_m])
        if target[2] >= pos[2]:  # already higher: hold where it is
            target[2] = pos[2]
        self._go(time_s, [target], vertical_speed=self.config.takeoff_speed_mps)
        if yaw_rad is not None and math.isfinite(yaw_rad):
            self._turn(time_s, yaw_rad)

    def loiter(
        self,
        time_s: float,
        estimate: VehicleState,
        position_ned_m: Sequence[float] | None = None,
    ) -> None:
        """AUTO.LOITER: brake and hold where the braking ends, or fly to ``position_ned_m``
        (NaN components: keep the current one) and hold there (loiter.cpp)."""
        self._begin(time_s, estimate)
        self._set_mode(NavMode.LOITER, None, announce=False)
        if position_ned_m is None:
            self._go(time_s, [])
            return
        pos = self._motion_state(time_s)[0]
        goal = np.asarray(position_ned_m, dtype=float).reshape(3)
        target = np.where(np.isfinite(goal), goal, pos)
        self._go(time_s, [target], face=True)

    def land(self, time_s: float, estimate: VehicleState) -> None:
        """AUTO.LAND: brake, then descend where the vehicle is at the land speed (land.cpp)."""
        self._begin(time_s, estimate)
        self._set_mode(NavMode.LAND, None, announce=False)
        self._go(time_s, [])
        self._descend_when_stopped = True

    def return_to_launch(self, time_s: float, estimate: VehicleState) -> None:
        """AUTO.RTL to home: climb, return, (descend and wait,) land (rtl.cpp, rtl_direct.cpp)."""
        self._begin(time_s, estimate)
        self._start_rtl(time_s, announce=False)

    def start_mission(
        self,
        time_s: float,
        estimate: VehicleState,
        items: Sequence[mi.MissionItem],
        start_seq: int = 0,
    ) -> bool:
        """AUTO.MISSION from item ``start_seq``. False (and a hold) for an empty mission or
        a start outside it."""
        self._begin(time_s, estimate)
        self._items = tuple(items)
        self._mission_speed_mps = None
        self._mission_done = False
        self._run = None
        if not self._items or not (0 <= start_seq < len(self._items)):
            self._set_mode(NavMode.LOITER, None, announce=False)
            self._go(time_s, [])
            return False
        self._set_mode(NavMode.MISSION, None, announce=False)
        self.wants_disarm = False
        self._index = start_seq
        self._reported_current = None
        self._start_item(time_s)
        return True

    def mission_problem(
        self, items: Sequence[mi.MissionItem], position_ned_m: np.ndarray
    ) -> str | None:
        """Why ``items`` cannot start from ``position_ned_m``, or None: an empty mission, or a
        first position item MIS_DIST_1WP or farther (PX4 v1.15 FeasibilityChecker::
        checkHorizontalDistanceToFirstWaypoint: a mission stored for another take-off site)."""
        if not items:
            return "no valid mission"
        limit = self.config.first_wp_max_dist_m
        if limit <= 0.0:
            return None
        for item in items:
            if item.command not in _POSITION_COMMANDS:
                continue
            target = self._item_position(item)
            if target is None or not math.isfinite(target[0]):  # lat/lon 0: here
                return None
            distance = math.hypot(*(target[:2] - position_ned_m[:2]))
            if distance < limit:
                return None
            return f"First waypoint too far away: {int(distance)}m, {int(limit)} max"
        return None

    def set_mission_current(self, seq: int) -> bool:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT: fly item ``seq`` next. In a mission
        it takes effect at the next ``update``; otherwise it is where the next start goes."""
        if not (isinstance(seq, int) and 0 <= seq < max(len(self._items), 1)):
            return False
        if self.mode is NavMode.MISSION:
            self._pending_current = seq
        else:
            self._index = seq
            self._mission_done = False
            self._report_current()
        return True

    # ----- the loop ----------------------------------------------------------------------

    def update(self, time_s: float, estimate: VehicleState) -> Setpoint:
        """The setpoint for ``time_s``; advances the mode's logic and queues events."""
        time_s = float(time_s) if math.isfinite(time_s) else self._time_s
        time_s = max(time_s, self._time_s)
        self._time_s = time_s
        est = self._accept_estimate(estimate)
        if est is not None and -est.pos_ned_m[2] > _AIRBORNE_HEIGHT_M and self._descent is None:
            self.landed = False
        if self._motion is None and self._descent is None and est is not None:
            self._begin(time_s, est)
        if self.mode is NavMode.MISSION and self._pending_current is not None:
            self._index, self._pending_current = self._pending_current, None
            self._mission_done = False
            self._go(time_s, [])
            self._start_item(time_s)
        if self._descend_when_stopped and self._motion is not None:
            if self._motion.finished(time_s):
                self._descend_when_stopped = False
                self._descent = _Descent(time_s, self._motion.end, self.config)
        if est is not None:
            if self.mode is NavMode.TAKEOFF:
                self._update_takeoff(time_s, est)
            elif self.mode is NavMode.MISSION:
                self._update_mission(time_s, est)
            elif self.mode is NavMode.RTL:
                self._update_rtl(time_s, est)
            self._update_landing(time_s, est)
            self._events.extend(self.camera.update(time_s, est))
        return self._output(time_s, est)

    # ----- internals: motion -------------------------------------------------------------

    def _accept_estimate(self, estimate: VehicleState) -> VehicleState | None:
        pos = getattr(estimate, "pos_ned_m", None)
        vel = getattr(estimate, "vel_ned_mps", None)
        q = getattr(estimate, "q_frd_to_ned", None)
        if type(pos) is type(vel) is type(q) is np.ndarray and (
            pos.dtype == vel.dtype == q.dtype == _F64
            and pos.shape == vel.shape == (3,)
            and q.shape == (4,)
        ):  # the usual float arrays: the checks below on plain floats, at 125 Hz
            w, x, y, z = q.tolist()
            q_norm2 = w * w + x * x + y * y + z * z
            total = sum(pos.tolist()) + sum(vel.tolist())
            if math.isfinite(total) and math.isfinite(q_norm2) and q_norm2 > 0.25:
                self._last_estimate = estimate
                return estimate
            return None
        try:
            q = np.asarray(estimate.q_frd_to_ned, dtype=float)
            # One sum per vector: finite iff every entry is (short of overflow at 1e308).
            total = float(
                np.add.reduce(np.asarray(estimate.pos_ned_m, dtype=float))
                + np.add.reduce(np.asarray(estimate.vel_ned_mps, dtype=float))
            )
            q_norm2 = float(np.dot(q, q))
            ok = math.isfinite(total) and math.isfinite(q_norm2) and q_norm2 > 0.25
        except (AttributeError, TypeError, ValueError):
            ok = False
        if ok:
            self._last_estimate = estimate
            return estimate
        return None

    def _begin(self, time_s: float, estimate: VehicleState) -> None:
        """Take over: brake from the current setpoint if steering, else start from the
        vehicle's own position and velocity (as a flight task activates)."""
        time_s = max(float(time_s), self._time_s) if math.isfinite(time_s) else self._time_s
        self._time_s = time_s
        est = self._accept_estimate(estimate) or self._last_estimate
        self._run = None
        if est is not None and -float(est.pos_ned_m[2]) > _AIRBORNE_HEIGHT_M:
            self.landed = False
        if self.mode is not NavMode.IDLE and (
            self._motion is not None or self._descent is not None
        ):
            self._go(time_s, [])
            return
        if est is None:
            pos = np.zeros(3) if self._last_setpoint is None else self._last_setpoint.pos_ned_m
            vel = np.zeros(3)
            yaw = 0.0 if self._last_setpoint is None else self._last_setpoint.yaw_rad
        else:
            pos = np.asarray(est.pos_ned_m, dtype=float).copy()
            vel = np.asarray(est.vel_ned_mps, dtype=float).copy()
            yaw = yaw_of(est.q_frd_to_ned)
        self._descent = None
        self._descend_when_stopped = False
        self._touchdown_since = None
        self._yaw = _Yaw(yaw)
        seg: list[_Line | _Brake] = []
        if float(np.linalg.norm(vel)) > 0.05 and not self.landed:
            brake = _Brake(pos, vel, np.zeros(3), self.config.acc_hor_mps2, self.config.jerk_mps3)
            seg.append(brake)
            pos = brake.end
        self._motion = _Motion(time_s, seg, pos)

    def _motion_state(self, time_s: float) -> Kinematics:
        """The setpoint's state now, without advancing a descent."""
        if self._descent is not None:
            return self._descent.current()
        if self._motion is None:
            return np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
        return self._motion.sample(time_s)

    def _setpoint_pos(self, time_s: float) -> np.ndarray:
        """Where the setpoint comes to rest (the current target or the braking point)."""
        if self._motion is None:
            return np.zeros(3)
        return self._motion.end.copy()

    def _go(
        self,
        time_s: float,
        targets: Sequence[np.ndarray],
        speed_mps: float | None = None,
        vertical_speed: float | None = None,
        face: bool = False,
        acceptance_m: float | None = None,
    ) -> None:
        """Plan: brake if moving, then straight legs through ``targets``, then hold."""
        c = self.config
        pos, vel, acc, _ = self._motion_state(time_s)
        self._descent = None
        self._descend_when_stopped = False
        self._touchdown_since = None
        segments: list[_Line | _Brake] = []
        if float(np.linalg.norm(vel)) > 1e-6 or float(np.linalg.norm(acc)) > 1e-6:
            brake = _Brake(pos, vel, acc, c.acc_hor_mps2, c.jerk_mps3)
            segments.append(brake)
            pos = brake.end
        horizontal = speed_mps if speed_mps is not None else self.cruise_speed_mps
        for target in targets:
            target = np.asarray(target, dtype=float)
            if not np.isfinite(target).all():
                continue
            segments.append(self._line(pos, target, horizontal, vertical_speed))
            pos = target
        self._motion = _Motion(time_s, segments, pos)
        if face and targets:
            leg = np.asarray(targets[-1], dtype=float)[:2] - self._motion_state(time_s)[0][:2]
            radius = c.acceptance_radius_m if acceptance_m is None else acceptance_m
            if float(np.linalg.norm(leg)) > radius:
                self._turn(time_s, math.atan2(leg[1], leg[0]))

    def _line(
        self, p0: np.ndarray, p1: np.ndarray, horizontal: float, vertical: float | None
    ) -> _Line:
        c = self.config
        delta = p1 - p0
        length = float(np.linalg.norm(delta))
        if length <= _EPS:
            return _Line(p0, p1, 1.0, 1.0, 1.0)
        h = float(np.linalg.norm(delta[:2])) / length
        z = abs(float(delta[2])) / length
        climbing = delta[2] < 0
        if vertical is None:
            vertical = c.climb_speed_mps if climbing else c.descent_speed_mps
        v_max_z = c.climb_speed_max_mps if climbing else c.descent_speed_max_mps
        vertical = min(vertical, v_max_z)
        acc_z = c.acc_up_mps2 if climbing else c.acc_down_mps2
        horizontal = min(max(horizontal, 0.1), c.xy_speed_max_mps)
        speed = min(horizontal / h if h > 1e-6 else _INF, vertical / z if z > 1e-6 else _INF)
        acc = min(c.acc_hor_mps2 / h if h > 1e-6 else _INF, acc_z / z if z > 1e-6 else _INF)
        return _Line(p0, p1, speed, acc, c.jerk_mps3)

    def _turn(self, time_s: float, yaw_rad: float) -> None:
        c = self.config
        self._yaw.turn_to(
            time_s, yaw_rad, math.radians(c.yaw_rate_max_degps), math.radians(c.yaw_acc_max_degps2)
        )

    def _output(self, time_s: float, est: VehicleState | None) -> Setpoint:
        if self._descent is not None:
            pos, vel, acc, jerk = self._descent.step(
                time_s, None if est is None else float(est.pos_ned_m[2])
            )
        else:
            pos, vel, acc, jerk = self._motion_state(time_s)
        yaw, yaw_rate, _ = self._yaw.sample(time_s)
        pos, vel = np.asarray(pos, dtype=float), np.asarray(vel, dtype=float)
        acc, jerk = np.asarray(acc, dtype=float), np.asarray(jerk, dtype=float)
        setpoint = Setpoint(pos, vel, acc, jerk, math.remainder(yaw, 2 * math.pi), yaw_rate)
        # One sum: finite iff every component is (a sum of finite values overflows only
        # beyond 1e308, far outside any setpoint).
        finite = math.isfinite(
            sum(pos.tolist()) + sum(vel.tolist()) + sum(acc.tolist()) + sum(jerk.tolist())
            + yaw + yaw_rate
        )  # fmt: skip
        if not finite:
            if self._last_setpoint is not None:
                return self._last_setpoint
            setpoint = Setpoint(np.zeros(3))
        self._last_setpoint = setpoint
        return setpoint

    def _set_mode(self, mode: NavMode, time_s: float | None, announce: bool = True) -> None:
        if mode is not NavMode.RTL:
            self.rtl_phase = None
        if mode is not self.mode and announce and time_s is not None:
            self._events.append(ModeChanged(mode, time_s))
        self.mode = mode

    # ----- internals: reaching -----------------------------------------------------------

    def _within(self, est: VehicleState, target: np.ndarray, radius_xy: float) -> bool:
        d = np.asarray(est.pos_ned_m) - target
        return (
            float(np.hypot(d[0], d[1])) <= radius_xy
            and abs(float(d[2])) <= self.config.alt_acceptance_radius_m
        )

    def _motion_done(self, time_s: float) -> bool:
        return self._motion is not None and self._motion.finished(time_s)

    # ----- take-off ----------------------------------------------------------------------

    def _takeoff_reached(self, est: VehicleState, height_m: float) -> bool:
        """Multicopter take-off needs only its altitude (mission_block.cpp)."""
        acceptance = self.config.alt_acceptance_radius_m
        if 0.0 < height_m < acceptance:
            acceptance = height_m / 2.0
        return -float(est.pos_ned_m[2]) > height_m - acceptance

    def _update_takeoff(self, time_s: float, est: VehicleState) -> None:
        target = self._motion.end if self._motion is not None else est.pos_ned_m
        if self._takeoff_reached(est, -float(target[2])) and self._motion_done(time_s):
            self._set_mode(NavMode.LOITER, time_s)

    # ----- landing -----------------------------------------------------------------------

    def _update_landing(self, time_s: float, est: VehicleState) -> None:
        """A small land detector (land_detector MulticopterLandDetector): while descending,
        the vehicle stopped and the setpoint runs below it for LNDMC_TRIG_TIME."""
        if self._descent is None or self._descent.touched_down:
            return
        vel = np.asarray(est.vel_ned_mps)
        lag = float(self._descent.pos[2] - est.pos_ned_m[2])
        still = (
            abs(float(vel[2])) < _LAND_Z_SPEED_MPS
            and float(np.hypot(vel[0], vel[1])) < _LAND_XY_SPEED_MPS
            and lag > _LAND_LAG_M
        )
        if not still:
            self._touchdown_since = None
            return
        if self._touchdown_since is None:
            self._touchdown_since = time_s
        if time_s - self._touchdown_since < self.config.land_trigger_time_s:
            return
        self._descent.touched_down = True
        self.landed = True
        self.wants_disarm = True
        pos = np.asarray(est.pos_ned_m, dtype=float)
        self._events.append(Landed(time_s, (float(pos[0]), float(pos[1]), float(pos[2]))))
        self.camera.stop()
        if self.mode is NavMode.RTL:
            self.rtl_phase = RtlPhase.DONE
        elif self.mode is NavMode.MISSION and self._run is not None:
            self._complete_item(time_s)

    # ----- return ------------------------------------------------------------------------

    def _return_height(self, est: VehicleState) -> float:
        """rtl.cpp ``calculate_return_alt_from_cone_half_angle``, heights above home."""
        c = self.config
        current = -float(est.pos_ned_m[2])
        dist = float(np.hypot(est.pos_ned_m[0], est.pos_ned_m[1]))
        if c.rtl_cone_ang_deg <= 0.0:
            return max(current, c.rtl_return_alt_m)
        height = c.rtl_return_alt_m
        if dist <= c.acceptance_radius_m:
            height = 2.0 * dist
        else:
            if dist <= c.rtl_min_dist_m:
                half_angle = math.radians(min(max(c.rtl_cone_ang_deg, 1.0), 89.0))
                height = min(dist / math.tan(half_angle), height)
            height = max(height, 2.0 * c.acceptance_radius_m)
        return max(height, current)

    def _start_rtl(self, time_s: float, announce: bool) -> None:
        self._set_mode(NavMode.RTL, time_s, announce=announce)
        self.wants_disarm = False
        est = self._last_estimate
        if est is None or self.landed:
            self.rtl_phase = RtlPhase.DONE  # never return from the ground (rtl.cpp)
            self._go(time_s, [])
            return
        self._rtl_height_m = self._return_height(est)
        if -float(est.pos_ned_m[2]) < self._rtl_height_m:
            self._rtl_enter(time_s, RtlPhase.CLIMB)
        else:
            self._rtl_enter(time_s, RtlPhase.RETURN)

    def _rtl_enter(self, time_s: float, phase: RtlPhase) -> None:
        c = self.config
        self.rtl_phase = phase
        self._phase_start_s = time_s
        rest = self._setpoint_pos(time_s)
        if phase is RtlPhase.CLIMB:
            self._phase_target = np.array([rest[0], rest[1], -self._rtl_height_m])
            self._go(time_s, [self._phase_target])
        elif phase is RtlPhase.RETURN:
            self._phase_target = np.array([0.0, 0.0, -self._rtl_height_m])
            self._go(time_s, [self._phase_target], speed_mps=c.cruise_speed_mps, face=True)
        elif phase is RtlPhase.DESCEND:
            height = min(c.rtl_descend_alt_m, self._rtl_height_m)
            self._phase_target = np.array([0.0, 0.0, -height])
            self._go(time_s, [self._phase_target])
        elif phase is RtlPhase.HOLD:
            self._go(time_s, [])
        elif phase is RtlPhase.LAND:
            self._go(time_s, [])
            self._descend_when_stopped = True

    def _update_rtl(self, time_s: float, est: VehicleState) -> None:
        c = self.config
        phase = self.rtl_phase
        target = self._phase_target
        if phase is RtlPhase.CLIMB and target is not None:
            if self._within(est, target, _INF) and self._motion_done(time_s):
                self._rtl_enter(time_s, RtlPhase.RETURN)
        elif phase is RtlPhase.RETURN and target is not None:
            if self._within(est, target, c.acceptance_radius_m) and self._motion_done(time_s):
                wait = abs(c.rtl_land_delay_s) > 1e-6
                self._rtl_enter(time_s, RtlPhase.DESCEND if wait else RtlPhase.LAND)
        elif phase is RtlPhase.DESCEND and target is not None:
            if self._within(est, target, _INF) and self._motion_done(time_s):
                self._rtl_enter(time_s, RtlPhase.HOLD)
        elif phase is RtlPhase.HOLD:
            delay = c.rtl_land_delay_s
            if delay >= 0.0 and time_s - self._phase_start_s >= delay:
                self._rtl_enter(time_s, RtlPhase.LAND)

    # ----- mission -----------------------------------------------------------------------

    def _report_current(self) -> None:
        if self._reported_current != self._index:
            self._reported_current = self._index
            self._events.append(CurrentChanged(self._index, self._time_s))

    def _item_position(self, item: mi.MissionItem) -> np.ndarray | None:
        """The item's NED position; NaN north/east for lat/lon 0 (here), NaN down for a
        non-finite altitude (keep). None for a frame the vehicle cannot use."""
        if item.frame not in mi.GLOBAL_FRAMES:
            return None
        lat, lon = item.lat_deg, item.lon_deg
        no_position = item.x == 0 and item.y == 0
        if not no_position and not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return None
        alt = float(item.z)
        relative = item.frame in mi.RELATIVE_ALT_FRAMES
        alt_amsl = alt + self.home.alt_m if relative else alt
        if not math.isfinite(alt_amsl):
            alt_amsl = self.home.alt_m
            down = math.nan
        else:
            down = -(alt_amsl - self.home.alt_m)
        if no_position:
            return np.array([math.nan, math.nan, down])
        ned = geodetic_to_ned(lat, lon, alt_amsl, self.home)
        return np.array([ned[0], ned[1], down])

    def _start_item(self, time_s: float) -> None:
        """Make ``_index`` current and start it; DO items run at once and the mission moves
        on (Mission::set_mission_items), until a position item or the end."""
        for _ in range(len(self._items) + 1):
            if self._index >= len(self._items):
                self._finish_mission(time_s)
                return
            self._report_current()
            item = self._items[self._index]
            if item.command in _DO_COMMANDS:
                self._do_command(time_s, item)
                self._events.append(ItemReached(item.seq, time_s))
                self._index += 1
                continue
            if item.command == mi.NAV_RETURN_TO_LAUNCH:
                self._events.append(ItemReached(item.seq, time_s))
                last = self._index == len(self._items) - 1
                self._run = None
                self._start_rtl(time_s, announce=True)
                if last:
                    self._mission_done = True
                    self._events.append(MissionFinished(time_s))
                return
            if item.command in _POSITION_COMMANDS:
                if self._start_position_item(time_s, item):
                    return
                self._index += 1
                continue
            self._skip(time_s, item, "unsupported command")
            self._index += 1
        self._finish_mission(time_s)

    def _skip(self, time_s: float, item: mi.MissionItem, reason: str) -> None:
        self._events.append(ItemSkipped(item.seq, item.command, reason, time_s))

    def _start_position_item(self, time_s: float, item: mi.MissionItem) -> bool:
        c = self.config
        goal = self._item_position(item)
        if goal is None:
            self._skip(time_s, item, f"unsupported frame {item.frame} or position")
            return False
        rest = self._setpoint_pos(time_s)
        target = np.where(np.isfinite(goal), goal, rest)
        command = item.command
        acceptance = _finite(item.param2, 0.0) if command == mi.NAV_WAYPOINT else 0.0
        if not acceptance > 0.0:
            acceptance = c.acceptance_radius_m
        hold = 0.0
        if command in (mi.NAV_WAYPOINT, mi.NAV_LOITER_TIME):
            hold = max(_finite(item.param1, 0.0), 0.0)
        yaw = None  # LOITER_TIME's param4 is the exit-xtrack flag, not a heading
        if command == mi.NAV_WAYPOINT and math.isfinite(item.param4):
            yaw = math.radians(item.param4)
        if command == mi.NAV_TAKEOFF:
            height = -float(goal[2]) if math.isfinite(goal[2]) else 0.0
            target = np.array([rest[0], rest[1], -max(height, c.takeoff_alt_m)])
            self._go(time_s, [target], vertical_speed=c.takeoff_speed_mps)
        elif command == mi.NAV_LAND:
            land_at = np.array([target[0], target[1], rest[2]])
            moves = []
            if float(np.hypot(*(land_at[:2] - rest[:2]))) > c.acceptance_radius_m:
                moves = [land_at]
            self._go(time_s, moves, face=True)
            target = land_at
            self._descend_when_stopped = True
        else:
            targets = [target]
            if self.landed:  # PX4 inserts a take-off before the first position item
                climb = max(-float(target[2]), c.takeoff_alt_m)
                targets = [np.array([rest[0], rest[1], -climb]), target]
            self._go(
                time_s,
                targets,
                face=yaw is None,
                acceptance_m=acceptance,
                vertical_speed=c.takeoff_speed_mps if self.landed else None,
            )
        if yaw is not None:
            self._turn(time_s, yaw)
        self._run = _ItemRun(self._index, item, target, acceptance, hold, yaw)
        return True

    def _do_command(self, time_s: float, item: mi.MissionItem) -> None:
        c = self.config
        if item.command == mi.DO_CHANGE_SPEED:
            speed = item.param2
            if math.isfinite(speed) and speed > 0.0 and _finite(item.param1, 1.0) in (0, 1):
                self._mission_speed_mps = min(speed, c.xy_speed_max_mps)
            elif math.isfinite(speed) and round(speed) == -2:
                self._mission_speed_mps = None
        elif item.command == mi.DO_SET_CAM_TRIGG_DIST:
            self.camera.set_distance(item.param1, item.param3, time_s, self._last_estimate)
        elif item.command == mi.IMAGE_START_CAPTURE:
            self.camera.start_interval(item.param2, item.param3, time_s)
        elif item.command == mi.IMAGE_STOP_CAPTURE:
            self.camera.stop_interval()

    def _update_mission(self, time_s: float, est: VehicleState) -> None:
        run = self._run
        if run is None or self._mission_done:
            return
        command = run.item.command
        if command == mi.NAV_LAND:
            return  # reached when landed (_update_landing)
        if not run.position_reached:
            if command == mi.NAV_TAKEOFF:
                reached = self._takeoff_reached(est, -float(run.target[2]))
            else:
                reached = self._within(est, run.target, run.acceptance_m)
            if reached:
                run.position_reached = True
                run.reached_s = time_s
        if run.position_reached and not run.yaw_reached:
            if run.yaw_rad is None or command == mi.NAV_TAKEOFF:
                run.yaw_reached = True
            else:
                error = abs(math.remainder(run.yaw_rad - yaw_of(est.q_frd_to_ned), 2 * math.pi))
                timeout = self.config.yaw_timeout_s
                # MIS_YAW_TMT > 0 ignores a heading the item does not force (mission_block.cpp)
                if error < math.radians(self.config.yaw_error_deg) or timeout >= 1e-6:
                    run.yaw_reached = True
        if not (run.position_reached and run.yaw_reached):
            return
        if time_s - run.reached_s < run.hold_s or not self._motion_done(time_s):
            return
        self._complete_item(time_s)

    def _complete_item(self, time_s: float) -> None:
        run = self._run
        if run is None:
            return
        self._events.append(ItemReached(run.item.seq, time_s))
        self._run = None
        if run.item.command == mi.NAV_LAND:
            self._finish_mission(time_s)
            return
        self._index += 1
        self._start_item(time_s)

    def _finish_mission(self, time_s: float) -> None:
        if self._mission_done:
            return
        self._mission_done = True
        self._index = max(min(self._index, len(self._items) - 1), 0)
        self._events.append(MissionFinished(time_s))
        if self._descent is None and not self._descend_when_stopped:
            self._go(time_s, [])  # hold at the end (PX4 loiters after the last item)


__all__ = [
    "NAVIGATOR_PARAMS",
    "CameraTrigger",
    "CurrentChanged",
    "ItemReached",
    "ItemSkipped",
    "Landed",
    "MissionFinished",
    "ModeChanged",
    "NavEvent",
    "NavMode",
    "Navigator",
    "NavigatorConfig",
    "RtlPhase",
]
