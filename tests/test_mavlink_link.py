"""MAVLink links and telemetry: real UDP on loopback, hostile bytes, PX4 scalings."""

import math
import time

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from mavlink_frames import valid_frame
from pymavlink.dialects.v20 import common as mavlink2

from flightstack.frames import quat_from_euler
from flightstack.geodetic import DEFAULT_HOME
from flightstack.state import VehicleState
from sitl.mavlink import telemetry
from sitl.mavlink.link import Link
from sitl.mavlink.transport import LoopbackTransport, UdpTransport


def heartbeat_frame(system_id=1):
    mav = mavlink2.MAVLink(None, system_id, 1)
    return mavlink2.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3).pack(mav)


def test_udp_link_sends_to_its_remote_and_answers_peers():
    listener = UdpTransport(("127.0.0.1", 0), None)
    vehicle = UdpTransport(("127.0.0.1", 0), listener.local_address)
    stranger = UdpTransport(("127.0.0.1", 0), vehicle.local_address)
    try:
        link = Link("api", vehicle, system_id=1)
        stranger.send(heartbeat_frame(245))
        deadline = time.monotonic() + 2.0
        received = []
        while not received and time.monotonic() < deadline:
            received = link.receive()
        assert received[0][0].get_type() == "HEARTBEAT"
        assert received[0][0].get_srcSystem() == 245
        link.send(mavlink2.MAVLink_ping_message(1, 2, 0, 0))
        for endpoint in (listener, stranger):  # the configured remote and the peer heard from
            got = []
            deadline = time.monotonic() + 2.0
            while not got and time.monotonic() < deadline:
                got = endpoint.receive()
            assert got and got[0][0][0] == 0xFD  # a MAVLink 2 frame
    finally:
        for t in (listener, vehicle, stranger):
            t.close()


@settings(max_examples=200, deadline=None)
@given(st.binary(min_size=0, max_size=600))
def test_hostile_bytes_never_raise(data):
    ours, theirs = LoopbackTransport.pair()
    link = Link("api", ours, system_id=1)
    theirs.send(data)
    link.receive()  # never raises
    theirs.send(heartbeat_frame())
    theirs.send(heartbeat_frame())
    # Garbage may swallow the start of the next frame, but the link recovers.
    assert "HEARTBEAT" in [m.get_type() for m, _ in link.receive()]


def test_valid_crc_random_payloads_are_survived():
    rng = np.random.default_rng(5)
    ours, theirs = LoopbackTransport.pair()
    link = Link("api", ours, system_id=1)
    ids = sorted(mavlink2.mavlink_map)
    for k in range(500):
        msg_id = int(rng.choice(ids))
        payload = rng.bytes(int(rng.integers(1, 255)))
        theirs.send(valid_frame(msg_id, payload, k))
    link.receive()  # must not raise
    theirs.send(heartbeat_frame())
    assert [m.get_type() for m, _ in link.receive()] == ["HEARTBEAT"]


def test_streams_fire_at_their_rates():
    ours, _ = LoopbackTransport.pair()
    link = Link("api", ours, system_id=1, rates_hz={"HEARTBEAT": 1.0, "ATTITUDE": 50.0})
    counts = {"HEARTBEAT": 0, "ATTITUDE": 0}
    for k in range(10_000):  # 10 s at 1 kHz
        for name in link.due(k * 0.001):
            counts[name] += 1
    assert counts == {"HEARTBEAT": 10, "ATTITUDE": 500}
    link.set_interval("ATTITUDE", None)
    assert "ATTITUDE" not in link.due(20.0)


def test_telemetry_scalings():
    state = VehicleState(
        pos_ned_m=np.array([100.0, 0.0, -20.0]),
        vel_ned_mps=np.array([1.0, -2.0, 0.5]),
        q_frd_to_ned=quat_from_euler(0.0, 0.0, math.radians(90)),
    )
    snap = telemetry.VehicleSnapshot(12.345, state, state, DEFAULT_HOME)
    pos = telemetry.global_position_int(snap)
    assert pos.time_boot_ms == 12345
    assert (
        pos.lat - round(DEFAULT_HOME.lat_deg * 1e7) == round(0.000904 * 1e7, -1)
        or abs((pos.lat - DEFAULT_HOME.lat_deg * 1e7) - 9045) < 10
    )
    assert pos.relative_alt == 20000
    assert abs(pos.alt - (DEFAULT_HOME.alt_m + 20.0) * 1000) <= 2  # mm; the earth curves away
    assert (pos.vx, pos.vy, pos.vz) == (100, -200, 50)
    assert pos.hdg == 9000
    hb = telemetry.heartbeat(snap)
    assert hb.autopilot == mavlink2.MAV_AUTOPILOT_PX4 and hb.type == mavlink2.MAV_TYPE_QUADROTOR
    caps = telemetry.autopilot_version(1).capabilities
    assert caps & mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    mav = mavlink2.MAVLink(None, 1, 1)
    for build in telemetry.BUILDERS.values():  # every stream packs
        message = build(snap)
        if message is not None:
            assert message.pack(mav)[0] == 0xFD
