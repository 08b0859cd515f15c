"""Telemetry messages built from one snapshot of the vehicle, with PX4's units and scalings.

Every timestamp is simulation time (``time_boot_ms`` / ``time_usec`` since the vehicle
started), as PX4 SITL stamps them. Degrees ×1e7, millimetres, centimetres and the other
MAVLink scalings live here and nowhere else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.dialects.v20.common import MAVLink_message

from flightstack.frames import quat_to_euler
from flightstack.geodetic import Home, ned_to_geodetic
from flightstack.measurements import BaroSample, GpsFix, ImuSample, MagSample
from flightstack.state import VehicleState

M = mavlink2

# AUTOPILOT_VERSION.capabilities as PX4 reports them (mavlink_main.cpp send_autopilot_capabilities),
# less what this vehicle does not serve: MAVLink FTP (clients that see the bit try FTP first
# and wait for it to time out), and geofence and rally-point storage (uploads of those
# mission types are refused with MAV_MISSION_NO_SPACE, so the bits would promise too much).
PX4_CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
FLIGHT_SW_VERSION = (
    (1 << 24) | (15 << 16) | (0 << 8) | 255
)  # 1.15.0, FIRMWARE_VERSION_TYPE_OFFICIAL


@dataclass
class VehicleSnapshot:
    """What the telemetry streams read: the vehicle as it is at ``time_s``."""

    time_s: float
    estimate: VehicleState
    truth: VehicleState
    home: Home
    armed: bool = False
    base_mode: int = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    custom_mode: int = 0
    system_status: int = M.MAV_STATE_STANDBY
    landed_state: int = M.MAV_LANDED_STATE_ON_GROUND
    sensors_present: int = 0
    sensors_enabled: int = 0
    sensors_health: int = 0
    battery_voltage_v: float = 16.8
    battery_current_a: float = 0.0
    battery_remaining: float = 1.0  # fraction
    battery_consumed_mah: float = 0.0
    thrust_fraction: float = 0.0
    airspeed_mps: float = 0.0
    mission_seq: int = 0
    mission_total: int = 0
    mission_state: int = 0  # MISSION_STATE: 0 unknown, 1 none, 2 not started, 3 active, ...
    gps: GpsFix | None = None
    imu: ImuSample | None = None
    baro: BaroSample | None = None
    mag: MagSample | None = None
    extras: dict[str, float] = field(default_factory=dict)

    @cached_property
    def geodetic(self) -> tuple[float, float, float]:
        """The estimate's (lat_deg, lon_deg, alt_m AMSL), converted once per snapshot."""
        return ned_to_geodetic(self.estimate.pos_ned_m, self.home)

    @property
    def time_boot_ms(self) -> int:
        return int(self.time_s * 1e3) & 0xFFFFFFFF

    @property
    def time_usec(self) -> int:
        return int(round(self.time_s * 1e6))


def _deg_e7(value_deg: float) -> int:
    return int(round(value_deg * 1e7))


def _heading_cdeg(yaw_rad: float) -> int:
    return int(round(math.degrees(yaw_rad) % 360.0 * 100)) % 36000


def heartbeat(s: VehicleSnapshot) -> MAVLink_message:
    return M.MAVLink_heartbeat_message(
        M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, s.base_mode, s.custom_mode, s.system_status, 3
    )


def autopilot_version(system_id: int) -> MAVLink_message:
    return M.MAVLink_autopilot_version_message(
        PX4_CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x26AC, 0x0011,
        0x4C4F43555354 + system_id,
    )  # fmt: skip


def attitude(s: VehicleSnapshot) -> MAVLink_message:
    roll, pitch, yaw = quat_to_euler(s.estimate.q_frd_to_ned)
    p, q, r = s.estimate.omega_frd_radps
    return M.MAVLink_attitude_message(s.time_boot_ms, roll, pitch, yaw, p, q, r)


