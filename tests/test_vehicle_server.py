"""The vehicle's MAVLink server over in-memory links: commands, params, setpoints, hostility."""

import math

import numpy as np
import pytest
from mavlink_frames import valid_frame
from pymavlink.dialects.v20 import common as mavlink2

from sitl.mavlink.link import Link
from sitl.mavlink.server import VehicleServer
from sitl.mavlink.telemetry import ONBOARD_RATES_HZ
from sitl.mavlink.transport import LoopbackTransport
from sitl.vehicle.simulator import Simulator, SimulatorConfig

M = mavlink2


class Gcs:
    """A client on the other end of an in-memory link (sysid 245, compid 190 like MAVSDK)."""

    def __init__(self, transport):
        self.transport = transport
        self.mav = mavlink2.MAVLink(self, 245, 190)
        self.mav.robust_parsing = True

    def write(self, data):
        self.transport.send(bytes(data))

    def messages(self):
        out = []
        for data, _ in self.transport.receive():
            out.extend(m for m in (self.mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA")
        return out


@pytest.fixture
def setup():
    ours, theirs = LoopbackTransport.pair()
    sim = Simulator(SimulatorConfig(seed=2))
    server = VehicleServer(sim, [Link("onboard", ours, 1, rates_hz=dict(ONBOARD_RATES_HZ))])
    return sim, server, Gcs(theirs)


def run(sim, server, seconds):
    for _ in range(round(seconds / sim.control_dt_s)):
        server.poll()
        sim.cycle()
        server.publish()


def test_command_ack_comes_from_the_autopilot_to_the_sender(setup):
    sim, server, gcs = setup
    run(sim, server, 1.0)
    gcs.messages()
    gcs.mav.command_long_send(
        1, 1, 400, 0, 1, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan
    )
    run(sim, server, 0.02)
    acks = [m for m in gcs.messages() if m.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1
    ack = acks[0]
    assert ack.command == 400 and ack.result == M.MAV_RESULT_ACCEPTED
    assert (ack.get_srcSystem(), ack.get_srcComponent()) == (1, 1)
    assert (ack.target_system, ack.target_component) == (245, 190)
    gcs.mav.command_long_send(1, 1, 31337, 0, 0, 0, 0, 0, 0, 0, 0)
    run(sim, server, 0.02)
    assert [m.result for m in gcs.messages() if m.get_type() == "COMMAND_ACK"] == [
        M.MAV_RESULT_UNSUPPORTED
    ]


def test_commands_for_other_vehicles_are_ignored(setup):
    sim, server, gcs = setup
    gcs.mav.command_long_send(2, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    run(sim, server, 0.02)
    assert not [m for m in gcs.messages() if m.get_type() == "COMMAND_ACK"]
    assert not sim.autopilot.commander.armed


def test_request_message_and_set_interval(setup):
    sim, server, gcs = setup
    gcs.mav.command_long_send(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)  # AUTOPILOT_VERSION
    gcs.mav.command_long_send(1, 1, 511, 0, 30, 1e6 / 5, 0, 0, 0, 0, 0)  # ATTITUDE at 5 Hz
    run(sim, server, 2.0)
    messages = gcs.messages()
    version = [m for m in messages if m.get_type() == "AUTOPILOT_VERSION"]
    assert version and version[0].capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    attitude = [m for m in messages if m.get_type() == "ATTITUDE"]
    assert 8 <= len(attitude) <= 12  # 5 Hz for 2 s
    gcs.mav.command_long_send(1, 1, 511, 0, 999999, 1e6, 0, 0, 0, 0, 0)
    run(sim, server, 0.02)
    results = [m.result for m in gcs.messages() if m.get_type() == "COMMAND_ACK"]
    assert results == [M.MAV_RESULT_DENIED]


def test_parameter_list_read_and_set(setup):
    sim, server, gcs = setup
    gcs.mav.param_request_list_send(1, 1)
    run(sim, server, 0.5)
    values = [m for m in gcs.messages() if m.get_type() == "PARAM_VALUE"]
    count = sim.autopilot.params.count
    assert len(values) == count and {v.param_count for v in values} == {count}
    assert sorted(v.param_index for v in values) == list(range(count))
    gcs.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 7.5, M.MAV_PARAM_TYPE_REAL32)
    run(sim, server, 0.02)
    echoed = [m for m in gcs.messages() if m.get_type() == "PARAM_VALUE"]
    assert echoed[0].param_id == "MIS_TAKEOFF_ALT" and echoed[0].param_value == pytest.approx(7.5)
    gcs.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", math.nan, M.MAV_PARAM_TYPE_REAL32)
    run(sim, server, 0.02)
    kept = [m for m in gcs.messages() if m.get_type() == "PARAM_VALUE"]
    assert kept[0].param_value == pytest.approx(7.5)  # refused, and the held value echoed


def test_non_finite_setpoints_are_refused_and_counted(setup):
    sim, server, gcs = setup
    gcs.mav.set_attitude_target_send(0, 1, 1, 0x07, [math.nan, 0, 0, 0], 0, 0, 0, 0.5)
    gcs.mav.set_attitude_target_send(0, 1, 1, 0x07, [1, 0, 0, 0], 0, 0, 0, math.inf)
    gcs.mav.set_position_target_local_ned_send(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0, math.nan, 0, -5, 0, 0, 0, 0, 0, 0, 0, 0
    )
    run(sim, server, 0.02)
    assert server.stats.refused_setpoints == 3
    assert sim.autopilot.offboard is None


def test_random_datagrams_never_stop_the_vehicle(setup):
    sim, server, gcs = setup
    rng = np.random.default_rng(9)
    for _ in range(300):
        gcs.transport.send(rng.bytes(int(rng.integers(1, 300))))
    for _ in range(100):  # valid framing and CRC, random payload, of every message type
        msg_id = int(rng.choice(sorted(M.mavlink_map)))
        payload = rng.bytes(int(rng.integers(1, 200)))
        gcs.transport.send(valid_frame(msg_id, payload))
    run(sim, server, 1.5)
    heartbeats = [m for m in gcs.messages() if m.get_type() == "HEARTBEAT"]
    assert len(heartbeats) >= 1 and sim.time_s > 1.4
    gcs.mav.ping_send(123, 7, 0, 0)
    run(sim, server, 0.02)
    pongs = [m for m in gcs.messages() if m.get_type() == "PING"]
    assert pongs and pongs[0].seq == 7 and pongs[0].target_system == 245


def test_link_frames_are_byte_identical_to_pymavlink():
    from sitl.mavlink import telemetry
    from sitl.mavlink.link import frame_v2

    class Sink:
        def write(self, data: bytes) -> None:
            pass

    sim = Simulator(SimulatorConfig())
    for _ in range(300):  # EKF initialised, GPS fix, every stream has something to say
        sim.cycle()
    snapshot = sim.snapshot()
    rng = np.random.default_rng(5)
    boot_ms, values = int(rng.integers(0, 2**32)), rng.normal(size=6)
    extra = [
        lambda: telemetry.statustext(6, "Takeoff detected"),
        lambda: mavlink2.MAVLink_mission_item_reached_message(0),  # trailing zeros trimmed
        lambda: mavlink2.MAVLink_command_ack_message(400, 0, 0, 0, 255, 190),
        lambda: mavlink2.MAVLink_param_value_message(b"MPC_XY_P", 0.95, 9, 120, 7),
        lambda: mavlink2.MAVLink_attitude_message(boot_ms, *values),
    ]
    builders = [lambda b=b: b(snapshot) for b in telemetry.BUILDERS.values()] + extra
    for seq in (0, 1, 254, 255):
        mav = mavlink2.MAVLink(Sink(), 3, 1)
        mav.seq = seq
        for build in builders:
            ours, theirs = build(), build()
            if ours is None:
                continue
            assert frame_v2(ours, mav) == theirs.pack(mav), type(ours).__name__
            assert ours.get_msgbuf() == theirs.get_msgbuf() and ours._crc == theirs._crc
    link = Link("gcs", LoopbackTransport.pair()[0], 1)
    link.mav.seq = 255
    link.send(telemetry.statustext(6, "x"))
    assert link.mav.seq == 0 and link.stats.sent == 1
