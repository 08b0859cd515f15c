"""Telemetry messages built from one snapshot of the vehicle, with PX4's units and scalings.

Every timestamp is simulation time (``time_boot_ms`` / ``time_usec`` since the vehicle
started), as PX4 SITL stamps them. Degrees ×1e7, millimetres, centimetres and the other
MAVLink scalings live here and nowhere else.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.dialects.v20.common import MAVLink_message

from flightstack.frames import quat_to_euler_tuple
from flightstack.geodetic import Home, ned_to_geodetic
from flightstack.measurements import BaroSample, GpsFix, ImuSample, MagSample
from flightstack.state import VehicleState
from sitl.mavlink.codec import PayloadCodec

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


class _OncePerSnapshot:
    """``functools.cached_property`` without its lock (Python 3.11 takes a lock at every
    first read; a snapshot is read by one thread): computed at the first read, then a plain
    instance attribute."""

    def __init__(self, compute: Callable[[Any], Any]) -> None:
        self._compute = compute
        self._name = compute.__name__
        self.__doc__ = compute.__doc__

    def __get__(self, instance: object, owner: type | None = None) -> Any:
        if instance is None:
            return self
        value = instance.__dict__[self._name] = self._compute(instance)
        return value


if TYPE_CHECKING:
    from functools import cached_property
else:
    cached_property = _OncePerSnapshot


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

    @cached_property
    def euler(self) -> tuple[float, float, float]:
        """The estimate's (roll, pitch, yaw) in radians, converted once per snapshot."""
        return quat_to_euler_tuple(self.estimate.q_frd_to_ned)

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


# Each stream's field values, in the order of the pymavlink message's constructor: the one
# definition of what a message says. ``STREAMS`` packs them straight into payloads (the
# vehicle's streams); the builders below make pymavlink messages of the same values.
Fields = tuple[Any, ...]


def heartbeat_fields(s: VehicleSnapshot) -> Fields:
    return (
        M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, s.base_mode, s.custom_mode, s.system_status, 3
    )  # fmt: skip


def attitude_fields(s: VehicleSnapshot) -> Fields:
    roll, pitch, yaw = s.euler
    p, q, r = s.estimate.omega_frd_radps.tolist()
    return (s.time_boot_ms, roll, pitch, yaw, p, q, r)


def attitude_quaternion_fields(s: VehicleSnapshot) -> Fields:
    w, x, y, z = s.estimate.q_frd_to_ned.tolist()
    p, q, r = s.estimate.omega_frd_radps.tolist()
    return (s.time_boot_ms, w, x, y, z, p, q, r, _NO_OFFSET_Q)


def local_position_ned_fields(s: VehicleSnapshot) -> Fields:
    n, e, d = s.estimate.pos_ned_m.tolist()
    vn, ve, vd = s.estimate.vel_ned_mps.tolist()
    return (s.time_boot_ms, n, e, d, vn, ve, vd)


def global_position_int_fields(s: VehicleSnapshot) -> Fields:
    lat, lon, alt = s.geodetic
    vn, ve, vd = s.estimate.vel_ned_mps.tolist()  # plain floats: no NumPy scalar arithmetic
    down = s.estimate.pos_ned_m.tolist()[2]
    return (
        s.time_boot_ms, _deg_e7(lat), _deg_e7(lon), int(round(alt * 1000)),
        int(round(-down * 1000)), int(round(vn * 100)), int(round(ve * 100)),
        int(round(vd * 100)), _heading_cdeg(s.euler[2]),
    )  # fmt: skip


