"""Arming state, flight mode and failsafes, as PX4's commander keeps them.

Sources (PX4-Autopilot): ``src/modules/commander/Commander.cpp`` (``arm``, ``disarm``,
``handle_command`` for COMPONENT_ARM_DISARM / DO_SET_MODE / NAV_LAND, auto-disarm),
``commander/failsafe/framework.cpp`` (delayed Hold, action fallbacks, user take-over),
``commander/failsafe/failsafe.cpp`` (offboard-loss and battery actions),
``HealthAndArmingChecks/checks/offboardCheck.cpp`` (offboard signal = setpoints newer than
COM_OF_LOSS_T), ``commander_params.c`` (defaults), ``streams/HEARTBEAT.hpp`` (system_status).

What this does:

- ``arm``: refused with TEMPORARILY_REJECTED (PX4 maps every TRANSITION_DENIED to it) and a
  "Preflight Fail: …" STATUSTEXT per failed check: gyro/accel/mag/baro, a valid local position
  estimate, a GPS fix unless COM_ARM_WO_GPS allows arming without (1 warns, 2 skips), battery
  not critical, the current mode able to run (e.g. OFFBOARD needs a live setpoint stream,
  Return/Land prevent arming). Arming while armed is ACCEPTED and does nothing, as PX4
  (TRANSITION_NOT_CHANGED). ``force`` (param2 = 21196) skips the checks.
- ``disarm``: refused in the air ("Disarming denied: not landed") unless forced.
- ``request_mode``: always allowed while disarmed (PX4 ``UserModeIntention::change``); armed,
  the mode's requirements must hold (OFFBOARD: a stream older than ``offboard_proof_of_life_s``
  and newer than COM_OF_LOSS_T; AUTO modes: position; Return: home). AUTO_LAND is always
  accepted (Commander.cpp forces it).
- ``update`` runs the timers: auto-disarm COM_DISARM_LAND s after landing and
  COM_DISARM_PRFLT s after arming without takeoff; offboard loss after COM_OF_LOSS_T and the
  battery warnings → failsafe actions. As PX4's failsafe framework, an action stronger than
  Hold first holds for COM_FAIL_ACT_T (AUTO_LOITER), then switches; a mode that cannot run
  falls through Hold → Return → Land (Land stands for Descend). Disarming or a user mode change
  ends the failsafe, and the mode returns to the user's.

Offboard loss action (COM_OBL_RC_ACT): 0 Position, 1 Altitude, 2 Stabilized need a pilot, and
the sim has no RC, so like PX4's fallback chain they become Hold; 3 Return, 4 Land, 5 Hold.

Battery (COM_LOW_BAT_ACT): low warns; critical warns (0), lands (2) or returns (3); emergency
warns (0) or lands (2, 3). (PX4's old value 1 "Return" acts as 3.)

No RC is modelled: MANUAL and POSCTL need no manual-control input here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from enum import IntEnum, IntFlag

from sitl.vehicle.battery import BatteryWarning
from sitl.vehicle.modes import FlightMode
from sitl.vehicle.params import ParamStore

FORCE_MAGIC = 21196  # COMPONENT_ARM_DISARM param2 that forces (Commander.cpp)
OFFBOARD_STREAM_GAP_S = 0.5  # PX4 docs: proof of life at >= 2 Hz


class CommandResult(IntEnum):
    """MAV_RESULT."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    CANCELLED = 6


class Severity(IntEnum):
    """MAV_SEVERITY (STATUSTEXT.severity)."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


class SystemStatus(IntEnum):
    """MAV_STATE (HEARTBEAT.system_status)."""

    UNINIT = 0
    BOOT = 1
    CALIBRATING = 2
    STANDBY = 3
    ACTIVE = 4
    CRITICAL = 5
    EMERGENCY = 6
    POWEROFF = 7
    FLIGHT_TERMINATION = 8


class SensorBit(IntFlag):
    """MAV_SYS_STATUS_SENSOR bits used by the vehicle (MAVLink common.xml)."""

    GYRO_3D = 0x1
    ACCEL_3D = 0x2
    MAG_3D = 0x4
    ABSOLUTE_PRESSURE = 0x8
    GPS = 0x20
    ANGULAR_RATE_CONTROL = 0x400
    ATTITUDE_STABILIZATION = 0x800
    YAW_POSITION = 0x1000
    Z_ALTITUDE_CONTROL = 0x2000
    XY_POSITION_CONTROL = 0x4000
    MOTOR_OUTPUTS = 0x8000
    AHRS = 0x200000
    BATTERY = 0x2000000
    PREARM_CHECK = 0x10000000


class FailsafeAction(IntEnum):
    """PX4 failsafe actions the sim supports, in PX4's severity order."""

    NONE = 0
    WARN = 1
    HOLD = 2
    RTL = 3
    LAND = 4
    DISARM = 5