def attitude_quaternion(s: VehicleSnapshot) -> MAVLink_message:
    w, x, y, z = s.estimate.q_frd_to_ned
    p, q, r = s.estimate.omega_frd_radps
    return M.MAVLink_attitude_quaternion_message(s.time_boot_ms, w, x, y, z, p, q, r, [0, 0, 0, 0])


def local_position_ned(s: VehicleSnapshot) -> MAVLink_message:
    (n, e, d), (vn, ve, vd) = s.estimate.pos_ned_m, s.estimate.vel_ned_mps
    return M.MAVLink_local_position_ned_message(s.time_boot_ms, n, e, d, vn, ve, vd)


def global_position_int(s: VehicleSnapshot) -> MAVLink_message:
    lat, lon, alt = s.geodetic
    vn, ve, vd = (int(round(v * 100)) for v in s.estimate.vel_ned_mps)
    yaw = quat_to_euler(s.estimate.q_frd_to_ned)[2]
    return M.MAVLink_global_position_int_message(
        s.time_boot_ms, _deg_e7(lat), _deg_e7(lon), int(round(alt * 1000)),
        int(round(-s.estimate.pos_ned_m[2] * 1000)), vn, ve, vd, _heading_cdeg(yaw),
    )  # fmt: skip


def gps_raw_int(s: VehicleSnapshot) -> MAVLink_message | None:
    fix = s.gps
    if fix is None:
        return None
    vn, ve = fix.vel_ned_mps[0], fix.vel_ned_mps[1]
    ground_speed = math.hypot(vn, ve)
    cog = _heading_cdeg(math.atan2(ve, vn)) if ground_speed > 0.2 else 65535
    return M.MAVLink_gps_raw_int_message(
        int(round(fix.time_s * 1e6)), fix.fix_type, _deg_e7(fix.lat_deg), _deg_e7(fix.lon_deg),
        int(round(fix.alt_m * 1000)), min(int(round(fix.eph_m * 100)), 65534),
        min(int(round(fix.epv_m * 100)), 65534), int(round(ground_speed * 100)), cog,
        fix.satellites_visible, int(round(fix.alt_m * 1000)), int(round(fix.eph_m * 1000)),
        int(round(fix.epv_m * 1000)), 100, 0, 0,
    )  # fmt: skip


# HIGHRES_IMU.fields_updated (HIGHRES_IMU_UPDATED_FLAGS): PX4 sets accel and gyro with every
# sample, mag with a new magnetometer sample, and abs pressure, pressure altitude and
# temperature with a new baro sample; never differential pressure without an airspeed
# sensor (mavlink/streams/HIGHRES_IMU.hpp). A companion spots new mag/baro data by them.
HIGHRES_IMU_IMU_FIELDS = 0x003F  # xacc..zgyro, bits 0-5
HIGHRES_IMU_MAG_FIELDS = 0x01C0  # xmag..zmag, bits 6-8
HIGHRES_IMU_BARO_FIELDS = (1 << 9) | (1 << 11) | (1 << 12)  # abs pressure, alt, temperature
HIGHRES_IMU_ALL_FIELDS = 0x1FFF  # every flag, diff pressure (bit 10) included


def highres_imu(
    s: VehicleSnapshot, mag_updated: bool | None = None, baro_updated: bool | None = None
) -> MAVLink_message | None:
    """HIGHRES_IMU; ``mag_updated`` / ``baro_updated`` say whether the link has a sample it
    has not reported yet (None: whether there is one at all, as for a one-off request)."""
    if s.imu is None:
        return None
    ax, ay, az = s.imu.accel_frd_mps2.tolist()
    gx, gy, gz = s.imu.gyro_frd_radps.tolist()
    fields = HIGHRES_IMU_IMU_FIELDS
    if s.mag is not None:
        mx, my, mz = s.mag.field_frd_ga.tolist()
        if mag_updated is None or mag_updated:
            fields |= HIGHRES_IMU_MAG_FIELDS
    else:
        mx = my = mz = 0.0
    baro = s.baro
    if baro is not None:
        pressure_hpa = baro.pressure_pa / 100.0
        pressure_alt = baro.pressure_alt_m
        temperature = baro.temperature_c
        if baro_updated is None or baro_updated:
            fields |= HIGHRES_IMU_BARO_FIELDS
    else:
        pressure_hpa = pressure_alt = temperature = 0.0
    return M.MAVLink_highres_imu_message(
        int(round(s.imu.time_s * 1e6)), ax, ay, az, gx, gy, gz, mx, my, mz, pressure_hpa, 0.0,
        pressure_alt, temperature, fields, 0,
    )  # fmt: skip


