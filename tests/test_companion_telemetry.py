"""Decoding the vehicle's telemetry: the vehicle's own encoders in, flightstack types out."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from flightstack.companion.telemetry import (
    ImuDecoder,
    StatustextJoiner,
    VehicleStatus,
    gps_fix,
    home_of,
    true_state,
)
from flightstack.frames import quat_from_euler
from flightstack.geodetic import DEFAULT_FIELD_NED_GA, DEFAULT_HOME, Home, earth_field_ned_ga
from flightstack.measurements import BaroSample, GpsFix, ImuSample, MagSample
from flightstack.state import VehicleState
from sitl.mavlink import telemetry as vehicle_telemetry

PARSER = M.MAVLink(None, 0, 0)
ENCODER = M.MAVLink(None, 1, 1)


def wire(message):
    """Through the wire and back, so the test sees the codec's scalings and rounding."""
    return PARSER.decode(bytearray(message.pack(ENCODER)))


def snapshot(**kw) -> vehicle_telemetry.VehicleSnapshot:
    truth = VehicleState(
        np.array([3.0, -4.0, -5.0]), np.array([1.0, 2.0, -0.5]),
        quat_from_euler(0.1, -0.2, 0.3), np.array([0.01, 0.02, 0.03]),
    )  # fmt: skip
    return vehicle_telemetry.VehicleSnapshot(12.5, truth, truth, DEFAULT_HOME, **kw)


def imu_snapshot(t: float, mag: float, pressure: float) -> vehicle_telemetry.VehicleSnapshot:
    return snapshot(
        imu=ImuSample(t, np.array([0.1, -0.2, -9.8]), np.array([0.01, 0.0, -0.01])),
        mag=MagSample(t, np.array([mag, 0.01, 0.03])),
        baro=BaroSample(t, pressure, 25.0, 1201.0),
    )


def test_highres_imu_gives_each_sample_once_and_mag_baro_only_when_they_change():
    decoder = ImuDecoder()
    a = decoder.decode(wire(vehicle_telemetry.highres_imu(imu_snapshot(1.000, 0.36, 87000.0))))
    assert a is not None
    imu, aiding = a
    assert imu.imu is not None and imu.mag is None and imu.baro is None
    assert aiding is not None and aiding.imu is None and aiding.gps is None
    assert aiding.mag is not None and aiding.baro is not None
    assert imu.imu.time_s == pytest.approx(1.0) and aiding.mag.time_s == pytest.approx(1.0)
    assert imu.imu.accel_frd_mps2 == pytest.approx([0.1, -0.2, -9.8], abs=1e-6)
    assert aiding.baro.pressure_pa == pytest.approx(87000.0, rel=1e-6)
    again = wire(vehicle_telemetry.highres_imu(imu_snapshot(1.000, 0.36, 87000.0)))
    assert decoder.decode(again) is None  # the same sample repeated by the stream
    b = decoder.decode(wire(vehicle_telemetry.highres_imu(imu_snapshot(1.004, 0.36, 87000.0))))
    assert b is not None and b[0].imu is not None and b[1] is None
    c = decoder.decode(wire(vehicle_telemetry.highres_imu(imu_snapshot(1.008, 0.37, 86999.0))))
    assert c is not None and c[1] is not None
    assert c[1].mag is not None and c[1].baro is not None


def fix(vel_ned: tuple[float, float, float]) -> GpsFix:
    return GpsFix(7.25, 9.6001, 41.8502, 1205.0, np.array(vel_ned), 0.02, 0.035, 6, 20)