_MODE_OF_ACTION = {
    FailsafeAction.HOLD: FlightMode.AUTO_LOITER,
    FailsafeAction.RTL: FlightMode.AUTO_RTL,
    FailsafeAction.LAND: FlightMode.AUTO_LAND,
}
_OFFBOARD_LOSS_ACTION = {  # COM_OBL_RC_ACT → action (0-2 need RC: PX4 falls back to Hold)
    0: FailsafeAction.HOLD,
    1: FailsafeAction.HOLD,
    2: FailsafeAction.HOLD,
    3: FailsafeAction.RTL,
    4: FailsafeAction.LAND,
    5: FailsafeAction.HOLD,
}
MODE_NAMES = {  # PX4's user-facing names (commander/px4_custom_mode.h, mode_util)
    FlightMode.MANUAL: "Manual",
    FlightMode.POSCTL: "Position",
    FlightMode.OFFBOARD: "Offboard",
    FlightMode.AUTO_TAKEOFF: "Takeoff",
    FlightMode.AUTO_LOITER: "Hold",
    FlightMode.AUTO_MISSION: "Mission",
    FlightMode.AUTO_RTL: "Return",
    FlightMode.AUTO_LAND: "Land",
}


@dataclass(frozen=True)
class Event:
    """A state change worth a STATUSTEXT."""

    time_s: float
    severity: Severity
    text: str


@dataclass(frozen=True)
class SysStatusBits:
    """SYS_STATUS onboard_control_sensors_present / _enabled / _health."""

    present: int
    enabled: int
    health: int


@dataclass(frozen=True)
class Health:
    """What the vehicle's sensors and estimator report; defaults describe a healthy vehicle."""

    gyro: bool = True
    accel: bool = True
    mag: bool = True
    baro: bool = True
    gps: bool = True  # 3D fix good enough to navigate
    local_position_valid: bool = True
    global_position_valid: bool = True
    home_set: bool = True
    battery_warning: BatteryWarning = BatteryWarning.NONE
    battery_present: bool = True

    @classmethod
    def none(cls) -> Health:
        """Nothing known yet (before the first sensor data)."""
        flags: dict[str, bool] = {f.name: False for f in fields(cls) if f.name != "battery_warning"}
        return cls(**flags)  # type: ignore[arg-type]  # every field but the warning is a flag

    @property
    def attitude_valid(self) -> bool:
        return self.gyro and self.accel

    def sys_status_bits(
        self,
        prearm_ok: bool = False,
        armed: bool = False,
        mode: FlightMode | None = None,
    ) -> SysStatusBits:
        """SYS_STATUS bitmasks as PX4 fills them (``HealthAndArmingChecks``/commander).

        Sensors are present, enabled and healthy as reported; AHRS is healthy with a valid
        attitude; the control loops are present and enabled by the mode (position loops in
        position-controlled modes); motor outputs enabled when armed; PREARM_CHECK is always
        present and enabled, healthy when ``prearm_ok``. MAVSDK's ``health_all_ok`` needs the
        gyro, accel, mag and GPS bits, plus LOCAL_POSITION_NED and HOME_POSITION messages.
        """
        present = enabled = health = 0

        def put(bit: SensorBit, is_present: bool, is_enabled: bool, healthy: bool) -> None:
            nonlocal present, enabled, health
            value = int(bit)  # plain ints: IntFlag arithmetic costs a Python call per operation
            if is_present:
                present |= value
            if is_present and is_enabled:
                enabled |= value
            if is_present and healthy:
                health |= value

        put(SensorBit.GYRO_3D, True, True, self.gyro)
        put(SensorBit.ACCEL_3D, True, True, self.accel)
        put(SensorBit.MAG_3D, True, True, self.mag)
        put(SensorBit.ABSOLUTE_PRESSURE, True, True, self.baro)
        put(SensorBit.GPS, True, True, self.gps)
        put(SensorBit.AHRS, True, True, self.attitude_valid)
        put(SensorBit.BATTERY, self.battery_present, True,
            self.battery_warning < BatteryWarning.CRITICAL)  # fmt: skip
        position_loops = mode is not None and mode not in (FlightMode.MANUAL, FlightMode.OFFBOARD)
        for bit in (SensorBit.ANGULAR_RATE_CONTROL, SensorBit.ATTITUDE_STABILIZATION):
            put(bit, True, armed, True)
        for bit in (SensorBit.YAW_POSITION, SensorBit.Z_ALTITUDE_CONTROL,
                    SensorBit.XY_POSITION_CONTROL):  # fmt: skip
            put(bit, True, armed and position_loops, True)
        put(SensorBit.MOTOR_OUTPUTS, True, armed, True)
        put(SensorBit.PREARM_CHECK, True, True, prearm_ok)
        return SysStatusBits(int(present), int(enabled), int(health))


