"""The companion's MAVLink link against a scripted autopilot on an in-memory transport."""

from __future__ import annotations

import math

import pytest
from companion_harness import FakeClock, ScriptedAutopilot, heartbeat
from pymavlink.dialects.v20 import common as M

from flightstack.companion.errors import CommandFailed, LinkError
from flightstack.companion.link import (
    DEFAULT_COMPONENT_ID,
    DEFAULT_SYSTEM_ID,
    PX4_MODES,
    VehicleLink,
    custom_mode_of,
    mode_name,
)


def ack(command: int, result: int = M.MAV_RESULT_ACCEPTED, target: int = DEFAULT_SYSTEM_ID):
    return M.MAVLink_command_ack_message(command, result, 0, 0, target, DEFAULT_COMPONENT_ID)


def connected(respond=None) -> tuple[VehicleLink, ScriptedAutopilot, FakeClock]:
    clock = FakeClock()
    vehicle = ScriptedAutopilot(clock, respond)
    link = VehicleLink(vehicle, clock=clock)
    vehicle.queue(heartbeat())
    link.wait_heartbeat(1.0)
    return link, vehicle, clock


def test_px4_custom_mode_encoding_matches_px4_custom_mode_h():
    assert custom_mode_of("OFFBOARD") == 0x00060000
    assert custom_mode_of("AUTO.LOITER") == 0x03040000
    assert custom_mode_of("AUTO.LAND") == 0x06040000
    for name in PX4_MODES:
        assert mode_name(custom_mode_of(name)) == name
    assert mode_name(4 << 16) == "AUTO.MISSION"  # AUTO with sub 0 is MISSION, as PX4
    with pytest.raises(ValueError, match="unknown PX4 mode 'HOVER'"):
        custom_mode_of("HOVER")


def test_the_autopilot_is_component_1_with_a_real_autopilot_type():
    clock = FakeClock()
    vehicle = ScriptedAutopilot(clock)
    link = VehicleLink(vehicle, clock=clock)
    gcs = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
    vehicle.queue(gcs, system=255, component=190)
    vehicle.queue(heartbeat(), system=7, component=2)  # a camera of system 7
    with pytest.raises(LinkError, match=r"no autopilot heartbeat within 0\.5 s"):
        link.wait_heartbeat(0.5)
    vehicle.queue(heartbeat(custom_mode=custom_mode_of("AUTO.LOITER"), armed=True), system=7)
    hb = link.wait_heartbeat(0.5)
    assert (hb.system_id, hb.mode, hb.armed) == (7, "AUTO.LOITER", True)
    assert link.target_system == 7


def test_the_companion_sends_a_heartbeat_that_claims_no_mode():
    _link, vehicle, _clock = connected()
    ours = vehicle.of_type("HEARTBEAT")
    assert ours, "no companion heartbeat"
    hb = ours[0]
    assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode) == (
        M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0,
    )  # fmt: skip
    assert hb.get_srcSystem() == DEFAULT_SYSTEM_ID


def test_a_command_is_resent_until_acknowledged_with_a_rising_confirmation():
    def respond(m):
        if m.get_type() == "COMMAND_LONG" and m.confirmation == 2:
            return [ack(m.command)]
        return []

    link, vehicle, _clock = connected(respond)
    assert link.command(400, 1.0) == M.MAV_RESULT_ACCEPTED
    sent = vehicle.of_type("COMMAND_LONG")
    assert [m.confirmation for m in sent] == [0, 1, 2]
    assert sent[0].param1 == 1.0 and math.isnan(sent[0].param2)  # unset params are NaN (PX4)
    assert (sent[0].target_system, sent[0].target_component) == (1, 1)
    assert link.stats.command_retries == 2


def test_a_command_never_acknowledged_fails_naming_it():
    link, vehicle, _clock = connected()
    with pytest.raises(CommandFailed, match="did not acknowledge arming after 4 attempts"):
        link.command(400, 1.0, name="arming")
    assert len(vehicle.of_type("COMMAND_LONG")) == 4


