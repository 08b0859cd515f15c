"""Flight modes (PX4 encoding), the commander (arming, modes, failsafes) and the land detector."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink import mavutil

from flightstack.state import VehicleState
from sitl.vehicle.battery import BatteryWarning
from sitl.vehicle.commander import (
    Commander,
    CommandResult,
    Health,
    SensorBit,
    Severity,
    SystemStatus,
)
from sitl.vehicle.land_detector import LandDetector, LandState
from sitl.vehicle.modes import FlightMode
from sitl.vehicle.params import vehicle_params

# --- modes ---------------------------------------------------------------------------------

TABLE = {  # reference/mavlink_px4.md §2
    FlightMode.MANUAL: (1, 0, 0x00010000),
    FlightMode.POSCTL: (3, 0, 0x00030000),
    FlightMode.AUTO_TAKEOFF: (4, 2, 0x02040000),
    FlightMode.AUTO_LOITER: (4, 3, 0x03040000),
    FlightMode.AUTO_MISSION: (4, 4, 0x04040000),
    FlightMode.AUTO_RTL: (4, 5, 0x05040000),
    FlightMode.AUTO_LAND: (4, 6, 0x06040000),
    FlightMode.OFFBOARD: (6, 0, 0x00060000),
}


@pytest.mark.parametrize(("mode", "expected"), TABLE.items())
def test_custom_mode_table(mode: FlightMode, expected: tuple[int, int, int]) -> None:
    main, sub, custom = expected
    assert (mode.main_mode, mode.sub_mode, mode.custom_mode) == expected
    assert FlightMode.from_px4(main, sub) is mode
    assert FlightMode.from_custom_mode(custom) is mode
    # pymavlink agrees on the name and the decoding
    assert mavutil.interpret_px4_mode(mode.base_mode(False), custom) == mode.px4_name
    px4_base, px4_main, px4_sub = mavutil.px4_map[mode.px4_name]
    assert (px4_main, px4_sub) == (main, sub)
    assert px4_base & 1  # CUSTOM_MODE_ENABLED, as our base_mode
    assert FlightMode.from_px4_name(mode.px4_name) is mode


def test_unsupported_and_special_decodes() -> None:
    assert FlightMode.from_px4(4, 0) is FlightMode.AUTO_MISSION  # PX4: AUTO sub 0 = mission
    assert FlightMode.from_px4(2, 0) is None  # ALTCTL: not flown by the sim
    assert FlightMode.from_px4(4, 8) is None  # FOLLOW_TARGET
    assert FlightMode.from_px4(9, 0) is None
    assert FlightMode.from_base_mode(4) is FlightMode.AUTO_MISSION
    assert FlightMode.from_base_mode(64 | 8) is FlightMode.POSCTL


def test_base_mode_flags_as_px4_heartbeat() -> None:
    assert FlightMode.MANUAL.base_mode(False) == 1 | 64 | 16
    assert FlightMode.POSCTL.base_mode(False) == 1 | 64 | 16 | 8
    for mode in (FlightMode.OFFBOARD, FlightMode.AUTO_LOITER, FlightMode.AUTO_LAND):
        assert mode.base_mode(False) == 1 | 4 | 8 | 16
        assert mode.base_mode(True) == 1 | 4 | 8 | 16 | 128


# --- commander -----------------------------------------------------------------------------

OK = Health()


def texts(cmd: Commander) -> list[str]:
    return [e.text for e in cmd.pop_events()]


@pytest.fixture
def params():
    return vehicle_params()


def test_arm_refused_without_estimate(params) -> None:
    cmd = Commander(params)
    bad = Health(local_position_valid=False, global_position_valid=False)
    assert cmd.arm(0.0, bad) == CommandResult.TEMPORARILY_REJECTED
    assert not cmd.armed
    events = cmd.pop_events()
    assert any("Preflight Fail" in e.text and "position" in e.text for e in events)
    assert all(e.severity == Severity.CRITICAL for e in events)


def test_arm_refused_without_gps_unless_com_arm_wo_gps(params) -> None:
    no_gps = Health(gps=False)
    params.set("COM_ARM_WO_GPS", 0)
    cmd = Commander(params)
    assert cmd.arm(0.0, no_gps) == CommandResult.TEMPORARILY_REJECTED
    assert "Preflight Fail: GPS fix too low" in texts(cmd)
    params.set("COM_ARM_WO_GPS", 1)  # PX4 default: warn only
    assert cmd.arm(1.0, no_gps) == CommandResult.ACCEPTED
    assert "Preflight: GPS fix too low" in texts(cmd)


def test_arm_refused_on_critical_battery_and_sensor_failures(params) -> None:
    cmd = Commander(params)
    assert cmd.arm(0.0, Health(battery_warning=BatteryWarning.CRITICAL)) != CommandResult.ACCEPTED
    assert cmd.arm(0.0, Health(gyro=False)) == CommandResult.TEMPORARILY_REJECTED
    assert cmd.arm(0.0, Health(battery_warning=BatteryWarning.LOW)) == CommandResult.ACCEPTED


def test_arm_accepted_and_forced(params) -> None:
    cmd = Commander(params)
    assert cmd.arm(0.0, OK) == CommandResult.ACCEPTED
    assert cmd.armed and cmd.system_status == SystemStatus.ACTIVE
    assert "Armed by external command" in texts(cmd)
    assert cmd.arm(0.5, OK) == CommandResult.ACCEPTED  # already armed: no change
    assert cmd.base_mode & 128
    other = Commander(params)
    assert other.arm(0.0, Health.none(), force=True) == CommandResult.ACCEPTED


def test_in_air_disarm_needs_force(params) -> None:
    cmd = Commander(params)
    cmd.arm(0.0, OK)
    assert cmd.disarm(1.0, landed=False) == CommandResult.TEMPORARILY_REJECTED
    assert cmd.armed and "Disarming denied: not landed" in texts(cmd)
    assert cmd.disarm(1.0, landed=False, force=True) == CommandResult.ACCEPTED
    assert not cmd.armed and cmd.system_status == SystemStatus.STANDBY


def test_auto_disarm_preflight(params) -> None:
    cmd = Commander(params)
    cmd.arm(0.0, OK)
    for t in np.arange(0.0, 9.9, 0.1):
        cmd.update(t, landed=True, health=OK)
    assert cmd.armed
    cmd.update(10.0, landed=True, health=OK)
    assert not cmd.armed
    assert "Disarmed by auto preflight disarming" in texts(cmd)


def test_auto_disarm_after_landing(params) -> None:
    cmd = Commander(params)
    cmd.arm(0.0, OK)
    cmd.update(1.0, landed=False, health=OK)  # takeoff
    cmd.update(30.0, landed=False, health=OK)  # flying longer than COM_DISARM_PRFLT
    assert cmd.armed
    cmd.update(40.0, landed=True, health=OK)
    cmd.update(41.9, landed=True, health=OK)
    assert cmd.armed
    cmd.update(42.0, landed=True, health=OK)
    assert not cmd.armed
    events = texts(cmd)
    assert events.index("Takeoff detected") < events.index("Landing detected")
    assert events[-1] == "Disarmed by landing"


def stream(cmd: Commander, t0: float, t1: float, rate_hz: float = 20.0) -> None:
    for t in np.arange(t0, t1, 1.0 / rate_hz):
        cmd.offboard_setpoint(float(t))


def test_offboard_needs_proof_of_life(params) -> None:
    cmd = Commander(params)
    cmd.arm(0.0, OK)
    assert cmd.request_mode(FlightMode.OFFBOARD, 0.1, OK) == CommandResult.TEMPORARILY_REJECTED
    assert cmd.mode is FlightMode.POSCTL
    assert "not possible: no offboard signal" in texts(cmd)[-1]
    stream(cmd, 1.0, 1.3)  # too short a stream
    assert cmd.request_mode(FlightMode.OFFBOARD, 1.3, OK) == CommandResult.TEMPORARILY_REJECTED
    stream(cmd, 1.3, 1.6)
    assert cmd.request_mode(FlightMode.OFFBOARD, 1.6, OK) == CommandResult.ACCEPTED
    assert cmd.custom_mode == 0x00060000
    # a stale stream does not count
    other = Commander(params)
    other.arm(0.0, OK)
    stream(other, 0.0, 2.0)
    assert other.request_mode(FlightMode.OFFBOARD, 3.5, OK) == CommandResult.TEMPORARILY_REJECTED


def test_land_always_accepted_and_disarmed_mode_changes_allowed(params) -> None:
    cmd = Commander(params)
    assert cmd.request_mode(FlightMode.OFFBOARD, 0.0, OK) == CommandResult.ACCEPTED  # disarmed
    assert cmd.arm(0.1, OK) == CommandResult.TEMPORARILY_REJECTED  # but no stream to arm in
    cmd.request_mode(FlightMode.POSCTL, 0.2, OK)
    cmd.arm(0.3, OK)
    assert cmd.request_mode(FlightMode.AUTO_LAND, 1.0, Health.none()) == CommandResult.ACCEPTED
    bad = Health(global_position_valid=False)
    assert cmd.request_mode(FlightMode.AUTO_RTL, 1.0, bad) == CommandResult.TEMPORARILY_REJECTED
    assert cmd.request_mode(FlightMode.AUTO_MISSION, 1.0, OK, "no valid mission") == 1
    assert cmd.handle_set_mode(129, 4, 3, 1.1, OK) == CommandResult.ACCEPTED
    assert cmd.mode is FlightMode.AUTO_LOITER
    assert cmd.handle_set_mode(1, 2, 0, 1.2, OK) == CommandResult.UNSUPPORTED  # ALTCTL


def fly_offboard(params, loss_action: int) -> Commander:
    params.set("COM_OBL_RC_ACT", loss_action)
    cmd = Commander(params)
    cmd.arm(0.0, OK)
    cmd.update(0.5, landed=False, health=OK)
    stream(cmd, 0.0, 2.0)
    assert cmd.request_mode(FlightMode.OFFBOARD, 2.0, OK) == CommandResult.ACCEPTED
    cmd.pop_events()
    return cmd


@pytest.mark.parametrize(
    ("action", "final"),
    [(3, FlightMode.AUTO_RTL), (4, FlightMode.AUTO_LAND), (5, FlightMode.AUTO_LOITER),
     (0, FlightMode.AUTO_LOITER)],
)  # fmt: skip
def test_offboard_loss_failsafe(params, action: int, final: FlightMode) -> None:
    cmd = fly_offboard(params, action)
    last_sp = 2.0 - 0.05
    t = 2.0
    while t < last_sp + 0.95:  # a gap under COM_OF_LOSS_T does not trigger
        cmd.update(t, landed=False, health=OK)
        t += 0.01
    assert cmd.mode is FlightMode.OFFBOARD and cmd.system_status == SystemStatus.ACTIVE
    while cmd.mode is FlightMode.OFFBOARD:
        cmd.update(t, landed=False, health=OK)
        t += 0.01
    assert t - last_sp <= 1.0 + 0.02
    assert cmd.mode is FlightMode.AUTO_LOITER  # the delayed Hold (COM_FAIL_ACT_T) first
    assert cmd.system_status == SystemStatus.CRITICAL
    events = cmd.pop_events()
    assert any(e.text.startswith("No offboard signal") for e in events)
    assert any(e.text.startswith("Failsafe activated") for e in events)
    for _ in range(600):  # 6 s
        cmd.update(t, landed=False, health=OK)
        t += 0.01
    assert cmd.mode is final
    assert cmd.user_mode is FlightMode.OFFBOARD


def test_offboard_loss_without_delay_and_rtl_fallback(params) -> None:
    params.set("COM_FAIL_ACT_T", 0.0)
    cmd = fly_offboard(params, 3)
    cmd.update(3.5, landed=False, health=Health(home_set=False))
    assert cmd.mode is FlightMode.AUTO_LAND  # Return needs home: falls through to Land
    # a user mode change takes over; disarming returns to the user's mode
    assert cmd.request_mode(FlightMode.AUTO_LOITER, 4.0, OK) == CommandResult.ACCEPTED
    cmd.update(4.1, landed=False, health=OK)
    assert cmd.mode is FlightMode.AUTO_LOITER and cmd.system_status == SystemStatus.ACTIVE


def test_battery_failsafe(params) -> None:
    params.set("COM_LOW_BAT_ACT", 3)
    params.set("COM_FAIL_ACT_T", 0.0)
    cmd = Commander(params)
    cmd.arm(0.0, OK)
    cmd.update(1.0, landed=False, health=OK)
    cmd.update(2.0, landed=False, health=Health(battery_warning=BatteryWarning.LOW))
    assert cmd.mode is FlightMode.POSCTL
    assert "Low battery level, return advised" in texts(cmd)
    cmd.update(3.0, landed=False, health=Health(battery_warning=BatteryWarning.CRITICAL))
    assert cmd.mode is FlightMode.AUTO_RTL
    cmd.update(4.0, landed=False, health=Health(battery_warning=BatteryWarning.EMERGENCY))
    assert cmd.mode is FlightMode.AUTO_LAND
    assert any("Emergency battery level" in t for t in texts(cmd))


def test_sys_status_bits(params) -> None:
    cmd = Commander(params)
    bits = cmd.sys_status_bits(OK, 0.0)
    mavsdk_needs = SensorBit.GYRO_3D | SensorBit.ACCEL_3D | SensorBit.MAG_3D | SensorBit.GPS
    assert bits.present & mavsdk_needs == mavsdk_needs
    assert bits.health & mavsdk_needs == mavsdk_needs
    assert bits.health & SensorBit.PREARM_CHECK
    bad = cmd.sys_status_bits(Health(gps=False, local_position_valid=False), 0.0)
    assert not bad.health & SensorBit.GPS and bad.present & SensorBit.GPS
    assert not bad.health & SensorBit.PREARM_CHECK and bad.present & SensorBit.PREARM_CHECK
    cmd.arm(0.0, OK)
    armed = cmd.sys_status_bits(OK, 0.0)
    assert armed.enabled & SensorBit.MOTOR_OUTPUTS and armed.enabled & SensorBit.XY_POSITION_CONTROL


# --- land detector -------------------------------------------------------------------------


def estimate(alt_m: float, vz_mps: float, vx_mps: float = 0.0) -> VehicleState:
    s = VehicleState()
    s.pos_ned_m[2] = -alt_m
    s.vel_ned_mps[:] = (vx_mps, 0.0, vz_mps)
    return s


def run(det: LandDetector, t0: float, t1: float, est, thrust: float, **kw) -> list[LandState]:
    return [det.update(float(t), est, thrust, True, **kw) for t in np.arange(t0, t1, 0.01)]


def test_land_detector_scripted_flight(params) -> None:
    det = LandDetector(params, hover_thrust=0.5)
    assert det.update(0.0, estimate(0.0, 0.0), 0.0, armed=False) == LandState.ON_GROUND
    assert det.landed
    # armed, idle on the ground: stays landed
    assert set(run(det, 0.0, 1.0, estimate(0.0, 0.0), 0.12)) == {LandState.ON_GROUND}
    # takeoff: thrust up and climbing
    states = run(det, 1.0, 2.0, estimate(1.0, -1.5), 0.6)
    assert states[0] == LandState.TAKEOFF and not det.landed
    # hover at altitude
    assert set(run(det, 2.0, 5.0, estimate(10.0, 0.0), 0.5)) == {LandState.IN_AIR}
    # descent close to the ground
    assert run(det, 5.0, 6.0, estimate(1.5, 0.7), 0.45)[-1] == LandState.LANDING
    # touchdown: no motion, thrust drops to idle
    states = run(det, 6.0, 8.0, estimate(0.0, 0.0), 0.12)
    first_landed = states.index(LandState.ON_GROUND) * 0.01
    assert 0.85 <= first_landed <= 1.0  # 350 + 250 + 300 ms of hysteresis
    assert det.landed and det.maybe_landed and det.ground_contact


def test_land_detector_needs_low_thrust_and_no_motion(params) -> None:
    det = LandDetector(params)
    run(det, 0.0, 1.0, estimate(5.0, 0.0), 0.5)
    assert not det.landed
    assert not run(det, 1.0, 3.0, estimate(0.0, 0.0), 0.45)[-1] == LandState.ON_GROUND
    assert run(det, 3.0, 5.0, estimate(0.0, 0.0, vx_mps=2.0), 0.12)[-1] != LandState.ON_GROUND
    assert run(det, 5.0, 7.0, estimate(0.0, 0.0), 0.12)[-1] == LandState.ON_GROUND


def test_land_detector_mode_hint(params) -> None:
    det = LandDetector(params)
    run(det, 0.0, 0.5, estimate(0.0, 0.0), 0.1)
    assert run(det, 0.5, 1.0, estimate(5.0, -1.0), 0.6, mode=FlightMode.AUTO_TAKEOFF)[-1] == 3
    assert run(det, 1.0, 1.5, estimate(5.0, 0.5), 0.4, mode=FlightMode.AUTO_LAND)[-1] == 4
    assert run(det, 1.5, 2.0, estimate(5.0, 0.5), 0.4, mode=FlightMode.OFFBOARD)[-1] == 2