def test_gps_raw_int_keeps_position_accuracy_and_takes_vertical_speed_from_the_hint():
    message = wire(vehicle_telemetry.gps_raw_int(snapshot(gps=fix((3.0, 4.0, -1.0)))))
    decoded = gps_fix(message, np.array([0.0, 0.0, -0.9]))
    assert decoded.time_s == pytest.approx(7.25)
    assert (decoded.lat_deg, decoded.lon_deg) == pytest.approx((9.6001, 41.8502), abs=1e-7)
    assert decoded.alt_m == pytest.approx(1205.0, abs=1e-3)
    assert decoded.vel_ned_mps == pytest.approx([3.0, 4.0, -0.9], abs=0.01)
    assert (decoded.eph_m, decoded.epv_m) == pytest.approx((0.02, 0.035))  # h_acc/v_acc mm
    assert decoded.fix_type == 6


def test_below_0_2_mps_the_course_is_unknown_and_the_hint_gives_the_direction():
    message = wire(vehicle_telemetry.gps_raw_int(snapshot(gps=fix((0.0, -0.15, 0.0)))))
    assert message.cog == 65535
    decoded = gps_fix(message, np.array([0.0, -0.3, 0.1]))
    assert decoded.vel_ned_mps == pytest.approx([0.0, -0.15, 0.1], abs=0.006)


def test_hil_state_quaternion_is_the_true_state_in_the_local_frame():
    s = snapshot()
    time_s, state = true_state(wire(vehicle_telemetry.hil_state_quaternion(s)), DEFAULT_HOME)
    assert time_s == pytest.approx(12.5)
    assert state.pos_ned_m == pytest.approx(s.truth.pos_ned_m, abs=0.02)
    assert state.vel_ned_mps == pytest.approx(s.truth.vel_ned_mps, abs=0.006)
    assert state.q_frd_to_ned == pytest.approx(s.truth.q_frd_to_ned, abs=1e-6)


def test_home_position_and_the_earth_field():
    message = wire(vehicle_telemetry.home_position(snapshot()))
    home = home_of(message)
    assert (home.lat_deg, home.lon_deg, home.alt_m) == pytest.approx((9.6, 41.85, 1200.0))
    assert earth_field_ned_ga(DEFAULT_HOME) == pytest.approx(DEFAULT_FIELD_NED_GA, abs=1e-5)
    elsewhere = earth_field_ned_ga(Home(52.0, 5.0, 0.0))  # the Netherlands: steep field
    assert elsewhere[2] > elsewhere[0] > 0


def test_status_reports_unhealthy_sensors_by_name_and_the_prearm_bit():
    status = VehicleStatus()
    present = 0x1 | 0x2 | 0x4 | 0x8 | 0x20 | 0x10000000
    healthy = 0x1 | 0x2 | 0x8  # no mag, no GPS, no pre-arm
    status.update(
        wire(M.MAVLink_sys_status_message(present, present, healthy, 0, 16000, 0, 80, 0, 0, 0,
                                          0, 0, 0))
    )  # fmt: skip
    assert status.unhealthy_sensors() == ["magnetometer", "GPS"]
    assert not status.prearm_ok and status.battery_remaining_pct == 80
    status.update(wire(M.MAVLink_extended_sys_state_message(0, M.MAV_LANDED_STATE_IN_AIR)))
    assert not status.on_ground and status.landed_name == "in air"
    status.update(wire(vehicle_telemetry.statustexts(4, "Preflight Fail: GPS")[0]))
    assert status.texts[-1] == (4, "Preflight Fail: GPS")
    assert math.isinf(VehicleStatus().gps_eph_m)


@pytest.mark.parametrize("length", [12, 50, 51, 100, 149])
def test_long_statustexts_go_in_chunks_and_come_back_whole(length):
    text = "".join(chr(ord("a") + k % 26) for k in range(length))
    chunks = vehicle_telemetry.statustexts(4, text, chunk_id=7)
    assert len(chunks) == (1 if length <= 50 else length // 50 + 1)
    assert {c.id for c in chunks} == ({0} if length <= 50 else {7})
    assert [c.chunk_seq for c in chunks] == list(range(len(chunks)))
    joiner = StatustextJoiner()
    out = [joiner.add(wire(c)) for c in chunks]
    assert out[:-1] == [None] * (len(chunks) - 1) and out[-1] == text