def test_acks_for_another_client_are_ignored_and_in_progress_extends_the_wait():
    def respond(m):
        if m.get_type() != "COMMAND_LONG":
            return []
        if m.confirmation == 0:
            return [ack(m.command, target=99), ack(m.command, M.MAV_RESULT_IN_PROGRESS)]
        return []

    link, vehicle, _clock = connected(respond)
    pending = link.start_command(176, 1.0, 6.0, 0.0)
    link.run_until(lambda: False, 2.0)
    assert pending.result is None and not pending.gave_up  # IN_PROGRESS: still waiting
    assert pending.attempts == 1
    vehicle.queue(ack(176))
    link.run_until(lambda: pending.done, 1.0)
    assert pending.result == M.MAV_RESULT_ACCEPTED


def test_set_mode_and_stream_requests_use_px4_encodings():
    def respond(m):
        return [ack(m.command)] if m.get_type() == "COMMAND_LONG" else []

    link, vehicle, _clock = connected(respond)
    link.set_mode("OFFBOARD")
    link.set_message_interval(M.MAVLINK_MSG_ID_HIGHRES_IMU, 250.0)
    link.set_message_interval(M.MAVLINK_MSG_ID_ATTITUDE, 0.0)
    mode, imu, off = vehicle.of_type("COMMAND_LONG")
    assert (mode.command, mode.param1, mode.param2, mode.param3) == (176, 1.0, 6.0, 0.0)
    assert (imu.command, imu.param1, imu.param2) == (511, 105.0, 4000.0)
    assert off.param2 == -1.0


def test_a_refused_mode_names_the_result():
    def respond(m):
        if m.get_type() == "COMMAND_LONG":
            return [ack(m.command, M.MAV_RESULT_TEMPORARILY_REJECTED)]
        return []

    link, _vehicle, _clock = connected(respond)
    with pytest.raises(CommandFailed, match="refused mode OFFBOARD: TEMPORARILY_REJECTED"):
        link.set_mode("OFFBOARD")


def test_attitude_setpoints_carry_the_target_and_the_rate_mask():
    link, vehicle, _clock = connected()
    link.send_attitude_target(1234, (1.0, 0.0, 0.0, 0.0), 0.5, None)
    link.send_attitude_target(1244, (1.0, 0.0, 0.0, 0.0), 0.6, (0.1, 0.2, 0.3))
    a, b = vehicle.of_type("SET_ATTITUDE_TARGET")
    assert (a.type_mask, a.thrust, a.target_system, a.target_component) == (0x07, 0.5, 1, 1)
    assert b.type_mask == 0 and b.body_yaw_rate == pytest.approx(0.3)
    assert link.stats.setpoints_sent == 2


def test_garbage_is_counted_never_raised():
    link, vehicle, _clock = connected()
    vehicle.inbox.append(b"\xfd\x09garbage" + bytes(range(40)))
    vehicle.queue(heartbeat(custom_mode=custom_mode_of("OFFBOARD")))
    link.poll(0.0)
    assert link.heartbeat is not None and link.heartbeat.mode == "OFFBOARD"
    assert link.stats.bad_frames >= 1


def test_messages_are_stamped_when_they_arrived_not_when_they_were_read():
    from flightstack.companion.supervisor import FlightConfig, Pilot

    clock = FakeClock()
    clock.t = 100.0
    vehicle = ScriptedAutopilot(clock)
    link = VehicleLink(vehicle, clock=clock)
    pilot = Pilot(FlightConfig(), link, clock=clock)
    imu = M.MAVLink_highres_imu_message(5_000_000, 0, 0, -9.8, 0, 0, 0, 0.2, 0, 0.4, 950, 0, 100,
                                        25, 0x1FFF)  # fmt: skip
    vehicle.queue(imu)
    vehicle.waited_s = 0.004  # the transport saw it wait 4 ms in the socket
    pilot.pump(0.0)
    assert link.arrival_wall_s == pytest.approx(99.996)
    assert pilot.vclock.latest_s == pytest.approx(5.0)
    # Vehicle time at "now" counts the wait: 4 ms at the (default) speedup 1.
    assert pilot.vclock.now(clock()) == pytest.approx(5.004)