def altitude(s: VehicleSnapshot) -> MAVLink_message:
    local = -float(s.estimate.pos_ned_m[2])
    amsl = s.home.alt_m + local
    return M.MAVLink_altitude_message(s.time_usec, amsl, amsl, local, local, math.nan, math.nan)


def vfr_hud(s: VehicleSnapshot) -> MAVLink_message:
    vel = s.estimate.vel_ned_mps
    yaw = quat_to_euler(s.estimate.q_frd_to_ned)[2]
    heading = int(round(math.degrees(yaw) % 360.0)) % 360
    throttle = int(round(100 * min(max(s.thrust_fraction, 0.0), 1.0)))
    alt_amsl = s.home.alt_m - float(s.estimate.pos_ned_m[2])
    return M.MAVLink_vfr_hud_message(
        s.airspeed_mps, float(np.hypot(vel[0], vel[1])), heading, throttle, alt_amsl, -float(vel[2])
    )


def home_position(s: VehicleSnapshot) -> MAVLink_message:
    h = s.home
    return M.MAVLink_home_position_message(
        _deg_e7(h.lat_deg), _deg_e7(h.lon_deg), int(round(h.alt_m * 1000)), 0.0, 0.0, 0.0,
        [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, s.time_usec,
    )  # fmt: skip


def sys_status(s: VehicleSnapshot) -> MAVLink_message:
    return M.MAVLink_sys_status_message(
        s.sensors_present, s.sensors_enabled, s.sensors_health, 0,
        int(round(s.battery_voltage_v * 1000)), int(round(s.battery_current_a * 100)),
        int(round(100 * s.battery_remaining)), 0, 0, 0, 0, 0, 0,
    )  # fmt: skip


CELL_COUNT_FOR_REPORT = 4  # BATTERY_STATUS carries per-cell voltages; the rest are UINT16_MAX


def battery_status(s: VehicleSnapshot) -> MAVLink_message:
    cell_mv = int(round(s.battery_voltage_v * 1000 / CELL_COUNT_FOR_REPORT))
    voltages = [cell_mv] * CELL_COUNT_FOR_REPORT + [65535] * (10 - CELL_COUNT_FOR_REPORT)
    return M.MAVLink_battery_status_message(
        0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, voltages,
        int(round(s.battery_current_a * 100)), int(round(s.battery_consumed_mah)), -1,
        int(round(100 * s.battery_remaining)),
    )  # fmt: skip


def extended_sys_state(s: VehicleSnapshot) -> MAVLink_message:
    return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, s.landed_state)


def mission_current(s: VehicleSnapshot) -> MAVLink_message:
    total = s.mission_total if s.mission_total > 0 else 65535
    return M.MAVLink_mission_current_message(s.mission_seq, total, s.mission_state, 0)


def hil_state_quaternion(s: VehicleSnapshot) -> MAVLink_message:
    """The TRUE state, for evaluation (not what the autopilot believes)."""
    t = s.truth
    lat, lon, alt = ned_to_geodetic(t.pos_ned_m, s.home)
    vn, ve, vd = (int(round(v * 100)) for v in t.vel_ned_mps)
    return M.MAVLink_hil_state_quaternion_message(
        s.time_usec, [float(v) for v in t.q_frd_to_ned], *(float(w) for w in t.omega_frd_radps),
        _deg_e7(lat), _deg_e7(lon), int(round(alt * 1000)), vn, ve, vd, 0, 0, 0, 0, 0,
    )  # fmt: skip


