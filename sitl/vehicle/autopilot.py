"""The vehicle's autopilot: PX4's modules reduced to what the simulated vehicle needs.

Like PX4's split of pure libraries and modules, this class only wires the pieces: the EKF
estimates the state from the sensors, the commander owns arming, modes and failsafes, the
navigator turns AUTO modes and missions into setpoints, the position loop and the inner
attitude loop (ASMC by default, or the PX4-style PID cascade) fly them, the allocator mixes,
and the land detector and battery watch. Offboard setpoints (SET_ATTITUDE_TARGET,
SET_POSITION_TARGET_LOCAL_NED) bypass the navigator as on PX4. Commands return MAV_RESULT
codes; events come out as STATUSTEXT-worthy text.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, TypeVar

import numpy as np

from flightstack.airframe import Airframe
from flightstack.controllers import AttitudeTarget, Cascade
from flightstack.controllers.catalog import build_controller
from flightstack.controllers.sliding_mode import SlidingModeAttitude
from flightstack.estimation import Ekf
from flightstack.frames import quat_from_axis_angle, quat_multiply
from flightstack.geodetic import DEFAULT_FIELD_NED_GA, Home, geodetic_to_ned
from flightstack.measurements import ImuSample, SensorReadings
from flightstack.reference import Setpoint
from flightstack.state import VehicleState
from sitl.vehicle import navigator as nav
from sitl.vehicle.battery import Battery
from sitl.vehicle.capture_schedule import CaptureSchedule
from sitl.vehicle.commander import Commander, CommandResult, Event, Health, Severity
from sitl.vehicle.land_detector import LandDetector, LandState
from sitl.vehicle.mission_store import MissionStore
from sitl.vehicle.modes import FlightMode
from sitl.vehicle.params import ParamStore, vehicle_params

# MAV_CMD values the commander handles (MAVLink common.xml).
CMD_NAV_RETURN_TO_LAUNCH = 20
CMD_NAV_LAND = 21
CMD_NAV_TAKEOFF = 22
CMD_DO_SET_MODE = 176
CMD_DO_REPOSITION = 192
CMD_DO_CHANGE_SPEED = 178
CMD_DO_SET_CAM_TRIGG_DIST = 206
CMD_DO_SET_MISSION_CURRENT = 224
CMD_MISSION_START = 300
CMD_IMAGE_START_CAPTURE = 2000
CMD_IMAGE_STOP_CAPTURE = 2001
CMD_COMPONENT_ARM_DISARM = 400
# MISSION_STATE (common.xml), MISSION_CURRENT.mission_state.
MISSION_STATE_NO_MISSION = 1
MISSION_STATE_NOT_STARTED = 2
MISSION_STATE_ACTIVE = 3
MISSION_STATE_PAUSED = 4
MISSION_STATE_COMPLETE = 5
FORCE_MAGIC = 21196  # param2 of COMPONENT_ARM_DISARM that forces it (PX4)

POSITION_PERIOD_S = 0.008  # the position loop at 125 Hz, the attitude loop at 250 Hz (PX4
# runs mc_pos_control on each EKF2 position output, about 100 Hz)
LAND_DETECTOR_PERIOD_S = 0.02  # PX4's land detector runs at 50 Hz (LandDetector.h)
BATTERY_PERIOD_S = 0.04  # the pack changes slowly: 25 Hz coulomb counting is plenty
HEALTH_PERIOD_S = 0.1  # commander checks at 10 Hz, as PX4's commander loop runs
SENSOR_TIMEOUT_S = 0.5  # a sensor silent this long is reported unhealthy
OFFBOARD_TIMEOUT_S = 0.5  # an offboard setpoint older than this is not flown (PX4)


@dataclass
class OffboardSetpoint:
    time_s: float
    attitude: AttitudeTarget | None = None
    position: Setpoint | None = None
    rates: AttitudeTarget | None = None  # body rates and thrust; its attitude is integrated


class Autopilot:
    def __init__(
        self,
        airframe: Airframe,
        home: Home,
        params: ParamStore | None = None,
        attitude_law: str = "asmc",
        field_ned_ga: np.ndarray = DEFAULT_FIELD_NED_GA,
    ) -> None:
        self.airframe = airframe
        self.home = home
        self.params = params or vehicle_params()
        self.commander = Commander(self.params, offboard_proof_of_life_s=0.0)
        self.land_detector = LandDetector(
            self.params, hover_thrust=airframe.weight_n / airframe.max_thrust_n
        )
        self.battery = Battery(self.params)
        self.camera = CaptureSchedule()
        self.navigator = nav.Navigator(self._navigator_config(), home, self.camera)
        self.params.add_listener(self._on_param_set)
        self.ekf = Ekf(home, field_ned_ga)
        self.mission = MissionStore()
        cascade: Cascade = build_controller(attitude_law, airframe)
        self.position_loop, self.attitude_loop = cascade.position, cascade.attitude
        self.allocator = cascade.allocator
        self.offboard: OffboardSetpoint | None = None
        self.target: AttitudeTarget | None = None
        self.rotor_cmd_radps = np.zeros(4)
        self.latest = SensorReadings(None, None, None, None)
        self._last_seen = {"imu": -math.inf, "gps": -math.inf, "baro": -math.inf, "mag": -math.inf}
        self._flying_mode: FlightMode | None = None
        self._was_armed = False
        self._takeoff_alt_m: float | None = None
        self._reposition_ned_m: tuple[float, float, float] | None = None
        self.nav_events: list[nav.NavEvent] = []
        self.camera_triggers: list[nav.CameraTrigger] = []  # for the camera payload, if any
        self.last_estimate: VehicleState | None = None  # what the last control cycle flew on
        self.time_s = 0.0
        self._next_land_check_s = 0.0
        self._next_position_s = 0.0
        self._position_target: AttitudeTarget | None = None
        self._next_battery_s = 0.0
        self._health: Health | None = None
        self._next_health_s = 0.0

    # --- sensing ----------------------------------------------------------------------------
    def sense(self, readings: SensorReadings) -> None:
        """Feed one plant step's sensor samples to the estimator."""
        self.ekf.update(readings)
        latest, seen = self.latest, self._last_seen
        imu = readings.imu
        if readings.gps is None and readings.baro is None and readings.mag is None:
            # Most cycles bring an IMU sample only: hold the other three as they are.
            if imu is not None:
                self.sensed_imu(imu)
            return
        self.latest = SensorReadings(
            _newest("imu", readings.imu, latest.imu, seen),
            _newest("gps", readings.gps, latest.gps, seen),
            _newest("baro", readings.baro, latest.baro, seen),
            _newest("mag", readings.mag, latest.mag, seen),
        )

    def sensed_imu(self, imu: ImuSample) -> None:
        """An IMU sample the estimator has taken already, held as the latest (the other three
        as they are): from ``sense``, or from the simulator, which predicts with the sample
        in the call that makes it (``Ekf.usual_prediction``)."""
        self._last_seen["imu"] = imu.time_s
        latest = self.latest
        self.latest = SensorReadings(imu, latest.gps, latest.baro, latest.mag)

    @property
    def estimate(self) -> VehicleState:
        return self.ekf.state

    def health(self, time_s: float) -> Health:
        def fresh(name: str) -> bool:
            return time_s - self._last_seen[name] < SENSOR_TIMEOUT_S

        gps = self.latest.gps
        gps_ok = fresh("gps") and gps is not None and gps.fix_type >= 3 and gps.eph_m < 3.0
        valid = self.ekf.initialised
        return Health(
            gyro=fresh("imu"),
            accel=fresh("imu"),
            mag=fresh("mag"),
            baro=fresh("baro"),
            gps=gps_ok,
            local_position_valid=valid,
            global_position_valid=valid and gps_ok,
            home_set=True,
            battery_warning=self.battery.state.warning,
        )

    def _navigator_config(self) -> nav.NavigatorConfig:
        return nav.NavigatorConfig.from_params(
            {k: float(v) for k, v in self.params.values().items()}
        )

    def _on_param_set(self, name: str, _value: object) -> None:
        # A PARAM_SET of MPC_XY_CRUISE, NAV_ACC_RAD, ... takes effect at once, as on PX4.
        if name in nav.NAVIGATOR_PARAMS:
            self.navigator.config = self._navigator_config()

    def mission_problem(self) -> str | None:
        """Why the stored mission cannot start now (PX4's feasibility checks), or None."""
        return self.navigator.mission_problem(self.mission.items, self.estimate.pos_ned_m)

    # --- commands ---------------------------------------------------------------------------
    def command(self, command: int, params: tuple[float, ...], time_s: float) -> CommandResult:
        """A COMMAND_LONG / COMMAND_INT for the autopilot; NaN params mean "default"."""
        p = [float(v) for v in params] + [math.nan] * (7 - len(params))
        health = self.health(time_s)
        c = self.commander
        if command == CMD_COMPONENT_ARM_DISARM:
            force = math.isfinite(p[1]) and int(p[1]) == FORCE_MAGIC
            if p[0] == 1.0:
                return c.arm(time_s, health, force)
            if p[0] == 0.0:
                return c.disarm(time_s, self.land_detector.landed, force)
            return CommandResult.DENIED
        if command == CMD_DO_SET_MODE:
            problem = self.mission_problem()
            return c.handle_set_mode(p[0], p[1], p[2], time_s, health, problem)
        if command == CMD_NAV_TAKEOFF:
            self._takeoff_alt_m = p[6] - self.home.alt_m if math.isfinite(p[6]) else None
            return c.request_mode(FlightMode.AUTO_TAKEOFF, time_s, health)
        if command == CMD_DO_REPOSITION:
            return self._reposition(p, time_s, health)
        if command == CMD_NAV_LAND:
            return c.request_mode(FlightMode.AUTO_LAND, time_s, health)
        if command == CMD_NAV_RETURN_TO_LAUNCH:
            return c.request_mode(FlightMode.AUTO_RTL, time_s, health)
        if command == CMD_MISSION_START:
            if math.isfinite(p[0]) and not self.mission.set_current(int(p[0])):
                return CommandResult.DENIED
            problem = self.mission_problem()
            return c.request_mode(FlightMode.AUTO_MISSION, time_s, health, problem)
        if command == CMD_DO_SET_CAM_TRIGG_DIST:  # PX4's camera_trigger: any mode
            ok = self.camera.set_distance(p[0], p[2], time_s, self.last_estimate)
            return CommandResult.ACCEPTED if ok else CommandResult.DENIED
        if command == CMD_IMAGE_START_CAPTURE:
            self.camera.start_interval(p[1], p[2], time_s)
            return CommandResult.ACCEPTED
        if command == CMD_IMAGE_STOP_CAPTURE:
            self.camera.stop_interval()
            return CommandResult.ACCEPTED
        if command == CMD_DO_SET_MISSION_CURRENT:
            if not (math.isfinite(p[0]) and self.mission.set_current(int(p[0]))):
                return CommandResult.DENIED
            if self.navigator.mode is nav.NavMode.MISSION:
                self.navigator.set_mission_current(int(p[0]))
            return CommandResult.ACCEPTED
        return CommandResult.UNSUPPORTED

    def _reposition(self, p: list[float], time_s: float, health: Health) -> CommandResult:
        """DO_REPOSITION (MAVSDK goto_location): hold at lat/lon/alt AMSL (params 5-7; NaN
        keeps the current value), as PX4 does by switching to Hold at the new point."""
        lat, lon, alt = p[4], p[5], p[6]
        if not (math.isfinite(lat) and math.isfinite(lon)) or not (-90 <= lat <= 90):
            return CommandResult.DENIED
        here = self.estimate.pos_ned_m
        target = geodetic_to_ned(
            lat, lon, alt if math.isfinite(alt) else self.home.alt_m, self.home
        )
        if not math.isfinite(alt):
            target[2] = here[2]
        result = self.commander.request_mode(FlightMode.AUTO_LOITER, time_s, health)
        if result is CommandResult.ACCEPTED:
            self._reposition_ned_m = (float(target[0]), float(target[1]), float(target[2]))
            if self._flying_mode is FlightMode.AUTO_LOITER:  # already holding: go now
                self._enter(FlightMode.AUTO_LOITER, time_s, self.estimate)
        return result

    def offboard_attitude(
        self, q_frd_to_ned: np.ndarray, thrust_normalised: float, body_rate_frd_radps: np.ndarray,
        time_s: float,
    ) -> bool:  # fmt: skip
        """SET_ATTITUDE_TARGET: attitude and normalised thrust (0..1); False if refused."""
        q = np.asarray(q_frd_to_ned, dtype=float)
        rates = np.nan_to_num(np.asarray(body_rate_frd_radps, dtype=float))
        norm = float(np.linalg.norm(q)) if np.isfinite(q).all() else 0.0
        if not (0.5 < norm < 1.5 and math.isfinite(thrust_normalised)):
            return False
        thrust = min(max(thrust_normalised, 0.0), 1.0) * self.airframe.max_thrust_n
        target = AttitudeTarget(q / norm, thrust, rates)
        self.offboard = OffboardSetpoint(time_s, attitude=target)
        self.commander.offboard_setpoint(time_s)
        return True

    def offboard_rates(
        self, body_rate_frd_radps: np.ndarray, thrust_normalised: float, time_s: float
    ) -> bool:
        """SET_ATTITUDE_TARGET with the attitude ignored: fly body rates and thrust. The
        attitude loop follows the attitude these rates integrate to, with them as feed-forward."""
        rates = np.asarray(body_rate_frd_radps, dtype=float)
        if not (np.isfinite(rates).all() and math.isfinite(thrust_normalised)):
            return False
        thrust = min(max(thrust_normalised, 0.0), 1.0) * self.airframe.max_thrust_n
        previous = self.offboard.rates if self.offboard is not None else None
        q = previous.q_frd_to_ned if previous is not None else self.estimate.q_frd_to_ned
        self.offboard = OffboardSetpoint(time_s, rates=AttitudeTarget(q, thrust, rates))
        self.commander.offboard_setpoint(time_s)
        return True

    def offboard_position(self, setpoint: Setpoint, time_s: float) -> bool:
        """SET_POSITION_TARGET_LOCAL_NED as a position/velocity/acceleration setpoint."""
        values = (setpoint.pos_ned_m, setpoint.vel_ned_mps, setpoint.acc_ned_mps2)
        if not all(np.isfinite(v).all() for v in values) or not math.isfinite(setpoint.yaw_rad):
            return False
        self.offboard = OffboardSetpoint(time_s, position=setpoint)
        self.commander.offboard_setpoint(time_s)
        return True

    # --- the control cycle ------------------------------------------------------------------
    def control(self, time_s: float, dt_s: float) -> np.ndarray:
        """One autopilot cycle: commander, navigator, loops, allocation; rotor commands out."""
        self.time_s = time_s
        estimate = self.last_estimate = self.estimate
        if self._health is None or time_s >= self._next_health_s:
            # PX4's commander runs its health and arming checks at 10 Hz (Commander.cpp);
            # commands still see fresh health (``command``).
            self._health = self.health(time_s)
            self._next_health_s = time_s + HEALTH_PERIOD_S - 1e-9
        health = self._health
        c = self.commander
        c.update(time_s, self.land_detector.landed, health)
        if c.armed and (c.mode is not self._flying_mode or not self._was_armed):
            self._enter(c.mode, time_s, estimate)
        if not c.armed and self._was_armed:
            self.navigator.deactivate()
            self._flying_mode = None
        self._was_armed = c.armed

        previous, self.target = self.target, None
        if c.armed:
            self.target = self._attitude_target(c.mode, time_s, estimate, dt_s, previous)
        if self.target is None:
            command = np.zeros(4)
        else:
            loop = self.attitude_loop
            if isinstance(loop, SlidingModeAttitude):  # loop and allocation: one compiled call
                command = loop.rotor_speeds(estimate, self.target, dt_s, self.allocator)
            else:
                wrench = loop.update(estimate, self.target, dt_s)
                command = self.allocator.rotor_speeds(wrench.thrust_n, wrench.torque_frd_nm)
            # One sum: finite iff every speed is (bounded speeds cannot overflow it).
            if not math.isfinite(sum(command.tolist())):
                command = self.rotor_cmd_radps
        self.rotor_cmd_radps = command
        if time_s >= self._next_land_check_s:
            self._next_land_check_s = time_s + LAND_DETECTOR_PERIOD_S
            thrust = (
                0.0 if self.target is None else self.target.thrust_n / self.airframe.max_thrust_n
            )
            self.land_detector.update(time_s, estimate, thrust, c.armed, c.mode)
        if time_s >= self._next_battery_s:
            self._next_battery_s = time_s + BATTERY_PERIOD_S
            self.battery.update(time_s, command, self.airframe)
        navigator_flies = c.armed and c.mode is not FlightMode.OFFBOARD
        if not navigator_flies:  # the navigator runs the camera only while it flies
            self.camera_triggers.extend(self.camera.update(time_s, estimate))
        for event in self.navigator.pop_events():
            self.nav_events.append(event)
            if isinstance(event, nav.CameraTrigger):
                self.camera_triggers.append(event)
            if isinstance(event, nav.ModeChanged) and c.mode is FlightMode.AUTO_TAKEOFF:
                if event.mode is nav.NavMode.LOITER:  # takeoff done: hold, as PX4
                    c.request_mode(FlightMode.AUTO_LOITER, time_s, health)
                    self._flying_mode = FlightMode.AUTO_LOITER
        return command

    def _enter(self, mode: FlightMode, time_s: float, estimate: VehicleState) -> None:
        navigator = self.navigator
        self._position_target = None  # a new mode's first cycle runs the position loop
        if mode is FlightMode.AUTO_TAKEOFF:
            navigator.takeoff(time_s, estimate, self._takeoff_alt_m)
        elif mode in (FlightMode.AUTO_LOITER, FlightMode.POSCTL, FlightMode.MANUAL):
            navigator.loiter(time_s, estimate, self._reposition_ned_m)
            self._reposition_ned_m = None
        elif mode is FlightMode.AUTO_LAND:
            navigator.land(time_s, estimate)
        elif mode is FlightMode.AUTO_RTL:
            navigator.return_to_launch(time_s, estimate)
        elif mode is FlightMode.AUTO_MISSION:
            navigator.start_mission(time_s, estimate, self.mission.items, self.mission.current_seq)
        elif mode is FlightMode.OFFBOARD:
            navigator.deactivate()
        self._flying_mode = mode

    def _attitude_target(
        self,
        mode: FlightMode,
        time_s: float,
        estimate: VehicleState,
        dt_s: float,
        previous: AttitudeTarget | None,
    ) -> AttitudeTarget | None:
        if mode is FlightMode.OFFBOARD:
            sp = self.offboard
            if sp is None or time_s - sp.time_s > OFFBOARD_TIMEOUT_S:
                # A stream gone quiet keeps the last target until the COM_OF_LOSS_T
                # failsafe changes the mode (PX4 keeps its last offboard setpoint).
                return None if self.land_detector.landed else previous
            if sp.attitude is not None:
                return sp.attitude
            if sp.rates is not None:
                w = sp.rates.body_rate_frd_radps
                angle = float(np.linalg.norm(w)) * dt_s
                step = quat_from_axis_angle(w, angle) if angle > 0 else np.array([1.0, 0, 0, 0])
                q = quat_multiply(sp.rates.q_frd_to_ned, step)  # body rates: right-multiply
                sp.rates = AttitudeTarget(q / np.linalg.norm(q), sp.rates.thrust_n, w)
                return sp.rates
            assert sp.position is not None
            return self.position_loop.update(estimate, sp.position, dt_s)
        if self._position_target is not None and time_s < self._next_position_s:
            return self._position_target
        self._next_position_s = time_s + POSITION_PERIOD_S - 1e-9
        setpoint = self.navigator.update(time_s, estimate)
        if (
            mode in (FlightMode.POSCTL, FlightMode.AUTO_LOITER)
            and self.land_detector.landed
            and not _wants_takeoff(setpoint, estimate)
        ):
            # Armed on the ground in a hold mode, the vehicle waits there at idle (and
            # COM_DISARM_PRFLT disarms it) rather than hover a few cm up and "take off".
            self._position_target = None
            return None
        self._position_target = self.position_loop.update(estimate, setpoint, POSITION_PERIOD_S)
        return self._position_target

    @property
    def mission_state(self) -> int:
        """MISSION_CURRENT.mission_state (MISSION_STATE) as PX4 derives it from the mission
        and the navigator (mavlink_mission.cpp send_mission_current): 1 no mission, 5 the
        stored mission flown to its end, 3 flying it, 4 left before its end, 2 not started."""
        items = self.mission.items
        if not items:
            return MISSION_STATE_NO_MISSION
        navigator = self.navigator
        flown = navigator.mission_items == items  # the navigator ran this very mission
        if flown and navigator.mission_finished:
            return MISSION_STATE_COMPLETE
        if navigator.mode is nav.NavMode.MISSION:
            return MISSION_STATE_ACTIVE
        return MISSION_STATE_PAUSED if flown else MISSION_STATE_NOT_STARTED

    def pop_events(self) -> list[Event]:
        return self.commander.pop_events()

    @property
    def landed_state(self) -> int:
        state = self.land_detector.state
        return int(state) if state is not LandState.UNDEFINED else int(LandState.ON_GROUND)

    def statustext(self, text: str, severity: Severity = Severity.INFO) -> Event:
        return Event(self.time_s, severity, text)


def _wants_takeoff(setpoint: Setpoint, estimate: VehicleState) -> bool:
    """PX4's FlightTask::_checkTakeoff: a position setpoint 0.2 m above the vehicle or a
    climb faster than 0.3 m/s asks a landed vehicle to take off."""
    return bool(
        setpoint.pos_ned_m[2] < estimate.pos_ned_m[2] - 0.2 or setpoint.vel_ned_mps[2] < -0.3
    )


class _Stamped(Protocol):
    @property
    def time_s(self) -> float: ...


_Sample = TypeVar("_Sample", bound=_Stamped)


def _newest(
    name: str, sample: _Sample | None, held: _Sample | None, seen: dict[str, float]
) -> _Sample | None:
    """``sample`` if there is one (its time noted in ``seen``), else the one ``held``."""
    if sample is None:
        return held
    seen[name] = sample.time_s
    return sample