@dataclass
class _Failsafe:
    cause: str
    action: FailsafeAction
    started_s: float


class Commander:
    """The vehicle's arming state machine, mode and failsafes."""

    def __init__(
        self,
        params: ParamStore,
        initial_mode: FlightMode = FlightMode.POSCTL,
        offboard_proof_of_life_s: float = 0.5,
    ) -> None:
        self.params = params
        self.armed = False
        self.user_mode = initial_mode  # what the user asked for (PX4 user intention)
        self.mode = initial_mode  # what flies (PX4 nav_state)
        self.offboard_proof_of_life_s = offboard_proof_of_life_s
        self.armed_time_s: float | None = None
        self.taken_off = False
        self.last_arming_failures: list[str] = []
        self._events: list[Event] = []
        self._health = Health.none()
        self._was_landed = True
        self._landed_since_s: float | None = None
        self._sp_first_s: float | None = None  # start of the current setpoint stream
        self._sp_last_s: float | None = None
        self._failsafes: dict[str, _Failsafe] = {}
        self._delay_until_s: float | None = None
        self._battery_reacted = BatteryWarning.NONE
        self._now_s = 0.0  # latest time seen, for queries that take none

    # --- events -----------------------------------------------------------------------------
    def _event(self, time_s: float, severity: Severity, text: str) -> None:
        self._events.append(Event(time_s, severity, text))

    def pop_events(self) -> list[Event]:
        """Events since the last call, oldest first (the STATUSTEXT queue)."""
        events, self._events = self._events, []
        return events

    # --- HEARTBEAT --------------------------------------------------------------------------
    @property
    def failsafe_active(self) -> bool:
        return self.armed and self._selected_action() >= FailsafeAction.HOLD

    @property
    def system_status(self) -> SystemStatus:
        """STANDBY disarmed, ACTIVE armed, CRITICAL armed in a failsafe."""
        if not self.armed:
            return SystemStatus.STANDBY
        return SystemStatus.CRITICAL if self.failsafe_active else SystemStatus.ACTIVE

    @property
    def base_mode(self) -> int:
        return self.mode.base_mode(self.armed)

    @property
    def custom_mode(self) -> int:
        return self.mode.custom_mode

    def sys_status_bits(
        self, health: Health | None = None, time_s: float | None = None
    ) -> SysStatusBits:
        """SYS_STATUS bitmasks, with PREARM_CHECK healthy when the arming checks pass."""
        h = health or self._health
        t = time_s if time_s is not None else self._now_s
        prearm = not self._arming_failures(h, t, warn_events=False)
        return h.sys_status_bits(prearm_ok=prearm, armed=self.armed, mode=self.mode)

    # --- offboard ---------------------------------------------------------------------------
    def offboard_setpoint(self, time_s: float) -> None:
        """Record a valid offboard setpoint (SET_ATTITUDE_TARGET etc.) received at ``time_s``."""
        if not math.isfinite(time_s):
            return
        if self._sp_last_s is None or time_s - self._sp_last_s > OFFBOARD_STREAM_GAP_S:
            self._sp_first_s = time_s
        self._sp_last_s = max(time_s, self._sp_last_s or time_s)

    def offboard_signal_ok(self, time_s: float) -> bool:
        """PX4 offboardCheck: the last setpoint is newer than COM_OF_LOSS_T."""
        if self._sp_last_s is None:
            return False
        return time_s - self._sp_last_s < max(self.params.get_float("COM_OF_LOSS_T"), 1e-3)

    def offboard_stream_ready(self, time_s: float) -> bool:
        """Signal ok and streaming for at least ``offboard_proof_of_life_s`` (proof of life)."""
        return (
            self.offboard_signal_ok(time_s)
            and self._sp_first_s is not None
            and time_s - self._sp_first_s >= self.offboard_proof_of_life_s
        )

    # --- mode requirements ------------------------------------------------------------------
    def _mode_unavailable(
        self, mode: FlightMode, health: Health, time_s: float, mission_problem: str | None = None
    ) -> str | None:
        """Why ``mode`` cannot run now (PX4 mode_requirements), or None."""
        if mode is FlightMode.MANUAL:
            return None if health.attitude_valid else "no attitude estimate"
        if not health.attitude_valid:
            return "no attitude estimate"
        if mode is FlightMode.OFFBOARD:
            return None if self.offboard_stream_ready(time_s) else "no offboard signal"
        if mode in (FlightMode.POSCTL, FlightMode.AUTO_TAKEOFF, FlightMode.AUTO_LAND):
            return None if health.local_position_valid else "no valid local position"
        if not health.global_position_valid:
            return "no valid global position"
        if mode in (FlightMode.AUTO_RTL, FlightMode.AUTO_MISSION) and not health.home_set:
            return "no home position"
        if mode is FlightMode.AUTO_MISSION and mission_problem is not None:
            return mission_problem
        return None

    # --- arming -----------------------------------------------------------------------------
    def _arming_failures(self, health: Health, time_s: float, warn_events: bool) -> list[str]:
        failures = []
        for ok, text in (
            (health.gyro, "Gyro Sensor 0 missing"),
            (health.accel, "Accel Sensor 0 missing"),
            (health.mag, "Compass Sensor 0 missing"),
            (health.baro, "Barometer 0 missing"),
            (health.local_position_valid, "No valid position estimate"),
        ):
            if not ok:
                failures.append(text)
        if not health.gps:
            gps_check = self.params.get_int("COM_ARM_WO_GPS")
            if gps_check == 0:
                failures.append("GPS fix too low")
            elif gps_check == 1 and warn_events:
                self._event(time_s, Severity.WARNING, "Preflight: GPS fix too low")
        if health.battery_warning >= BatteryWarning.CRITICAL:
            failures.append("Critical battery level" if health.battery_warning
                            == BatteryWarning.CRITICAL else "Emergency battery level")  # fmt: skip
        if self.mode in (FlightMode.AUTO_RTL, FlightMode.AUTO_LAND):
            failures.append(f"Arming not possible in {MODE_NAMES[self.mode]} mode")
        else:
            reason = self._mode_unavailable(self.mode, health, time_s)
            if reason is not None:
                failures.append(f"{MODE_NAMES[self.mode]} mode not available: {reason}")
        return failures

    def arming_failures(self, health: Health, time_s: float) -> list[str]:
        """The reasons arming would be refused now (empty when it would pass)."""
        return self._arming_failures(health, time_s, warn_events=False)

    def arm(self, time_s: float, health: Health, force: bool = False) -> CommandResult:
        """COMPONENT_ARM_DISARM param1 = 1 (Commander.cpp ``arm``)."""
        self._health = health
        if self.armed:
            return CommandResult.ACCEPTED  # TRANSITION_NOT_CHANGED
        if not force:
            failures = self._arming_failures(health, time_s, warn_events=True)
            self.last_arming_failures = failures
            if failures:
                for text in failures:
                    self._event(time_s, Severity.CRITICAL, f"Preflight Fail: {text}")
                return CommandResult.TEMPORARILY_REJECTED
        self.last_arming_failures = []
        self.armed = True
        self.armed_time_s = time_s
        self.taken_off = False
        self._was_landed = True
        self._landed_since_s = None
        self._clear_failsafes()
        self._event(time_s, Severity.INFO, "Armed by external command")
        return CommandResult.ACCEPTED

    def disarm(self, time_s: float, landed: bool, force: bool = False) -> CommandResult:
        """COMPONENT_ARM_DISARM param1 = 0; refused in the air unless forced (21196)."""
        if not self.armed:
            return CommandResult.ACCEPTED
        if not force and not landed:
            self._event(time_s, Severity.CRITICAL, "Disarming denied: not landed")
            return CommandResult.TEMPORARILY_REJECTED
        self._disarm(time_s, "external command")
        return CommandResult.ACCEPTED

    def _disarm(self, time_s: float, reason: str) -> None:
        self.armed = False
        self.armed_time_s = None
        self.taken_off = False
        self._landed_since_s = None
        self._clear_failsafes()
        self._battery_reacted = BatteryWarning.NONE
        self.mode = self.user_mode
        self._event(time_s, Severity.INFO, f"Disarmed by {reason}")

    # --- modes ------------------------------------------------------------------------------
    def request_mode(
        self,
        mode: FlightMode,
        time_s: float,
        health: Health | None = None,
        mission_problem: str | None = None,
    ) -> CommandResult:
        """DO_SET_MODE / NAV_TAKEOFF / NAV_LAND / NAV_RETURN_TO_LAUNCH: ACCEPTED or
        TEMPORARILY_REJECTED (with a STATUSTEXT), as PX4's ``UserModeIntention::change``."""
        if health is not None:
            self._health = health
        if self.armed and mode is not FlightMode.AUTO_LAND:
            reason = self._mode_unavailable(mode, self._health, time_s, mission_problem)
            if reason is not None:
                self._event(
                    time_s,
                    Severity.CRITICAL,
                    f"Switching to {MODE_NAMES[mode]} is currently not possible: {reason}",
                )
                return CommandResult.TEMPORARILY_REJECTED
        self._clear_failsafes()  # a user mode change takes over from a failsafe
        changed = mode is not self.mode
        self.user_mode = self.mode = mode
        if changed:
            self._event(time_s, Severity.INFO, f"Mode: {MODE_NAMES[mode]}")
        return CommandResult.ACCEPTED

    def handle_set_mode(
        self, base_mode: float, main_mode: float, sub_mode: float, time_s: float,
        health: Health | None = None, mission_problem: str | None = None,
    ) -> CommandResult:  # fmt: skip
        """MAV_CMD_DO_SET_MODE params 1-3, decoded as Commander.cpp does; ``mission_problem``
        (why the stored mission cannot fly, None if it can) matters for AUTO.MISSION."""
        values = (base_mode, main_mode, sub_mode)
        if not all(math.isfinite(v) for v in values[:2]):
            return CommandResult.DENIED
        base, main = int(base_mode), int(main_mode)
        sub = int(sub_mode) if math.isfinite(sub_mode) else 0
        if base & 1:  # CUSTOM_MODE_ENABLED
            mode = FlightMode.from_px4(main, sub)
        else:
            mode = FlightMode.from_base_mode(base)
        if mode is None:
            self._event(time_s, Severity.CRITICAL, "Unsupported mode")
            return CommandResult.UNSUPPORTED
        return self.request_mode(mode, time_s, health, mission_problem)

    # --- failsafes --------------------------------------------------------------------------
    def _clear_failsafes(self) -> None:
        self._failsafes.clear()
        self._delay_until_s = None

    def _selected_action(self) -> FailsafeAction:
        if not self._failsafes:  # the usual case (the heartbeat asks at the telemetry rate)
            return FailsafeAction.NONE
        return max((f.action for f in self._failsafes.values()), default=FailsafeAction.NONE)

    def _add_failsafe(self, time_s: float, cause: str, action: FailsafeAction) -> None:
        if action <= FailsafeAction.WARN:
            return
        executing = self._selected_action()
        self._failsafes[cause] = _Failsafe(cause, action, time_s)
        delay = self.params.get_float("COM_FAIL_ACT_T")
        # framework.cpp: the Hold delay starts with the first failsafe, never for Disarm, and
        # not while an action stronger than Hold already runs.
        start_delay = (
            delay > 0.1
            and action not in (FailsafeAction.HOLD, FailsafeAction.DISARM)
            and executing <= FailsafeAction.HOLD
            and self._delay_until_s is None
        )
        selected = self._selected_action()
        name = self._action_name(selected)
        if start_delay:
            self._delay_until_s = time_s + delay
            self._event(time_s, Severity.CRITICAL,
                        f"{cause}: switching to {name} in {delay:.0f} seconds")  # fmt: skip
            self._event(time_s, Severity.CRITICAL,
                        f"Failsafe activated: entering Hold for {delay:.0f} seconds")  # fmt: skip
        else:
            self._event(time_s, Severity.CRITICAL, f"{cause}: switching to {name}")
            self._event(time_s, Severity.CRITICAL, "Failsafe activated")
        self._apply_failsafe(time_s)

    def _action_name(self, action: FailsafeAction) -> str:
        if action is FailsafeAction.DISARM:
            return "Disarm"
        return MODE_NAMES[self._fallback_mode(action)]

    def _fallback_mode(self, action: FailsafeAction) -> FlightMode:
        """framework.cpp ``getSelectedAction``: fall through Hold → Return → Land."""
        chain = [FailsafeAction.HOLD, FailsafeAction.RTL, FailsafeAction.LAND]
        for candidate in chain[chain.index(action) :] if action in chain else chain:
            mode = _MODE_OF_ACTION[candidate]
            if candidate is FailsafeAction.LAND:
                return mode  # Land, or Descend without position: both report AUTO_LAND
            if self._mode_unavailable(mode, self._health, 0.0) is None:
                return mode
        return FlightMode.AUTO_LAND

    def _apply_failsafe(self, time_s: float) -> None:
        action = self._selected_action()
        if action < FailsafeAction.HOLD:
            return
        if action is FailsafeAction.DISARM:
            self._disarm(time_s, "failsafe")
            return
        if self._delay_until_s is not None and time_s < self._delay_until_s:
            target = self._fallback_mode(FailsafeAction.HOLD)
        else:
            target = self._fallback_mode(action)
        if target is not self.mode:
            self.mode = target
            self._event(time_s, Severity.INFO, f"Mode: {MODE_NAMES[target]} (failsafe)")

    def _check_battery(self, time_s: float, warning: BatteryWarning) -> None:
        if warning <= self._battery_reacted:
            return
        self._battery_reacted = warning
        act = self.params.get_int("COM_LOW_BAT_ACT")
        if warning is BatteryWarning.LOW:
            self._event(time_s, Severity.WARNING, "Low battery level, return advised")
            return
        if warning is BatteryWarning.CRITICAL:
            action = {2: FailsafeAction.LAND, 3: FailsafeAction.RTL, 1: FailsafeAction.RTL}.get(
                act, FailsafeAction.WARN
            )
            if action is FailsafeAction.WARN:
                self._event(time_s, Severity.CRITICAL, "Critical battery level, land now")
            else:
                self._add_failsafe(time_s, "Critical battery level", action)
            return
        action = FailsafeAction.LAND if act in (1, 2, 3) else FailsafeAction.WARN
        if action is FailsafeAction.WARN:
            self._event(time_s, Severity.EMERGENCY, "Emergency battery level, land immediately")
        else:
            self._add_failsafe(time_s, "Emergency battery level", action)

    # --- the periodic update ----------------------------------------------------------------
    def update(self, time_s: float, landed: bool, health: Health) -> None:
        """Run the commander's timers and failsafe checks for this cycle."""
        self._health = health
        self._now_s = time_s
        if not self.armed:
            self._was_landed = landed
            return
        # Takeoff / landing detection (Commander.cpp, from vehicle_land_detected).
        if self._was_landed and not landed:
            self.taken_off = True
            self._event(time_s, Severity.INFO, "Takeoff detected")
        elif landed and not self._was_landed and self.taken_off:
            self._event(time_s, Severity.INFO, "Landing detected")
        self._was_landed = landed
        if landed:
            if self._landed_since_s is None:
                self._landed_since_s = time_s
        else:
            self._landed_since_s = None

        # Auto-disarm (Commander.cpp: _auto_disarm_landed hysteresis); each timeout is read
        # only while its timer runs, not every cycle.
        if self.taken_off:
            if self._landed_since_s is not None:
                t_land = self.params.get_float("COM_DISARM_LAND")
                if t_land > 0.0 and time_s - self._landed_since_s >= t_land:
                    self._disarm(time_s, "landing")
                    return
        elif self.armed_time_s is not None:
            t_prflt = self.params.get_float("COM_DISARM_PRFLT")
            if t_prflt > 0.0 and time_s - self.armed_time_s >= t_prflt:
                self._disarm(time_s, "auto preflight disarming")
                return

        # Offboard loss (offboardCheck.cpp + failsafe.cpp), while the user wants offboard.
        if (
            self.user_mode is FlightMode.OFFBOARD
            and "No offboard signal" not in self._failsafes
            and not self.offboard_signal_ok(time_s)
        ):
            action = _OFFBOARD_LOSS_ACTION.get(self.params.get_int("COM_OBL_RC_ACT"),
                                               FailsafeAction.HOLD)  # fmt: skip
            self._add_failsafe(time_s, "No offboard signal", action)
            if not self.armed:
                return

        self._check_battery(time_s, health.battery_warning)
        if not self.armed:
            return
        if self._delay_until_s is not None and time_s >= self._delay_until_s:
            self._delay_until_s = None
        self._apply_failsafe(time_s)