@dataclass(frozen=True)
class CapturedImage:
    """One frame the camera took (or failed to take), as CAMERA_IMAGE_CAPTURED reports it."""

    image_index: int
    time_usec: int  # simulation time of the capture
    time_utc_usec: int = 0  # 0: unknown
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_msl_m: float = 0.0
    relative_alt_m: float = 0.0
    q_frd_to_ned: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    file_url: str = ""
    ok: bool = True


FILE_URL_MAX_BYTES = 205  # CAMERA_IMAGE_CAPTURED.file_url


def camera_image_captured(image: CapturedImage) -> MAVLink_message:
    """CAMERA_IMAGE_CAPTURED (263) from the autopilot's camera, as PX4's camera_feedback
    sends it: the vehicle's attitude when not gimballed, capture_result 1 on success."""
    url = image.file_url.encode("utf-8")
    return M.MAVLink_camera_image_captured_message(
        image.time_usec // 1000, image.time_utc_usec, 1, _deg_e7(image.lat_deg),
        _deg_e7(image.lon_deg), int(round(image.alt_msl_m * 1000)),
        int(round(image.relative_alt_m * 1000)), [float(v) for v in image.q_frd_to_ned],
        image.image_index, 1 if image.ok else 0,
        url if len(url) <= FILE_URL_MAX_BYTES else b"",
    )  # fmt: skip


def statustext(severity: int, text: str) -> MAVLink_message:
    return M.MAVLink_statustext_message(severity, text.encode("utf-8")[:50], 0, 0)


# Telemetry streams by message name, and the PX4 SITL rates of its two links (Hz;
# mavlink_main.cpp configure_streams_to_default, reference/mavlink_px4.md §6).
BUILDERS = {
    "HEARTBEAT": heartbeat,
    "ATTITUDE": attitude,
    "ATTITUDE_QUATERNION": attitude_quaternion,
    "LOCAL_POSITION_NED": local_position_ned,
    "GLOBAL_POSITION_INT": global_position_int,
    "GPS_RAW_INT": gps_raw_int,
    "HIGHRES_IMU": highres_imu,
    "ALTITUDE": altitude,
    "VFR_HUD": vfr_hud,
    "HOME_POSITION": home_position,
    "SYS_STATUS": sys_status,
    "BATTERY_STATUS": battery_status,
    "EXTENDED_SYS_STATE": extended_sys_state,
    "MISSION_CURRENT": mission_current,
    "HIL_STATE_QUATERNION": hil_state_quaternion,
}
ONBOARD_RATES_HZ = {
    "HEARTBEAT": 1.0, "ATTITUDE": 100.0, "ATTITUDE_QUATERNION": 50.0,
    "GLOBAL_POSITION_INT": 50.0, "HIGHRES_IMU": 50.0, "LOCAL_POSITION_NED": 30.0,
    "ALTITUDE": 10.0, "VFR_HUD": 10.0, "SYS_STATUS": 5.0, "EXTENDED_SYS_STATE": 5.0,
    "MISSION_CURRENT": 1.0, "HOME_POSITION": 0.5, "BATTERY_STATUS": 0.5, "GPS_RAW_INT": 10.0,
}  # fmt: skip
GCS_RATES_HZ = {
    "HEARTBEAT": 1.0, "ATTITUDE": 50.0, "ATTITUDE_QUATERNION": 50.0,
    "GLOBAL_POSITION_INT": 50.0, "GPS_RAW_INT": 5.0, "VFR_HUD": 4.0,
    "LOCAL_POSITION_NED": 50.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0,
    "HOME_POSITION": 0.5, "BATTERY_STATUS": 0.5, "MISSION_CURRENT": 1.0,
}  # fmt: skip
MESSAGE_IDS = {name: getattr(M, f"MAVLINK_MSG_ID_{name}") for name in BUILDERS}