def gps_raw_int_fields(s: VehicleSnapshot) -> Fields | None:
    fix = s.gps
    if fix is None:
        return None
    vn, ve = fix.vel_ned_mps[0], fix.vel_ned_mps[1]
    ground_speed = math.hypot(vn, ve)
    cog = _heading_cdeg(math.atan2(ve, vn)) if ground_speed > 0.2 else 65535
    return (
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


def highres_imu_fields(
    s: VehicleSnapshot, mag_updated: bool | None = None, baro_updated: bool | None = None
) -> Fields | None:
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
    return (
        int(round(s.imu.time_s * 1e6)), ax, ay, az, gx, gy, gz, mx, my, mz, pressure_hpa, 0.0,
        pressure_alt, temperature, fields, 0,
    )  # fmt: skip


def altitude_fields(s: VehicleSnapshot) -> Fields:
    local = -float(s.estimate.pos_ned_m[2])
    amsl = s.home.alt_m + local
    return (s.time_usec, amsl, amsl, local, local, math.nan, math.nan)


def vfr_hud_fields(s: VehicleSnapshot) -> Fields:
    vel = s.estimate.vel_ned_mps
    yaw = s.euler[2]
    heading = int(round(math.degrees(yaw) % 360.0)) % 360
    throttle = int(round(100 * min(max(s.thrust_fraction, 0.0), 1.0)))
    alt_amsl = s.home.alt_m - float(s.estimate.pos_ned_m[2])
    return (
        s.airspeed_mps, float(np.hypot(vel[0], vel[1])), heading, throttle, alt_amsl,
        -float(vel[2]),
    )  # fmt: skip


def home_position_fields(s: VehicleSnapshot) -> Fields:
    h = s.home
    return (
        _deg_e7(h.lat_deg), _deg_e7(h.lon_deg), int(round(h.alt_m * 1000)), 0.0, 0.0, 0.0,
        _IDENTITY_Q, 0.0, 0.0, 0.0, s.time_usec,
    )  # fmt: skip


def sys_status_fields(s: VehicleSnapshot) -> Fields:
    return (
        s.sensors_present, s.sensors_enabled, s.sensors_health, 0,
        int(round(s.battery_voltage_v * 1000)), int(round(s.battery_current_a * 100)),
        int(round(100 * s.battery_remaining)), 0, 0, 0, 0, 0, 0,
    )  # fmt: skip


CELL_COUNT_FOR_REPORT = 4  # BATTERY_STATUS carries per-cell voltages; the rest are UINT16_MAX


def battery_status_fields(s: VehicleSnapshot) -> Fields:
    cell_mv = int(round(s.battery_voltage_v * 1000 / CELL_COUNT_FOR_REPORT))
    voltages = [cell_mv] * CELL_COUNT_FOR_REPORT + [65535] * (10 - CELL_COUNT_FOR_REPORT)
    return (
        0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, voltages,
        int(round(s.battery_current_a * 100)), int(round(s.battery_consumed_mah)), -1,
        int(round(100 * s.battery_remaining)),
    )  # fmt: skip


def extended_sys_state_fields(s: VehicleSnapshot) -> Fields:
    return (M.MAV_VTOL_STATE_UNDEFINED, s.landed_state)


def mission_current_fields(s: VehicleSnapshot) -> Fields:
    total = s.mission_total if s.mission_total > 0 else 65535
    return (s.mission_seq, total, s.mission_state, 0)


def hil_state_quaternion_fields(s: VehicleSnapshot) -> Fields:
    """The TRUE state, for evaluation (not what the autopilot believes)."""
    t = s.truth
    lat, lon, alt = ned_to_geodetic(t.pos_ned_m, s.home)
    vn, ve, vd = (int(round(v * 100)) for v in t.vel_ned_mps)
    return (
        s.time_usec, [float(v) for v in t.q_frd_to_ned], *(float(w) for w in t.omega_frd_radps),
        _deg_e7(lat), _deg_e7(lon), int(round(alt * 1000)), vn, ve, vd, 0, 0, 0, 0, 0,
    )  # fmt: skip


_NO_OFFSET_Q = (0.0, 0.0, 0.0, 0.0)  # ATTITUDE_QUATERNION.repr_offset_q: none
_IDENTITY_Q = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class StreamSpec:
    """One telemetry stream: its field values from a snapshot, and their packing."""

    fields: Callable[[VehicleSnapshot], Fields | None]
    codec: PayloadCodec

    def message(self, s: VehicleSnapshot) -> MAVLink_message | None:
        """The pymavlink message of the stream now (None: nothing to report yet)."""
        values = self.fields(s)
        return None if values is None else self.codec.message(values)


def _spec(fields: Callable[[VehicleSnapshot], Fields | None], cls: type) -> StreamSpec:
    return StreamSpec(fields, PayloadCodec(cls))


# Telemetry streams by message name.
STREAMS = {
    "HEARTBEAT": _spec(heartbeat_fields, M.MAVLink_heartbeat_message),
    "ATTITUDE": _spec(attitude_fields, M.MAVLink_attitude_message),
    "ATTITUDE_QUATERNION": _spec(attitude_quaternion_fields, M.MAVLink_attitude_quaternion_message),
    "LOCAL_POSITION_NED": _spec(local_position_ned_fields, M.MAVLink_local_position_ned_message),
    "GLOBAL_POSITION_INT": _spec(global_position_int_fields, M.MAVLink_global_position_int_message),
    "GPS_RAW_INT": _spec(gps_raw_int_fields, M.MAVLink_gps_raw_int_message),
    "HIGHRES_IMU": _spec(highres_imu_fields, M.MAVLink_highres_imu_message),
    "ALTITUDE": _spec(altitude_fields, M.MAVLink_altitude_message),
    "VFR_HUD": _spec(vfr_hud_fields, M.MAVLink_vfr_hud_message),
    "HOME_POSITION": _spec(home_position_fields, M.MAVLink_home_position_message),
    "SYS_STATUS": _spec(sys_status_fields, M.MAVLink_sys_status_message),
    "BATTERY_STATUS": _spec(battery_status_fields, M.MAVLink_battery_status_message),
    "EXTENDED_SYS_STATE": _spec(extended_sys_state_fields, M.MAVLink_extended_sys_state_message),
    "MISSION_CURRENT": _spec(mission_current_fields, M.MAVLink_mission_current_message),
    "HIL_STATE_QUATERNION": _spec(
        hil_state_quaternion_fields, M.MAVLink_hil_state_quaternion_message
    ),
}


def heartbeat(s: VehicleSnapshot) -> MAVLink_message:
    return M.MAVLink_heartbeat_message(*heartbeat_fields(s))


def autopilot_version(system_id: int) -> MAVLink_message:
    return M.MAVLink_autopilot_version_message(
        PX4_CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0x26AC, 0x0011,
        0x4C4F43555354 + system_id,
    )  # fmt: skip


def attitude(s: VehicleSnapshot) -> MAVLink_message:
    return M.MAVLink_attitude_message(*attitude_fields(s))


def attitude_quaternion(s: VehicleSnapshot) -> MAVLink_message:
    return M.MAVLink_attitude_quaternion_message(*attitude_quaternion_fields(s))


def local_position_ned(s: VehicleSnapshot) -> MAVLink_message:
    return M.MAVLink_local_position_ned_message(*local_position_ned_fields(s))


def global_position_int(s: VehicleSnapshot) -> MAVLink_message:
    return M.MAVLink_global_position_int_message(*global_position_int_fields(s))


def gps_raw_int(s: VehicleSnapshot) -> MAVLink_message | None:
    fields = gps_raw_int_fields(s)
    return None if fields is None else M.MAVLink_gps_raw_int_message(*fields)


def highres_imu(
    s: VehicleSnapshot, mag_updated: bool | None = None, baro_updated: bool | None = None
) -> MAVLink_message | None:
    """HIGHRES_IMU (``highres_imu_fields``)."""
    fields = highres_imu_fields(s, mag_updated, baro_updated)
    return None if fields is None else M.MAVLink_highres_imu_message(*fields)


def altitude(s: VehicleSnapshot) -> MAVLink_message:
    return M.MAVLink_altitude_message(*altitude_fields(s))


def vfr_hud(s: VehicleSnapshot) -> MAVLink_message:
    return M.MAVLink_vfr_hud_message(*vfr_hud_fields(s))


def home_position(s: VehicleSnapshot) -> MAVLink_message:
    return M.MAVLink_home_position_message(*home_position_fields(s))


def sys_status(s: VehicleSnapshot) -> MAVLink_message:
    return M.MAVLink_sys_status_message(*sys_status_fields(s))


def battery_status(s: VehicleSnapshot) -> MAVLink_message:
    return M.MAVLink_battery_status_message(*battery_status_fields(s))


def extended_sys_state(s: VehicleSnapshot) -> MAVLink_message:
    return M.MAVLink_extended_sys_state_message(*extended_sys_state_fields(s))


def mission_current(s: VehicleSnapshot) -> MAVLink_message:
    return M.MAVLink_mission_current_message(*mission_current_fields(s))


def hil_state_quaternion(s: VehicleSnapshot) -> MAVLink_message:
    """The TRUE state, for evaluation (not what the autopilot believes)."""
    return M.MAVLink_hil_state_quaternion_message(*hil_state_quaternion_fields(s))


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


STATUSTEXT_CHUNK_BYTES = 50


def statustexts(severity: int, text: str, chunk_id: int = 1) -> list[MAVLink_message]:
    """STATUSTEXT for ``text`` of any length: one message (id 0) when it fits, else 50-byte
    chunks under ``chunk_id`` (1-65535) with chunk_seq 0, 1, ..., as PX4 splits long texts
    and QGC and MAVSDK join them; the last chunk ends in a NUL (an empty chunk if the text
    fills the one before, so that the receiver knows it has them all)."""
    raw = text.encode("utf-8")
    n = STATUSTEXT_CHUNK_BYTES
    if len(raw) <= n:
        return [M.MAVLink_statustext_message(severity, raw, 0, 0)]
    pieces = [raw[k : k + n] for k in range(0, len(raw), n)]
    if len(pieces[-1]) == n:
        pieces.append(b"")
    return [M.MAVLink_statustext_message(severity, piece, chunk_id, seq)
            for seq, piece in enumerate(pieces)]  # fmt: skip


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
